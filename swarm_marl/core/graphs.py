"""Undirected proximity graphs of a batch of swarms (thesis Sec. 3.1, Eq. 3.1.2).

An edge {i, j} exists iff ``||x_i - x_j|| <= r`` (non-strict) for the visibility radius r.
All functions broadcast over leading batch axes: adjacency matrices are ``(..., N, N)``.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components as _cc

__all__ = [
    "proximity_adjacency",
    "degree",
    "laplacian",
    "algebraic_connectivity",
    "connected_components",
    "num_edges",
]

#: above this many robots λ2 is computed with sparse shift-invert Lanczos instead of a dense
#: eigen-decomposition (same value to solver tolerance; O(N·degree) memory).
DENSE_EIG_MAX_N = 400

#: graphs up to this size are labelled by a batched boolean transitive closure (matmuls);
#: larger ones by scipy's connected_components on the block-diagonal batch graph.
DENSE_CLOSURE_MAX_N = 24


def proximity_adjacency(dist: np.ndarray, radius: float, alive: np.ndarray | None = None) -> np.ndarray:
    """Boolean adjacency of the proximity graph G(t): ``dist_ij <= radius``, no self loops.

    Args:
        dist: pairwise distances ``(..., N, N)``.
        radius: visibility radius r > 0.
        alive: optional ``(..., N)`` mask; robots that are not alive have no edges.
    """
    adj = dist <= radius
    n = dist.shape[-1]
    idx = np.arange(n)
    adj[..., idx, idx] = False
    if alive is not None:
        adj &= alive[..., :, None] & alive[..., None, :]
    return adj


def degree(adj: np.ndarray) -> np.ndarray:
    """Degrees ``D_i = |N_i|`` (or weighted degrees), shape ``(..., N)``."""
    return adj.sum(axis=-1)


def num_edges(adj: np.ndarray) -> np.ndarray:
    """Number of undirected edges ``|E|`` of a symmetric adjacency, shape ``(...)``."""
    return adj.sum(axis=(-2, -1)) // 2 if adj.dtype == bool else adj.sum(axis=(-2, -1)) / 2


def laplacian(adj: np.ndarray) -> np.ndarray:
    """Graph Laplacian ``L = D - A`` (rows sum to zero); weighted if ``adj`` holds weights."""
    a = adj.astype(float)
    lap = -a
    n = a.shape[-1]
    idx = np.arange(n)
    lap[..., idx, idx] += a.sum(axis=-1)
    return lap


def connected_components(adj: np.ndarray, alive: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of each swarm's graph.

    All swarms of the batch are labelled in one call by treating them as one block-diagonal
    graph (no Python loop over swarms). Robots that are not alive are not counted.

    Args:
        adj: boolean adjacency ``(..., N, N)``.
        alive: optional ``(..., N)`` mask.

    Returns:
        ``(count, labels)``: number of components ``(...)`` (int64) and per-robot labels
        ``(..., N)``: the lowest robot index of the robot's component (dead robots get -1).
    """
    batch_shape = adj.shape[:-2]
    n = adj.shape[-1]
    flat = adj.reshape(-1, n, n)
    b = flat.shape[0]
    if alive is not None:
        am = np.broadcast_to(alive, adj.shape[:-1]).reshape(b, n)
        flat = flat & am[:, :, None] & am[:, None, :]
    if n <= DENSE_CLOSURE_MAX_N:
        labels = _labels_by_closure(flat)
    else:
        labels = _labels_by_scipy(flat)
    roots = labels == np.arange(n)
    if alive is not None:
        alive_f = np.broadcast_to(alive, adj.shape[:-1]).reshape(b, n)
        labels = np.where(alive_f, labels, -1)
        roots &= alive_f
    count = roots.sum(axis=1)
    return count.reshape(batch_shape), labels.reshape(batch_shape + (n,))


def _labels_by_closure(flat: np.ndarray) -> np.ndarray:
    """Lowest member index per robot via boolean transitive closure (small graphs)."""
    n = flat.shape[-1]
    reach = flat + _EYE32(n)
    for _ in range(_closure_rounds(n)):
        reach = reach @ reach
        np.minimum(reach, 1.0, out=reach)
    return np.argmax(reach, axis=-1)


def _closure_rounds(n: int) -> int:
    return max(1, int(np.ceil(np.log2(max(n - 1, 1)))))


_EYE: dict[int, np.ndarray] = {}


def _EYE32(n: int) -> np.ndarray:  # noqa: N802
    if n not in _EYE:
        _EYE[n] = np.eye(n, dtype=np.float32)
    return _EYE[n]


def _labels_by_scipy(flat: np.ndarray) -> np.ndarray:
    """Lowest member index per robot: one scipy call over the block-diagonal batch graph."""
    b, n, _ = flat.shape
    upper = flat & _upper_mask(n)
    nz = np.flatnonzero(upper)
    cols = (nz // (n * n)) * n + nz % n
    indptr = np.zeros(b * n + 1, np.int64)
    np.cumsum(upper.sum(axis=-1).ravel(), out=indptr[1:])
    graph = csr_matrix((np.ones(len(nz), np.int8), cols, indptr), shape=(b * n, b * n))
    ncomp, lab = _cc(graph, directed=True, connection="weak")
    comp_min = np.full(ncomp, n, dtype=np.int64)
    np.minimum.at(comp_min, lab, np.tile(np.arange(n), b))
    return comp_min[lab].reshape(b, n)


_UPPER: dict[int, np.ndarray] = {}


def _upper_mask(n: int) -> np.ndarray:
    if n not in _UPPER:
        _UPPER[n] = np.triu(np.ones((n, n), bool), 1)
    return _UPPER[n]


def algebraic_connectivity(adj: np.ndarray, components: np.ndarray | None = None,
                           alive: np.ndarray | None = None) -> np.ndarray:
    """Algebraic connectivity λ2(L) of the graph of alive robots, shape ``(...)``.

    λ2 > 0 iff the graph is connected. Disconnected graphs (``components > 1``) get exactly 0;
    fewer than two alive robots give 0. Dead robots (``alive`` False) are removed from the graph
    (not kept as isolated nodes). Small graphs use a batched dense ``eigvalsh``; graphs with more
    than ``DENSE_EIG_MAX_N`` robots use scipy's sparse shift-invert Lanczos.

    Args:
        adj: adjacency ``(..., N, N)`` (boolean or weighted, symmetric).
        components: optional precomputed component counts ``(...)`` (of the alive robots).
        alive: optional ``(..., N)`` mask.
    """
    n = adj.shape[-1]
    batch_shape = adj.shape[:-2]
    if alive is not None:
        am = np.broadcast_to(alive, adj.shape[:-1])
        adj = np.where(am[..., :, None] & am[..., None, :], adj, 0)
        n_dead = (~am).sum(axis=-1)
    else:
        n_dead = np.zeros(batch_shape, np.int64)
    if n < 2:
        return np.zeros(batch_shape)
    if components is None:
        components, _ = connected_components(adj != 0, alive)
    connected = (np.asarray(components) == 1) & (n - n_dead >= 2)
    out = np.zeros(batch_shape)
    if not connected.any():
        return out
    sub = adj[connected]
    dead = np.asarray(n_dead)[connected]
    if n <= DENSE_EIG_MAX_N:
        vals = np.linalg.eigvalsh(laplacian(sub))
        # dead robots are isolated nodes: skip their zero eigenvalues
        out[connected] = np.maximum(np.take_along_axis(vals, (dead + 1)[..., None], axis=-1)[..., 0], 0.0)
        return out
    res = []
    for a, am in zip(sub, np.broadcast_to(alive, adj.shape[:-1])[connected] if alive is not None
                     else [None] * len(sub)):  # large swarms come one at a time
        rows, cols = np.nonzero(np.triu(a, 1))
        res.append(sparse_algebraic_connectivity(rows, cols, n, am, 1))
    out[connected] = res
    return out


def sparse_algebraic_connectivity(rows: np.ndarray, cols: np.ndarray, n: int,
                                  alive: np.ndarray | None = None, components: int = 1) -> float:
    """λ2 of one graph given as undirected edges ``rows[e] < cols[e]`` (alive robots only).

    Uses scipy's shift-invert Lanczos on the Laplacian of the alive robots (O(N·degree) memory).
    """
    from scipy.sparse import coo_matrix, diags
    from scipy.sparse.linalg import eigsh

    keep = np.arange(n) if alive is None else np.flatnonzero(alive)
    m = len(keep)
    if components != 1 or m < 2:
        return 0.0
    remap = np.full(n, -1)
    remap[keep] = np.arange(m)
    r, c = remap[rows], remap[cols]
    w = np.ones(len(r))
    a = coo_matrix((np.r_[w, w], (np.r_[r, c], np.r_[c, r])), shape=(m, m)).tocsr()
    lap = (diags(np.asarray(a.sum(axis=1)).ravel()) - a).tocsc()
    if m <= 3:
        return max(float(np.linalg.eigvalsh(lap.toarray())[1]), 0.0)
    vals = eigsh(lap, k=2, sigma=-1e-3, which="LM", return_eigenvectors=False)
    return max(float(np.sort(vals)[1]), 0.0)
