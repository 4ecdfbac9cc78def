"""Interaction functions of the aggregation laws (thesis Sec. 3.1, docs/theory.md §3.1, §11.1-§11.2).

With ``y = x_i - x_j`` and ``ρ = ||y||`` the interaction function is (Eq. 3.1.5)

    g(y) = -y · [g_a(ρ) - g_r(ρ)]

so that ``ẋ_i = Σ_j g(x_i - x_j)`` attracts robots farther apart than the equilibrium distance
δ and repels closer ones. Two families are provided:

=================  ===========  ====================  ======================  =====================
family             g_a          g_r(ρ)                δ                       J(ρ) = J_a - J_r
=================  ===========  ====================  ======================  =====================
``exponential``    a            b·exp(-ρ²/c)          sqrt(c·ln(b/a))         aρ²/2 + (bc/2)e^{-ρ²/c}
``inverse_square`` a            b/ρ²                  sqrt(b/a)               aρ²/2 - b·ln ρ
=================  ===========  ====================  ======================  =====================

``exponential`` has bounded repulsion (assumption A3) with ``β = b·sqrt(c/2)·e^{-1/2}``;
``inverse_square`` has unbounded repulsion (A3b) and its ``beta`` is the A3b constant ``b``.

Coincident robots (ρ = 0): the vector ``g(0) = 0`` for both families, because the displacement
is zero and the direction is undefined; no NaN is produced. For ``inverse_square`` the
coefficient ``g_r`` is evaluated at ``max(ρ, min_distance)`` (``min_distance`` defaults to
``1e-6·δ``), so forces between nearly coincident robots are very large but finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from swarm_marl.core._validate import check_choice, check_real

__all__ = ["Interaction", "FAMILIES", "make_interaction", "interaction_forces"]

FAMILIES = ("exponential", "inverse_square")


@dataclass(frozen=True)
class Interaction:
    """One interaction law g (Eq. 3.1.5) with its constants δ, β and pair potential J.

    Args:
        family: ``"exponential"`` (bounded repulsion, needs ``b > a``) or ``"inverse_square"``.
        a: linear attraction gain ``g_a = a`` (> 0).
        b: repulsion gain (> 0; > a for ``exponential``).
        c: repulsion width of the exponential family (> 0; unused by ``inverse_square``).
        min_distance: distance floor for the singular ``inverse_square`` coefficient (> 0);
            ``None`` picks ``1e-6·δ``.

    Raises:
        ValueError: a parameter outside its allowed range (the message names it).
    """

    family: str = "exponential"
    a: float = 0.5
    b: float = 2.0
    c: float = 1.0
    min_distance: float | None = None

    def __post_init__(self) -> None:
        check_choice("interaction.family", self.family, FAMILIES)
        object.__setattr__(self, "a", check_real("interaction.a", self.a, low=0.0, low_open=True))
        object.__setattr__(self, "b", check_real("interaction.b", self.b, low=0.0, low_open=True))
        object.__setattr__(self, "c", check_real("interaction.c", self.c, low=0.0, low_open=True))
        if self.family == "exponential" and not self.b > self.a:
            raise ValueError(
                f"interaction.b must be > interaction.a for the exponential law (else no "
                f"equilibrium distance δ exists, assumption A1), got a={self.a}, b={self.b}")
        if self.min_distance is None:
            object.__setattr__(self, "min_distance", 1e-6 * self.delta)
        else:
            object.__setattr__(self, "min_distance", check_real(
                "interaction.min_distance", self.min_distance, low=0.0, low_open=True))

    # -- constants ------------------------------------------------------------------------
    @property
    def delta(self) -> float:
        """Equilibrium distance δ with ``g_a(δ) = g_r(δ)`` (assumption A1)."""
        if self.family == "exponential":
            return math.sqrt(self.c * math.log(self.b / self.a))
        return math.sqrt(self.b / self.a)

    @property
    def beta(self) -> float:
        """Repulsion bound: A3 ``ρ·g_r(ρ) ≤ β`` (exponential) or A3b ``g_r ≤ β/ρ²`` (inverse square)."""
        if self.family == "exponential":
            return self.b * math.sqrt(self.c / 2.0) * math.exp(-0.5)
        return self.b

    @property
    def bounded_repulsion(self) -> bool:
        """True when assumption A3 (bounded repulsion) holds."""
        return self.family == "exponential"

    # -- scalar profiles (broadcast over any shape of ρ) -----------------------------------
    def swarm_radius_bound(self, n: int | np.ndarray) -> tuple[str, np.ndarray]:
        """The radius the thesis' theorems give n robots on the complete graph with linear
        attraction g_a = a: ``(metric, bound)``.

        * bounded repulsion (A3, ``exponential``): every robot ends in the ball of radius
          (n - 1)β/(n a) around x̄ (Thm 3.2.2, the sharper radius of docs/theory.md §3.2), so the
          metric is ``"radius_max"``;
        * unbounded repulsion (A3b, ``inverse_square``): the rms deviation is at most, and at
          every equilibrium exactly, sqrt((n - 1) b / (2 n a)) (Thm 3.2.3 with equality), so
          the metric is ``"radius_rms"``.

        ``n`` may be an array (alive robots per swarm); n < 2 gives 0.
        """
        n = np.maximum(np.asarray(n, dtype=float), 1.0)
        if self.bounded_repulsion:
            return "radius_max", (n - 1.0) * self.beta / (n * self.a)
        return "radius_rms", np.sqrt((n - 1.0) * self.b / (2.0 * n * self.a))

    def g_a(self, rho: np.ndarray) -> np.ndarray:
        """Attraction gain ``g_a(ρ) = a``."""
        return np.full_like(np.asarray(rho, dtype=float), self.a)

    def g_r(self, rho: np.ndarray) -> np.ndarray:
        """Repulsion gain ``g_r(ρ)`` (finite at ρ = 0, see the module docstring)."""
        rho = np.asarray(rho, dtype=float)
        if self.family == "exponential":
            return self.b * np.exp(-(rho * rho) / self.c)
        r = np.maximum(rho, self.min_distance)
        return self.b / (r * r)

    def coefficient(self, rho: np.ndarray) -> np.ndarray:
        """``g_a(ρ) - g_r(ρ)``: positive beyond δ (attraction), negative inside (repulsion)."""
        return self.a - self.g_r(rho)

    def potential(self, rho: np.ndarray) -> np.ndarray:
        """Pair potential ``J(ρ) = J_a(ρ) - J_r(ρ)`` (assumption A2), minimum at δ."""
        rho = np.asarray(rho, dtype=float)
        if self.family == "exponential":
            if rho.ndim == 0:
                return 0.5 * self.a * rho * rho + 0.5 * self.b * self.c * np.exp(-(rho * rho) / self.c)
            # 0.5·a·ρ² + 0.5·b·c·exp(-ρ²/c), evaluated in place (same operations, same order)
            sq = rho * rho
            rep = np.negative(sq)
            rep /= self.c
            np.exp(rep, out=rep)
            rep *= 0.5 * self.b * self.c
            att = (0.5 * self.a) * rho
            att *= rho
            att += rep
            return att
        r = np.maximum(rho, self.min_distance)
        return 0.5 * self.a * r * r - self.b * np.log(r)

    def g(self, y: np.ndarray) -> np.ndarray:
        """The vector interaction ``g(y) = -y·[g_a(||y||) - g_r(||y||)]``, y of shape ``(..., d)``."""
        y = np.asarray(y, dtype=float)
        rho = np.sqrt(np.einsum("...k,...k->...", y, y))
        return -y * self.coefficient(rho)[..., None]

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (for configs and reports)."""
        return {"family": self.family, "a": self.a, "b": self.b, "c": self.c}


def make_interaction(spec: Interaction | Mapping[str, Any] | str | None) -> Interaction:
    """Build an :class:`Interaction` from an instance, a mapping of its fields, or a family name."""
    if spec is None:
        return Interaction()
    if isinstance(spec, Interaction):
        return spec
    if isinstance(spec, str):
        return Interaction(family=spec) if spec == "exponential" else Interaction(
            family=spec, a=0.5, b=0.5)
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"family", "a", "b", "c", "min_distance"}
        if unknown:
            raise ValueError(f"interaction got unknown keys {sorted(unknown)}; allowed: "
                             "family, a, b, c, min_distance")
        return Interaction(**dict(spec))
    raise ValueError(f"interaction must be an Interaction, a dict or a family name in "
                     f"{list(FAMILIES)}, got {type(spec).__name__}")


def interaction_forces(interaction: Interaction, pos: np.ndarray, dist: np.ndarray,
                       weights: np.ndarray) -> np.ndarray:
    """Local aggregation input ``u_i = Σ_j w_ij g(x_i - x_j)`` (Eqs. 3.2.1, 3.3.1, 3.3.37).

    Uses ``Σ_j c_ij (x_i - x_j) = (Σ_j c_ij) x_i - (C x)_i`` so no ``(N, N, d)`` tensor is built.

    Args:
        interaction: the law g.
        pos: positions ``(..., N, d)``.
        dist: pairwise distances ``(..., N, N)``.
        weights: neighbour weights ``(..., N, N)``, e.g. the boolean proximity adjacency
            (must be zero on the diagonal).

    Returns:
        ``u`` of shape ``(..., N, d)``.
    """
    # a coincident partner contributes g(0) = 0 exactly (its huge inverse-square coefficient
    # would otherwise leave a rounding residue in the matrix form)
    coef = np.where(dist > 0, interaction.coefficient(dist) * weights, 0.0)
    return coef @ pos - coef.sum(axis=-1)[..., None] * pos
