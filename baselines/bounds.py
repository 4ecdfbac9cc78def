"""Theorem bounds of the thesis: cohesion radii and finite entry times (docs/theory.md §3.2-§4.2, §10).

Pure functions of scalars or arrays (they broadcast over batch axes). Each docstring names the
equation and its provenance: **[T]** read in the thesis (symbols restored as in theory §10.1),
**[L]** literature (Gazi-Passino), **[R]** reconstructed for a part the thesis text is missing
(derivation in docs/theory.md, verified numerically), **[U]** unknown (a documented choice, not
the thesis' value); docs/theory.md §0.1 explains the tags.

Symbols (theory §3.1): ``n`` robots, ``a`` the linear attraction gain (``α`` in A4), ``β`` the
repulsion bound (A3: ``ρ g_r(ρ) <= β``; A3b: ``g_r(ρ) <= β/ρ²``), ``Δ_max`` the maximum degree,
``|E|`` the number of undirected edges, ``λ_2`` the algebraic connectivity, ``e`` the stacked
deviations from the barycenter, ``||e||`` their Euclidean norm.

Bounds that need a connected graph raise ``ValueError`` when given ``λ_2 <= 0``: the
precondition is checked, not assumed.
"""

from __future__ import annotations

import numpy as np

from swarm_marl.core.geometry import deviations, pairwise_distances
from swarm_marl.core.graphs import (
    algebraic_connectivity,
    connected_components,
    laplacian,
    num_edges,
    proximity_adjacency,
)
from swarm_marl.core.interactions import Interaction

__all__ = [
    "GraphQuantities",
    "attraction_laplacian",
    "complete_graph_unbounded_bound",
    "deviation_norm",
    "finite_time_entry",
    "finite_time_radius",
    "gazi_passino_entry_time",
    "gazi_passino_radius",
    "graph_quantities",
    "local_bound",
    "local_bound_linear",
    "printed_remark_3_3_2",
    "saturated_finite_time_radius",
    "saturated_lambda_min_estimate",
    "saturated_printed_bound",
    "saturated_reconstructed_bound",
    "saturation_factor_bound",
    "symmetric_part_mu",
    "unbounded_local_bound",
    "unbounded_rms_bound",
    "virtual_robot_equilibrium_bound",
    "virtual_robot_printed_bound",
    "virtual_robot_saturation_factor_bound",
]


def _pos(x, name):
    arr = np.asarray(x, dtype=float)
    if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be finite and > 0, got {x!r}")
    return arr


def _lambda(x, name="lambda2"):
    arr = np.asarray(x, dtype=float)
    if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be finite and > 0 (the graph must be connected / the "
                         f"quadratic form positive on 1^⊥), got {x!r}")
    return arr


def _n(n):
    arr = np.asarray(n)
    if np.any(arr < 2):
        raise ValueError(f"n must be >= 2, got {n!r}")
    return arr.astype(float)


def _out(x):
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x


# ---------------------------------------------------------------------------------------------
# graph helpers
# ---------------------------------------------------------------------------------------------
class GraphQuantities:
    """Graph quantities the bounds need, for a batch of proximity graphs.

    Attributes:
        adj: boolean adjacency ``(..., N, N)``.
        delta_max: maximum degree ``Δ_max(G)`` ``(...)``.
        num_edges: undirected edge count ``|E|`` ``(...)``.
        components: number of connected components ``(...)``.
        connected: ``components == 1`` ``(...)``.
        lambda2: algebraic connectivity ``λ_2(L_G)`` ``(...)`` (0 when disconnected).
    """

    def __init__(self, adj: np.ndarray) -> None:
        self.adj = np.asarray(adj, dtype=bool)
        self.delta_max = self.adj.sum(axis=-1).max(axis=-1)
        self.num_edges = num_edges(self.adj)
        self.components = connected_components(self.adj)[0]
        self.connected = self.components == 1
        self.lambda2 = algebraic_connectivity(self.adj, self.components)


def graph_quantities(pos: np.ndarray, radius: float | None = None,
                     adjacency: np.ndarray | None = None) -> GraphQuantities:
    """:class:`GraphQuantities` of the proximity graph of ``pos`` (or of a given adjacency)."""
    if adjacency is None:
        if radius is None:
            raise ValueError("graph_quantities needs radius or adjacency")
        adjacency = proximity_adjacency(pairwise_distances(np.asarray(pos, float)), radius)
    return GraphQuantities(adjacency)


def deviation_norm(pos: np.ndarray) -> np.ndarray:
    """``||e|| = sqrt(Σ_i ||x_i - x̄||²)`` for positions ``(..., N, d)`` (theory §3.1)."""
    e = deviations(np.asarray(pos, float))
    return np.sqrt(np.einsum("...ik,...ik->...", e, e))


# ---------------------------------------------------------------------------------------------
# Sec. 3.2: fully connected swarm
# ---------------------------------------------------------------------------------------------
def gazi_passino_radius(beta, a, n=None):
    """Thm 3.2.2 radius ``ε = β/a`` [T]; with ``n`` the sharper ``(n-1)β/(n a)`` [L].

    Every robot enters and stays in ``||x_i - x̄|| <= ε`` (linear attraction ``g_a = a``,
    bounded repulsion A3). The sharper radius follows from
    ``V̇_i <= -a n ||e_i||² + (n-1) β ||e_i||`` (theory §3.2).
    """
    beta, a = _pos(beta, "beta"), _pos(a, "a")
    if n is None:
        return _out(beta / a)
    n = _n(n)
    return _out((n - 1) * beta / (n * a))


def gazi_passino_entry_time(pos0: np.ndarray, beta, a):
    """Thm 3.2.2 finite-time bound, Eq. (3.2.3) [T]: ``t̄ = max_i -(1/(2a)) ln(ε²/(2 V_i(0)))``.

    ``V_i = ½||e_i||²`` and ``ε = β/a``; every robot is inside ``ε`` for ``t >= t̄`` (a
    negative ``t̄`` means all robots start inside).

    Args:
        pos0: initial positions ``(..., N, d)``.
        beta: repulsion bound β (A3).
        a: attraction gain.

    Returns:
        ``t̄`` of shape ``(...)``.
    """
    beta, a = _pos(beta, "beta"), _pos(a, "a")
    eps = beta / a
    e = deviations(np.asarray(pos0, float))
    v0 = 0.5 * np.einsum("...ik,...ik->...i", e, e)
    t = -(1.0 / (2.0 * a)) * np.log(eps**2 / np.maximum(2.0 * v0, 1e-300))
    return _out(t.max(axis=-1))


def unbounded_rms_bound(a, b, n=None):
    """Thm 3.2.3 [T]: ``e_rms <= sqrt(b/(2a))``; with ``n`` the sharper ``sqrt((n-1)b/(2na))`` [R].

    For ``g_a >= a`` and ``g_r = b/ρ²`` (complete graph). With ``g_a ≡ a`` exactly the sharper
    value holds **with equality** at every equilibrium (theory §3.2).
    """
    a, b = _pos(a, "a"), _pos(b, "b")
    if n is None:
        return _out(np.sqrt(b / (2.0 * a)))
    n = _n(n)
    return _out(np.sqrt((n - 1) * b / (2.0 * n * a)))


# ---------------------------------------------------------------------------------------------
# Sec. 3.3: local interactions
# ---------------------------------------------------------------------------------------------
def local_bound(beta, delta_max, n, lambda2_ga):
    """Thm 3.3.2 / 3.3.4, Eq. (3.3.4) [T]: ``||e|| <= β Δ_max(G) sqrt(n) / λ_2(L_{g_a,G})``.

    Args:
        beta: repulsion bound β (A3).
        delta_max: maximum degree ``Δ_max(G)``.
        n: number of robots.
        lambda2_ga: algebraic connectivity of the ``g_a``-weighted Laplacian (> 0: connected).
    """
    beta = _pos(beta, "beta")
    return _out(beta * np.asarray(delta_max, float) * np.sqrt(_n(n)) / _lambda(lambda2_ga))


def local_bound_linear(beta, a, delta_max, n, lambda2):
    """Eq. (3.3.22) [T]: linear attraction ``g_a = a``: ``||e|| <= β Δ_max sqrt(n) / (a λ_2(L_G))``.

    Also the rigorous equilibrium check of the saturated law (theory §4.1.2, [R]): its equilibria
    are those of the unsaturated law, so at convergence this bound holds on the final graph.
    """
    a = _pos(a, "a")
    return local_bound(beta, delta_max, n, a * _lambda(lambda2))


def unbounded_local_bound(beta, alpha, num_edges, lambda2, printed: bool = False):
    """Thm 3.3.3 / 3.3.5, Eq. (3.3.35): ``||e|| <= sqrt(β |E| / (α λ_2(L_G)))``.

    The extraction prints ``sqrt(|E| / λ_2(L_G))`` [T]; the constants α (A4) and β (A3b) are
    restored from the derivation ``V̇ <= -α λ_2 ||e||² + β|E|`` [R] (theory §3.3.1, §10.1). For
    ``g_a = a``, ``g_r = b/ρ²``: ``α = a``, ``β = b``.

    Args:
        beta: A3b constant β.
        alpha: A4 constant α.
        num_edges: ``|E|`` (undirected).
        lambda2: ``λ_2(L_G)`` (> 0).
        printed: return the printed form ``sqrt(|E|/λ_2)`` instead (constants normalised to 1).
    """
    lam = _lambda(lambda2)
    m = np.asarray(num_edges, float)
    if printed:
        return _out(np.sqrt(m / lam))
    return _out(np.sqrt(_pos(beta, "beta") * m / (_pos(alpha, "alpha") * lam)))


def complete_graph_unbounded_bound(beta, alpha, n):
    """Remark 3.3.2, corrected (theory §10.1) [R]: ``||e|| <= sqrt(β (n-1) / (2α))``.

    On the complete graph ``|E| = n(n-1)/2`` and ``λ_2 = n``. With ``g_a ≡ a`` and
    ``g_r = b/ρ²`` the bound is tight at equilibrium (``1.5000`` for n=10, a=1, b=0.5).
    """
    n = _n(n)
    return _out(np.sqrt(_pos(beta, "beta") * (n - 1) / (2.0 * _pos(alpha, "alpha"))))


def printed_remark_3_3_2(n):
    """Remark 3.3.2 as the extraction prints it, ``sqrt(n/2)`` [T] (wrong: see theory §10.1)."""
    return _out(np.sqrt(_n(n) / 2.0))


def finite_time_radius(beta, delta, n, lambda_min):
    """Theory §3.3.3 [R]: ``ρ = β Δ sqrt(n) / λ_min`` with ``λ_min <= a λ_2(L_G(t))``, ``Δ >= Δ_max(t)``."""
    return local_bound(beta, delta, n, lambda_min)


def finite_time_entry(e0_norm, rho, lambda_min, theta=0.5):
    """Theory §3.3.3 / §4.1.3 [R]: entry time bound into ``||e|| <= (1+θ)ρ``.

    ``t* = (1+θ)/(2 λ_min θ) · ln(||e(0)||² / ((1+θ)ρ)²)``, clipped at 0 (already inside).
    Whenever ``||e|| >= (1+θ)ρ``, ``V̇ <= -2 λ_min θ/(1+θ) V`` with ``V = ½||e||²``.

    Args:
        e0_norm: ``||e(0)||``.
        rho: the radius ρ of :func:`finite_time_radius` / :func:`saturated_finite_time_radius`.
        lambda_min: uniform lower bound of the attraction quadratic form along the run (> 0).
        theta: margin ``θ > 0``.
    """
    lam = _lambda(lambda_min, "lambda_min")
    theta = _pos(theta, "theta")
    rho = _pos(rho, "rho")
    e0 = np.asarray(e0_norm, float)
    ratio = np.maximum(e0, 1e-300) ** 2 / ((1 + theta) * rho) ** 2
    t = (1 + theta) / (2 * lam * theta) * np.log(ratio)
    return _out(np.maximum(t, 0.0))


# ---------------------------------------------------------------------------------------------
# Sec. 4.1: saturated law
# ---------------------------------------------------------------------------------------------
def attraction_laplacian(interaction: Interaction, pos: np.ndarray, adj: np.ndarray,
                         u: np.ndarray, k: float) -> np.ndarray:
    """The non-symmetric ``L_{h_a}`` of Thm 4.1.2 (theory §4.1.2) [R].

    Edge weight as seen by robot i: ``h_a(i,j) = k g_a(||x_i - x_j||) / (1 + ||u_i||)``, i.e.
    ``L_{h_a} = k diag(1/(1 + ||u_i||)) L_{g_a,G}`` (row i scaled by robot i's saturation).

    Args:
        interaction: the law g.
        pos: positions ``(..., N, d)``.
        adj: adjacency ``(..., N, N)``.
        u: the (unsaturated) inputs ``u_i`` ``(..., N, d)`` (for 4.2: ``u_i + u_i^o``).
        k: saturation gain.

    Returns:
        ``(..., N, N)``.
    """
    dist = pairwise_distances(np.asarray(pos, float))
    w = interaction.g_a(dist) * np.asarray(adj, bool)
    s = 1.0 / (1.0 + np.sqrt(np.einsum("...k,...k->...", u, u)))
    return k * s[..., :, None] * laplacian(w)


def symmetric_part_mu(lap: np.ndarray) -> np.ndarray:
    """``μ``: smallest eigenvalue of ``½(L + Lᵀ)`` restricted to ``1^⊥`` (theory §4.1.2, §10.5) [R].

    The safe reading of "λ_2(L_{h_a})" for the non-symmetric ``L_{h_a}``: ``eᵀ(L⊗I)e >= μ||e||²``
    for every centred ``e``. For a symmetric Laplacian it equals λ_2. May be ``<= 0`` (then the
    Thm 4.1.2 bound is void).

    Args:
        lap: ``(..., N, N)``.

    Returns:
        ``(...)``.
    """
    lap = np.asarray(lap, float)
    n = lap.shape[-1]
    sym = 0.5 * (lap + np.swapaxes(lap, -1, -2))
    # orthonormal basis of 1^⊥: the last n-1 columns of a Householder-type QR of [1 | I]
    q, _ = np.linalg.qr(np.concatenate([np.ones((n, 1)), np.eye(n)[:, : n - 1]], axis=1))
    basis = q[:, 1:]
    proj = np.swapaxes(basis, -1, -2) @ sym @ basis
    return np.linalg.eigvalsh(proj)[..., 0]


def saturated_printed_bound(beta, n, lambda2_ha):
    """Thm 4.1.2 as printed: ``||x - x̄|| <= β (n-1) / λ_2(L_{h_a,G(t)})`` [T, constant β restored].

    Read ``λ_2(L_{h_a})`` as :func:`symmetric_part_mu` (theory §10.5). At a converged state
    ``1 + ||u_i|| = 1``, so ``L_{h_a} = k a L_G`` and the value is ``β(n-1)/(k a λ_2(L_G))``.
    Whether the printed form absorbs ``k`` and ``sqrt(n)`` is unknown [U]; use
    :func:`local_bound_linear` (the equilibrium bound of theory §4.1.2) for hard assertions.
    """
    return _out(_pos(beta, "beta") * (_n(n) - 1) / _lambda(lambda2_ha, "lambda2_ha"))


def saturated_reconstructed_bound(beta, n, k, mu, delta=None):
    """Thm 4.1.2, reconstructed derivation (theory §4.1.2) [R]: ``||e|| <= k β Δ sqrt(n) / μ``.

    ``Δ`` defaults to ``n - 1`` (the thesis' ``D_i <= n-1``); ``μ`` is the lower bound of the
    ``L_{h_a}`` quadratic form (:func:`symmetric_part_mu`).
    """
    n_ = _n(n)
    d = n_ - 1 if delta is None else np.asarray(delta, float)
    return _out(_pos(k, "k") * _pos(beta, "beta") * d * np.sqrt(n_) / _lambda(mu, "mu"))


def saturation_factor_bound(a, radius, beta, delta_max):
    """Theory §4.1.3 [R]: ``1 + ||u_i|| <= s̄ = 1 + Δ_max (a r + β)`` under local interaction.

    Every neighbour is within ``r``, so ``||u_i|| <= D_i (a r + β)`` (bounded repulsion A3).
    """
    return _out(1.0 + np.asarray(delta_max, float) * (_pos(a, "a") * _pos(radius, "radius")
                                                      + _pos(beta, "beta")))


def saturated_lambda_min_estimate(k, a, lambda2, sbar):
    """Theory §4.1.3 [R]: ``k a λ_2(L_G) / s̄``, the attraction rate when the ``s_i`` are nearly equal.

    Every weight satisfies ``h_a >= k a / s̄``, but because ``L_{h_a}`` is not symmetric this is
    **not** a rigorous lower bound of its quadratic form (theory §10.5); use
    :func:`symmetric_part_mu` along the run for an assertion.
    """
    return _out(_pos(k, "k") * _pos(a, "a") * _lambda(lambda2) / _pos(sbar, "sbar"))


def saturated_finite_time_radius(beta, n, k, lambda_min, delta=None):
    """Theory §4.1.3 [R]: ``ρ = k β Δ sqrt(n) / λ_min`` (``Δ`` defaults to ``n - 1``).

    Use with :func:`finite_time_entry`; ``λ_min`` is a uniform lower bound of the ``L_{h_a}``
    quadratic form along the run (e.g. ``min_t μ(t)``, or ``k a λ_2 / s̄``).
    """
    return saturated_reconstructed_bound(beta, n, k, lambda_min, delta)


# ---------------------------------------------------------------------------------------------
# Sec. 4.2: refined law with a single virtual robot
# ---------------------------------------------------------------------------------------------
def virtual_robot_printed_bound(beta, n, lambda2_ha):
    """Theory §4.2.2, "4.2 analogue" of Thm 4.1.2 [R]: ``||x - x̄|| <= β n / λ_2(L_{h_a,G(t)})``.

    One virtual robot per robot raises the repulsion budget from ``β(n-1)`` to ``β n``; ``x̄``
    is the barycenter of the real robots. Same ``k``/``sqrt(n)`` ambiguity as Thm 4.1.2 [U].
    """
    return _out(_pos(beta, "beta") * _n(n) / _lambda(lambda2_ha, "lambda2_ha"))


def virtual_robot_equilibrium_bound(beta, beta_o, a, delta_max, n, lambda2):
    """Theory §4.2.2 equilibrium bound [R]: ``||e|| <= (β Δ_max + β_o) sqrt(n) / (a λ_2(L_G))``.

    At an equilibrium ``Σ_j g(x_i - x_j) + u_i^o = 0``; ``β_o`` bounds ``||u_i^o||`` (``β`` if the
    virtual repulsion obeys A3; for an unbounded repulsion the measured ``max_i ||u_i^o||``).
    """
    beta_o = np.asarray(beta_o, float)
    if np.any(beta_o < 0) or np.any(~np.isfinite(beta_o)):
        raise ValueError(f"beta_o must be finite and >= 0, got {beta_o!r}")
    num = _pos(beta, "beta") * np.asarray(delta_max, float) + beta_o
    return _out(num * np.sqrt(_n(n)) / (_pos(a, "a") * _lambda(lambda2)))


def virtual_robot_saturation_factor_bound(a, radius, beta, delta_max):
    """Theory §4.2.3 [R]: ``s̄ = 1 + (Δ_max + 1)(a r + β)`` (one more, virtual, neighbour)."""
    return saturation_factor_bound(a, radius, beta, np.asarray(delta_max, float) + 1)
