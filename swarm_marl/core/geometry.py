"""Pairwise geometry of a batch of swarms.

Every function broadcasts over leading batch axes: positions have shape ``(..., N, d)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "pairwise_displacements",
    "pairwise_distances",
    "barycenter",
    "deviations",
]


def pairwise_displacements(pos: np.ndarray) -> np.ndarray:
    """Displacements ``y_ij = x_i - x_j`` (the argument of g in Eq. (3.1.5)).

    Args:
        pos: positions, shape ``(..., N, d)``.

    Returns:
        Array of shape ``(..., N, N, d)`` with ``out[..., i, j, :] = pos[..., i, :] - pos[..., j, :]``.
    """
    return pos[..., :, None, :] - pos[..., None, :, :]


def pairwise_distances(pos: np.ndarray, disp: np.ndarray | None = None) -> np.ndarray:
    """Euclidean distances ``||x_i - x_j||``, shape ``(..., N, N)`` (zero on the diagonal).

    Computed one coordinate at a time (no ``(..., N, N, d)`` temporary), so each entry is
    ``sqrt(Σ_m (x_im - x_jm)²)`` summed in coordinate order; the spatial-index path for large
    swarms uses the same formula and gets bit-identical values.

    Args:
        pos: positions, shape ``(..., N, d)``.
        disp: optional precomputed :func:`pairwise_displacements` of ``pos``.
    """
    if disp is not None:
        return np.sqrt(np.einsum("...k,...k->...", disp, disp))
    out = None
    for m in range(pos.shape[-1]):
        c = pos[..., m]
        diff = c[..., :, None] - c[..., None, :]
        diff *= diff
        if out is None:
            out = diff
        else:
            out += diff
    return np.sqrt(out, out=out)


def barycenter(pos: np.ndarray, alive: np.ndarray | None = None) -> np.ndarray:
    """Barycenter ``x̄ = (1/n) Σ_i x_i`` (Sec. 3.1), over alive robots if a mask is given.

    Args:
        pos: positions, shape ``(..., N, d)``.
        alive: optional boolean mask ``(..., N)``; a swarm with no alive robot gets the origin.

    Returns:
        Array of shape ``(..., d)``.
    """
    if alive is None:
        return pos.sum(axis=-2) / pos.shape[-2]  # = pos.mean(axis=-2), bit for bit, cheaper
    w = alive.astype(pos.dtype)[..., None]
    count = np.maximum(w.sum(axis=-2), 1.0)
    return (pos * w).sum(axis=-2) / count


def deviations(pos: np.ndarray, alive: np.ndarray | None = None) -> np.ndarray:
    """Deviations from the barycenter ``e_i = x_i - x̄`` (Sec. 3.1), shape ``(..., N, d)``."""
    return pos - barycenter(pos, alive)[..., None, :]
