"""Local perception: the K nearest visible neighbours of every robot.

A robot sees another iff their distance is ``<= r`` (the proximity graph of Eq. 3.1.2).
Slots are sorted by distance, ties broken by the lower robot index, so the dense path here
and the spatial-index path for large swarms give identical results.
"""

from __future__ import annotations

import numpy as np

__all__ = ["select_neighbors", "gather_relative"]


def select_neighbors(dist: np.ndarray, adj: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices, validity mask and distances of the ``k`` nearest visible neighbours.

    Args:
        dist: pairwise distances ``(..., N, N)``.
        adj: boolean visibility ``(..., N, N)`` (no self loops).
        k: number of slots, ``0 <= k <= N - 1``.

    Returns:
        ``(idx, mask, nd)`` of shape ``(..., N, k)``: neighbour indices (a robot's own index in
        empty slots), True for filled slots, and their distances (0 in empty slots).
    """
    n = dist.shape[-1]
    shape = dist.shape[:-1] + (k,)
    if k == 0:
        return np.zeros(shape, np.int64), np.zeros(shape, bool), np.zeros(shape)
    masked = np.where(adj, dist, np.inf)
    # a stable full sort: ties (equal distances) keep the lower index first, for every k
    idx = np.argsort(masked, axis=-1, kind="stable")[..., :k]
    nd = np.take_along_axis(masked, idx, axis=-1)
    mask = np.isfinite(nd)
    own = np.broadcast_to(np.arange(n)[:, None], shape)
    idx = np.where(mask, idx, own)
    nd = np.where(mask, nd, 0.0)
    return idx, mask, nd


def gather_relative(values: np.ndarray, idx: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Neighbour values relative to each robot, ``values[j] - values[i]``, zero in empty slots.

    Args:
        values: per-robot vectors ``(B, N, m)``.
        idx: neighbour indices ``(B, N, K)`` from :func:`select_neighbors`.
        mask: slot validity ``(B, N, K)``.

    Returns:
        ``(B, N, K, m)``.
    """
    b, n, m = values.shape
    flat_idx = idx + (np.arange(b) * n)[:, None, None]
    rel = np.take(values.reshape(b * n, m), flat_idx, axis=0)
    rel -= values[:, :, None, :]
    rel *= mask[..., None]
    return rel
