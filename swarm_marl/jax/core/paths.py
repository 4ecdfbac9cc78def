"""Planar paths and the virtual-target guidance law in JAX (thesis Sec. 3.4; docs/theory.md
§3.4; :mod:`swarm_marl.core.paths` and :mod:`swarm_marl.core.guidance`).

:func:`path_frame` gives ``(P(s), ψ_p(s), c_c(s))`` of a numpy :class:`~swarm_marl.core.paths.Path`
(its fields and precomputed tables are static constants) at traced abscissae, with the same
formulas as the numpy classes; :func:`project` is the abscissa of the closest point (exact for
lines and circles; dense sampling plus safeguarded Newton steps otherwise, as
:meth:`Path.project`).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from swarm_marl.core.guidance import GuidanceGains
from swarm_marl.core.paths import _GL_W, _GL_X, Circle, Lemniscate, Path, StraightLine, Waypoints
from swarm_marl.core.paths import wrap_angle as np_wrap_angle
from swarm_marl.jax.core.dynamics import wrap_angle

__all__ = ["frenet_errors", "guidance_step", "path_frame", "project"]


def _lemniscate_derivs(path: Lemniscate, t):
    a = path.scale
    ct, st = jnp.cos(t), jnp.sin(t)
    s2, c2 = jnp.sin(2 * t), jnp.cos(2 * t)
    nx, nx1, nx2 = a * ct, -a * st, -a * ct
    ny, ny1, ny2 = 0.5 * a * s2, a * c2, -2.0 * a * s2
    if path.form == "gerono":
        return (nx, ny), (nx1, ny1), (nx2, ny2)
    D, D1, D2 = 1.0 + st * st, s2, 2.0 * c2

    def q(N, N1, N2):
        f = N / D
        f1 = N1 / D - N * D1 / D**2
        f2 = N2 / D - 2.0 * N1 * D1 / D**2 - N * D2 / D**2 + 2.0 * N * D1**2 / D**3
        return f, f1, f2

    x, x1, x2 = q(nx, nx1, nx2)
    y, y1, y2 = q(ny, ny1, ny2)
    return (x, y), (x1, y1), (x2, y2)


def _lemniscate_t(path: Lemniscate, s):
    tab_t = jnp.asarray(path._t, jnp.float32)
    tab_s = jnp.asarray(path._S, jnp.float32)

    def speed(t):
        _, (x1, y1), _ = _lemniscate_derivs(path, t)
        return jnp.hypot(x1, y1)

    def integral(lo, hi):
        half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
        nodes = mid[..., None] + half[..., None] * jnp.asarray(_GL_X, jnp.float32)
        return half * (speed(nodes) @ jnp.asarray(_GL_W, jnp.float32))

    sig = jnp.mod(s, path.length)
    k = jnp.clip(jnp.searchsorted(tab_s, sig, side="right") - 1, 0, path.table_size - 1)
    t0, s0 = tab_t[k], tab_s[k]
    t = t0 + (tab_t[k + 1] - t0) * (sig - s0) / (tab_s[k + 1] - s0)
    for _ in range(3):
        t = t - (s0 + integral(t0, t) - sig) / speed(t)
    return t


def path_frame(path: Path, s):
    """``(P(s) (..., 2), ψ_p(s), c_c(s))`` at abscissae ``s (...)``."""
    if isinstance(path, StraightLine):
        h = path.heading
        pt = jnp.stack([path.start[0] + s * math.cos(h), path.start[1] + s * math.sin(h)], -1)
        return pt, jnp.full(s.shape, float(np_wrap_angle(h))), jnp.zeros(s.shape)
    if isinstance(path, Circle):
        sign = 1.0 if path.ccw else -1.0
        th = sign * s / path.radius
        pt = jnp.stack([path.center[0] + path.radius * jnp.cos(th),
                        path.center[1] + path.radius * jnp.sin(th)], -1)
        return pt, wrap_angle(th + sign * math.pi / 2), jnp.full(s.shape, sign / path.radius)
    if isinstance(path, Lemniscate):
        (x, y), (x1, y1), (x2, y2) = _lemniscate_derivs(path, _lemniscate_t(path, s))
        pt = jnp.stack([path.center[0] + x, path.center[1] + y], -1)
        return pt, wrap_angle(jnp.arctan2(y1, x1)), (x1 * y2 - y1 * x2) / jnp.hypot(x1, y1) ** 3
    if isinstance(path, Waypoints):
        s0 = jnp.asarray(path._s0, jnp.float32)
        sig = jnp.mod(s, path.length) if path.closed else s
        k = jnp.clip(jnp.searchsorted(s0, sig, side="right") - 1, 0, len(path._s0) - 1)
        sig = sig - s0[k]
        q = jnp.asarray(path._q, jnp.float32)[k]
        h0 = jnp.asarray(path._h0, jnp.float32)[k]
        kap = jnp.asarray(path._kap, jnp.float32)[k]
        h = h0 + kap * sig
        arc = kap != 0.0
        ks = jnp.where(arc, kap, 1.0)
        dx = jnp.where(arc, (jnp.sin(h) - jnp.sin(h0)) / ks, sig * jnp.cos(h0))
        dy = jnp.where(arc, (jnp.cos(h0) - jnp.cos(h)) / ks, sig * jnp.sin(h0))
        return q + jnp.stack([dx, dy], -1), wrap_angle(h), kap
    raise ValueError(f"the JAX engine has no port of the path kind {type(path).__name__}")


def project(path: Path, x):
    """Abscissa of the closest path point to ``x (2,)`` (a periodic path's in ``[0, length)``)."""
    if isinstance(path, StraightLine):
        return ((x[0] - path.start[0]) * math.cos(path.heading)
                + (x[1] - path.start[1]) * math.sin(path.heading))
    if isinstance(path, Circle):
        th = jnp.arctan2(x[1] - path.center[1], x[0] - path.center[0])
        sign = 1.0 if path.ccw else -1.0
        return jnp.mod(sign * th * path.radius, path.length)
    grid = np.asarray(path._sample_grid())
    pts = jnp.asarray(path.point(grid), jnp.float32)
    diff = x[None, :] - pts
    s = jnp.asarray(grid, jnp.float32)[jnp.argmin(jnp.sum(diff * diff, axis=-1))]
    h = float(grid[1] - grid[0]) if grid.size > 1 else 1.0
    for _ in range(12):
        pt, a, cc = path_frame(path, s)
        d = pt - x
        t = jnp.stack([jnp.cos(a), jnp.sin(a)])
        nrm = jnp.stack([-jnp.sin(a), jnp.cos(a)])
        f = d @ t
        fp = 1.0 + cc * (d @ nrm)
        s = s + jnp.clip(-f / jnp.maximum(fp, 0.1), -h, h)
    return jnp.mod(s, path.length) if path.closed else s


def _errors(path, s, xb, psi_hat):
    pt, psi_p, cc = path_frame(path, s)
    d = xb - pt
    c, sn = jnp.cos(psi_p), jnp.sin(psi_p)
    s1 = d[..., 0] * c + d[..., 1] * sn
    y1 = -d[..., 0] * sn + d[..., 1] * c
    return s1, y1, wrap_angle(psi_hat - psi_p), cc


def frenet_errors(path: Path, s, xb, psi_hat):
    """``(s1, y1, ψ̃)`` of ``xb`` relative to the virtual target at ``s`` (Eq. 3.4.1)."""
    return _errors(path, s, xb, psi_hat)[:3]


def guidance_step(path: Path, gains: GuidanceGains, s, psi_hat, xb, dt: float):
    """``(s_next, ψ̂_next)``: one step of the swarm guidance law (Eqs. 3.4.2-3.4.4, theory
    §3.4.2 "Discrete form", :func:`swarm_marl.core.guidance.guidance_step`)."""
    s1, y1, psit, cc = _errors(path, s, xb, psi_hat)
    U, k1, k2, kphi, psia = gains.speed, gains.k1, gains.k2, gains.k_phi, gains.psi_a
    sdot = U * jnp.cos(psit) + k2 * s1
    y1dot = -cc * sdot * s1 + U * jnp.sin(psit)
    th = jnp.tanh(kphi * y1)
    phi = -psia * th
    phidot = -psia * kphi * (1.0 - th * th) * y1dot
    r = phidot - k1 * (psit - phi) + cc * sdot
    return s + dt * sdot, wrap_angle(psi_hat + dt * r)
