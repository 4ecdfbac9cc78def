"""Swarm metrics (pure functions of batched arrays), one value per swarm, shape ``(B,)``."""

from __future__ import annotations

import numpy as np

from swarm_marl.core.geometry import deviations

__all__ = ["cohesion_metrics", "min_pairwise_distance", "collision_pairs"]


def cohesion_metrics(pos: np.ndarray, alive: np.ndarray) -> dict[str, np.ndarray]:
    """Max and RMS distance to the barycenter (``max_i ||e_i||`` and ``sqrt(mean ||e_i||²)``)."""
    e = deviations(pos, alive)
    r2 = np.einsum("...k,...k->...", e, e) * alive
    cnt = np.maximum(alive.sum(axis=-1), 1)
    return {"radius_max": np.sqrt(r2.max(axis=-1)), "radius_rms": np.sqrt(r2.sum(axis=-1) / cnt)}


def min_pairwise_distance(dist: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Smallest distance between two alive robots; ``inf`` with fewer than two."""
    n = dist.shape[-1]
    pair = alive[..., :, None] & alive[..., None, :]
    pair[..., np.arange(n), np.arange(n)] = False
    return np.where(pair, dist, np.inf).min(axis=(-2, -1)) if n > 1 else np.full(dist.shape[:-2], np.inf)


def collision_pairs(dist: np.ndarray, alive: np.ndarray, collision_distance: float) -> np.ndarray:
    """Number of unordered pairs of alive robots closer than ``collision_distance``."""
    n = dist.shape[-1]
    close = (dist < collision_distance) & alive[..., :, None] & alive[..., None, :]
    close[..., np.arange(n), np.arange(n)] = False
    return close.sum(axis=(-2, -1)) // 2
