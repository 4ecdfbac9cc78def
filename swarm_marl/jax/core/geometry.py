"""Pairwise geometry, saturation and the single integrator of one swarm (thesis Eqs. 3.1.1,
3.1.2, 4.1.1; :mod:`swarm_marl.core.geometry` and :mod:`swarm_marl.core.saturation`)."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["TINY", "barycenter", "integrate", "norm", "pairwise_distances", "saturate"]

#: smallest positive normal float32: the divide-by-zero guard where numpy uses 1e-300
TINY = float(jnp.finfo(jnp.float32).tiny)


def norm(v: jnp.ndarray) -> jnp.ndarray:
    """Euclidean norm over the last axis."""
    return jnp.sqrt(jnp.sum(v * v, axis=-1))


def pairwise_distances(pos: jnp.ndarray) -> jnp.ndarray:
    """``||x_i - x_j||`` ``(..., N, N)``, summed in coordinate order like the numpy kernel."""
    out = None
    for m in range(pos.shape[-1]):
        c = pos[..., m]
        diff = c[..., :, None] - c[..., None, :]
        out = diff * diff if out is None else out + diff * diff
    return jnp.sqrt(out)


def barycenter(pos: jnp.ndarray, alive: jnp.ndarray) -> jnp.ndarray:
    """Barycenter of the alive robots ``(..., d)`` (the origin when none is alive)."""
    w = alive.astype(pos.dtype)[..., None]
    count = jnp.maximum(w.sum(axis=-2), 1.0)
    return (pos * w).sum(axis=-2) / count


def saturate(actions: jnp.ndarray, model: str, max_speed: float):
    """Applied velocities of normalised actions and where the model acted (Eq. 4.1.1).

    ``model`` is static: ``"norm"`` (``||v|| <= k``), ``"box"`` (per axis) or ``"smooth"``
    (``k·a/(1 + ||a||)``); see :func:`swarm_marl.core.saturation.saturate`.
    """
    if model == "norm":
        speed = norm(actions)
        scale = max_speed / jnp.maximum(speed, 1.0)
        return actions * scale[..., None], speed > 1.0
    if model == "box":
        clipped = jnp.clip(actions, -1.0, 1.0)
        return max_speed * clipped, jnp.any(clipped != actions, axis=-1)
    if model == "smooth":
        speed = norm(actions)
        return actions * (max_speed / (1.0 + speed))[..., None], speed > 0.0
    raise ValueError(f"saturation must be one of ['norm', 'box', 'smooth'], got {model!r}")


def integrate(pos: jnp.ndarray, vel: jnp.ndarray, dt: float) -> jnp.ndarray:
    """Single-integrator step ``x + dt·v`` (Eq. 3.1.1)."""
    return pos + dt * vel
