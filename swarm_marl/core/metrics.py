"""Swarm metrics (pure functions of batched arrays), one value per swarm, shape ``(B,)``."""

from __future__ import annotations

import numpy as np

from swarm_marl.core.geometry import deviations

__all__ = ["NO_PAIR", "cohesion_metrics", "min_pairwise_distance", "collision_pairs"]


def cohesion_metrics(pos: np.ndarray, alive: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Max and RMS distance to the barycenter (``max_i ||e_i||`` and ``sqrt(mean ||e_i||²)``).

    Args:
        pos: positions ``(..., N, d)``.
        alive: optional ``(..., N)`` mask (``None``: everyone).
    """
    e = deviations(pos, alive)
    r2 = np.einsum("...k,...k->...", e, e)
    if alive is None:
        return {"radius_max": np.sqrt(r2.max(axis=-1)),
                "radius_rms": np.sqrt(r2.sum(axis=-1) / r2.shape[-1])}  # = mean, bit for bit
    r2 = r2 * alive
    cnt = np.maximum(alive.sum(axis=-1), 1)
    return {"radius_max": np.sqrt(r2.max(axis=-1)), "radius_rms": np.sqrt(r2.sum(axis=-1) / cnt)}


def _pair_dist(dist: np.ndarray, alive: np.ndarray | None) -> np.ndarray:
    """Distances with ``inf`` on the diagonal and for pairs involving a dead robot."""
    n = dist.shape[-1]
    out = dist + _inf_diag(n)
    if alive is not None:
        out = np.where(alive[..., :, None] & alive[..., None, :], out, np.inf)
    return out


#: ``min_pairwise_distance`` of a swarm with fewer than two alive robots (no pair to measure)
NO_PAIR = -1.0


def min_pairwise_distance(dist: np.ndarray, alive: np.ndarray | None = None) -> np.ndarray:
    """Smallest distance between two alive robots; ``NO_PAIR`` (-1) with fewer than two."""
    if dist.shape[-1] < 2:
        return np.full(dist.shape[:-2], NO_PAIR)
    out = _pair_dist(dist, alive).min(axis=(-2, -1))
    return np.where(np.isinf(out), NO_PAIR, out)


def collision_pairs(dist: np.ndarray, alive: np.ndarray | None, collision_distance: float) -> np.ndarray:
    """Number of unordered pairs of alive robots closer than ``collision_distance``."""
    return (_pair_dist(dist, alive) < collision_distance).sum(axis=(-2, -1)) // 2


_INF_DIAG: dict[int, np.ndarray] = {}


def _inf_diag(n: int) -> np.ndarray:
    if n not in _INF_DIAG:
        m = np.zeros((n, n))
        np.fill_diagonal(m, np.inf)
        _INF_DIAG[n] = m
    return _INF_DIAG[n]
