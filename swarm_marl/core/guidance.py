"""Virtual-target path-following guidance, single vehicle and swarm (thesis Sec. 3.4; docs/theory.md §3.4).

A virtual target moves along a :class:`~swarm_marl.core.paths.Path` with abscissa s. The
guided point (a vehicle, or the swarm barycenter x̄ in the swarm version) has the
Serret–Frenet errors (s_1 along-track, y_1 cross-track on the left normal) and the course
error ψ̃ = ψ̂ − ψ_p(s). The kinematic error model (Eq. 3.4.1) is

    ṡ_1 = −ṡ (1 − c_c y_1) + U cos ψ̃,    ẏ_1 = −c_c ṡ s_1 + U sin ψ̃,    dψ̃/dt = r − c_c ṡ,

and the control (Eqs. 3.4.2–3.4.4) is

    φ(y_1) = −ψ_a tanh(k_φ y_1),    r = φ̇ − k_1 (ψ̃ − φ) + c_c ṡ,    ṡ = U cos ψ̃ + k_2 s_1,

with φ̇ = −ψ_a k_φ (1 − tanh²(k_φ y_1)) ẏ_1 evaluated with the model. In the swarm version
(Eqs. 3.4.5–3.4.6) the heading ψ̂ is not measured but integrated from the commanded yaw
rate, ψ̂ = ∫ r dt, and every robot receives the guidance velocity
u_g = U [cos ψ̂, sin ψ̂]: ẋ_i = Σ_{j∈N_i} g(x_i − x_j) + u_g. With the symmetric unsaturated
law dx̄/dt = u_g exactly, so x̄ is a unicycle of speed U and heading ψ̂ (theory §3.4.2, §10.7).

:func:`guidance_step` is one step of the "Discrete form" of theory §3.4.2, batched over any
leading shape (usually ``(B,)``, one virtual target per swarm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_marl.core._validate import check_array, check_real
from swarm_marl.core.paths import Path, wrap_angle

__all__ = ["GuidanceGains", "frenet_errors", "guidance_step", "wrap_angle"]


@dataclass(frozen=True)
class GuidanceGains:
    """Gains of the virtual-target guidance law (Eqs. 3.4.2–3.4.4, 3.4.6).

    The thesis' values are unknown [U] (theory §3.4.2); the defaults are the scaled-down set of
    the ``path_following`` scenario.

    Args:
        speed: U = |u_g| > 0, the surge speed of the vehicle / formation (Eq. 3.4.6).
        k1: heading gain k_1 > 0 (Eq. 3.4.2).
        k2: virtual-target speed gain k_2 > 0 (Eq. 3.4.4).
        k_phi: approach-angle gain k_φ > 0, in 1/length (Eq. 3.4.3).
        psi_a: approach angle ψ_a, 0 < ψ_a < π/2 (Eq. 3.4.3).
    """

    speed: float = 0.4
    k1: float = 1.0
    k2: float = 1.0
    k_phi: float = 0.5
    psi_a: float = math.pi / 4

    def __post_init__(self) -> None:
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        s("speed", check_real("speed", self.speed, low=0.0, low_open=True))
        s("k1", check_real("k1", self.k1, low=0.0, low_open=True))
        s("k2", check_real("k2", self.k2, low=0.0, low_open=True))
        s("k_phi", check_real("k_phi", self.k_phi, low=0.0, low_open=True))
        s("psi_a", check_real("psi_a", self.psi_a, low=0.0, high=math.pi / 2, low_open=True,
                              high_open=True))


def _as_inputs(s, psi_hat, xb):
    s = check_array("s", s)
    psi_hat = check_array("psi_hat", psi_hat)
    xb = check_array("xb", xb)
    if xb.shape[-1:] != (2,):
        raise ValueError(f"xb must have shape (..., 2) (guidance is planar), got {xb.shape}")
    if s.shape != xb.shape[:-1] or psi_hat.shape != s.shape:
        raise ValueError(f"s {s.shape}, psi_hat {psi_hat.shape} and xb {xb.shape} must share "
                         "their leading shape")
    return s, psi_hat, xb


def _errors(path, s, xb, psi_hat):
    pt, psi_p, cc = path.frame(s)
    d = xb - pt
    c, sn = np.cos(psi_p), np.sin(psi_p)
    s1 = d[..., 0] * c + d[..., 1] * sn
    y1 = -d[..., 0] * sn + d[..., 1] * c
    return s1, y1, wrap_angle(psi_hat - psi_p), cc


def frenet_errors(path: Path, s: np.ndarray, xb: np.ndarray, psi_hat: np.ndarray):
    """Serret–Frenet errors of ``xb`` relative to the virtual target at abscissa ``s``.

    Args:
        path: the path.
        s: virtual-target abscissae ``(...)``.
        xb: guided points (barycenters) ``(..., 2)``.
        psi_hat: headings ψ̂ ``(...)``.

    Returns:
        ``(s1, y1, psi_tilde)``, each ``(...)``: s_1 = (x̄ − P(s))·t(s) along-track,
        y_1 = (x̄ − P(s))·n(s) cross-track (left normal positive), ψ̃ = wrap(ψ̂ − ψ_p(s)).
    """
    s, psi_hat, xb = _as_inputs(s, psi_hat, xb)
    return _errors(path, s, xb, psi_hat)[:3]


def guidance_step(path: Path, gains: GuidanceGains, s: np.ndarray, psi_hat: np.ndarray,
                  xb: np.ndarray, dt: float):
    """One discrete step of the swarm guidance law (theory §3.4.2 "Discrete form").

    Args:
        path: the path to follow.
        gains: the guidance gains.
        s: virtual-target abscissae ``(...)`` (e.g. ``(B,)``).
        psi_hat: integrated swarm headings ψ̂ ``(...)``.
        xb: barycenters x̄ ``(..., 2)``.
        dt: step length (> 0).

    Returns:
        ``(u_g, s_next, psi_hat_next, info)``: the guidance velocity
        u_g = U [cos ψ̂, sin ψ̂] ``(..., 2)`` to apply over this step (Eq. 3.4.6, with the
        current ψ̂), the next abscissa s + dt·ṡ, the next heading wrap(ψ̂ + dt·r), and
        ``info`` with ``s1``, ``y1``, ``psi_tilde``, ``phi``, ``r`` (yaw rate, Eq. 3.4.2)
        and ``sdot`` (target speed, Eq. 3.4.4), each ``(...)``.
    """
    dt = check_real("dt", dt, low=0.0, low_open=True)
    s, psi_hat, xb = _as_inputs(s, psi_hat, xb)
    s1, y1, psit, cc = _errors(path, s, xb, psi_hat)
    U, k1, k2, kphi, psia = gains.speed, gains.k1, gains.k2, gains.k_phi, gains.psi_a
    sdot = U * np.cos(psit) + k2 * s1
    y1dot = -cc * sdot * s1 + U * np.sin(psit)
    th = np.tanh(kphi * y1)
    phi = -psia * th
    phidot = -psia * kphi * (1.0 - th * th) * y1dot
    r = phidot - k1 * (psit - phi) + cc * sdot
    u_g = U * np.stack([np.cos(psi_hat), np.sin(psi_hat)], axis=-1)
    info = {"s1": s1, "y1": y1, "psi_tilde": psit, "phi": phi, "r": r, "sdot": sdot}
    return u_g, s + dt * sdot, wrap_angle(psi_hat + dt * r), info
