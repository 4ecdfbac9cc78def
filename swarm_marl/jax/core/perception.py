"""Perception of one swarm: the proximity graph, the K nearest visible neighbours, connected
components and the pair metrics, all dense (as :class:`swarm_marl.core.LocalGraph` on its
numpy path; thesis Eq. 3.1.2, docs/theory.md §3.1).

Dense means ``O(N²)`` memory and work per swarm (``O(N³ log N)`` for the components, by
boolean transitive closure): the right choice up to about :data:`DENSE_MAX_N` = 100 robots per
swarm, which is where batched training runs. Measured on a 2-core CPU (one aggregation step,
observations, rewards and metrics, per swarm): 0.011 ms at n = 10, 0.08 ms at 30, 0.56 ms at
100, then 12.6 ms at 300 and 0.3 s at 1000, where the closure dominates; the numba engine's
cell lists (:mod:`swarm_marl.core.accel`) are the choice for large swarms. Everything is
computed every step; XLA drops what nobody reads (λ2 only with ``compute_lambda2``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from swarm_marl.jax.core.geometry import TINY, pairwise_distances

__all__ = ["DENSE_MAX_N", "Graph", "algebraic_connectivity", "closure_labels", "field_of_view",
           "gather_relative", "is_connected", "perceive", "select_neighbors"]

#: the dense kernels are the right choice up to about this many robots per swarm (see the
#: module docstring; above it the ``O(N³ log N)`` closure of the components dominates a step)
DENSE_MAX_N = 100


class Graph(NamedTuple):
    """The step's perception (one swarm), computed once and read by every hook.

    Attributes:
        dist: ``(N, N)`` pairwise distances.
        adj: ``(N, N)`` proximity adjacency of the alive robots (``dist <= r``, no loops).
        sensed: ``(N, N)`` what each robot senses (``adj`` restricted by a field of view).
        nb_idx, nb_mask, nb_dist: ``(N, K)`` neighbour slots, nearest first.
        degree: ``(N,)`` robots each one senses.
        components: number of connected components of ``adj`` (alive robots).
        labels: ``(N,)`` lowest member index of each robot's component (-1 when dead).
        min_distance: smallest distance between two alive robots (-1 with fewer than two).
        collisions: pairs of alive robots closer than the collision distance.
    """

    dist: jnp.ndarray
    adj: jnp.ndarray
    sensed: jnp.ndarray
    nb_idx: jnp.ndarray
    nb_mask: jnp.ndarray
    nb_dist: jnp.ndarray
    degree: jnp.ndarray
    components: jnp.ndarray
    labels: jnp.ndarray
    min_distance: jnp.ndarray
    collisions: jnp.ndarray


def select_neighbors(dist: jnp.ndarray, visible: jnp.ndarray, k: int):
    """Indices, mask and distances ``(N, k)`` of the k nearest visible robots (ties: lower
    index; empty slots hold the robot's own index and distance 0), as
    :func:`swarm_marl.core.neighbors.select_neighbors`."""
    n = dist.shape[-1]
    shape = dist.shape[:-1] + (k,)
    if k == 0:
        return (jnp.zeros(shape, jnp.int32), jnp.zeros(shape, bool), jnp.zeros(shape))
    masked = jnp.where(visible, dist, jnp.inf)
    # top_k of the negated distances: the lower index first among equal values
    neg, idx = jax.lax.top_k(-masked, k)
    nd = -neg
    mask = jnp.isfinite(nd)
    own = jnp.broadcast_to(jnp.arange(n)[:, None], shape)
    return jnp.where(mask, idx, own).astype(jnp.int32), mask, jnp.where(mask, nd, 0.0)


def gather_relative(values: jnp.ndarray, idx: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """``values[j] - values[i]`` per slot ``(N, K, m)``, zero in empty slots."""
    rel = values[idx] - values[:, None, :]
    return rel * mask[..., None]


def closure_labels(adj: jnp.ndarray) -> jnp.ndarray:
    """Lowest member index of each robot's component, by boolean transitive closure
    (``ceil(log2(N - 1))`` squarings of ``adj + I``)."""
    n = adj.shape[-1]
    reach = (adj | jnp.eye(n, dtype=bool)).astype(jnp.float32)
    for _ in range(max(1, math.ceil(math.log2(max(n - 1, 1))))):
        reach = jnp.minimum(reach @ reach, 1.0)
    return jnp.argmax(reach > 0, axis=-1).astype(jnp.int32)


def is_connected(adj: jnp.ndarray) -> jnp.ndarray:
    """Whether the undirected graph ``adj`` ``(N, N)`` is connected: robot 0 reaches every
    robot through ``ceil((N - 1)/2)`` products with ``(adj + I)²`` (cheaper than the closure
    of :func:`closure_labels` when only the verdict is needed)."""
    n = adj.shape[-1]
    if n == 1:
        return jnp.bool_(True)
    a = (adj | jnp.eye(n, dtype=bool)).astype(jnp.float32)
    a2 = jnp.minimum(a @ a, 1.0)
    v = jnp.zeros(n).at[0].set(1.0)
    for _ in range(math.ceil((n - 1) / 2)):
        v = jnp.minimum(a2 @ v, 1.0)
    return jnp.all(v > 0)


def field_of_view(pos: jnp.ndarray, heading: jnp.ndarray, cos_min: float) -> jnp.ndarray:
    """``(N, N)``: robot j lies in robot i's sensing cone around ``heading[i]``
    (:func:`swarm_marl.core.faults.field_of_view_mask`)."""
    rel = pos[None, :, :] - pos[:, None, :]  # x_j - x_i
    dist = jnp.sqrt(jnp.sum(rel * rel, axis=-1))
    cos = jnp.einsum("ijk,ik->ij", rel, heading) / jnp.maximum(dist, TINY)
    return cos >= cos_min


def perceive(pos: jnp.ndarray, alive: jnp.ndarray, radius: float, k: int,
             collision_distance: float, fov: jnp.ndarray | None = None) -> Graph:
    """The :class:`Graph` of positions ``(N, d)`` and the alive mask ``(N,)``.

    Args:
        fov: optional ``(N, N)`` field-of-view mask restricting what each robot senses (the
            proximity graph and its metrics stay the true, symmetric ones).
    """
    n = pos.shape[-2]
    dist = pairwise_distances(pos)
    both = alive[:, None] & alive[None, :]
    eye = jnp.eye(n, dtype=bool)
    adj = (dist <= radius) & ~eye & both
    sensed = adj if fov is None else adj & fov
    nb_idx, nb_mask, nb_dist = select_neighbors(dist, sensed, k)
    labels = closure_labels(adj)
    components = jnp.sum((labels == jnp.arange(n)) & alive)
    pair = jnp.where(both & ~eye, dist, jnp.inf)
    if n < 2:
        min_distance = jnp.float32(-1.0)
    else:
        m = jnp.min(pair)
        min_distance = jnp.where(jnp.isinf(m), -1.0, m)
    collisions = jnp.sum(pair < collision_distance) // 2
    return Graph(dist, adj, sensed, nb_idx, nb_mask, nb_dist, sensed.sum(axis=-1),
                 components, jnp.where(alive, labels, -1), min_distance, collisions)


def algebraic_connectivity(adj: jnp.ndarray, components: jnp.ndarray,
                           alive: jnp.ndarray) -> jnp.ndarray:
    """λ2 of the Laplacian of the alive robots' graph (0 when disconnected or fewer than two
    alive), by a dense ``eigvalsh`` (:func:`swarm_marl.core.graphs.algebraic_connectivity`)."""
    n = adj.shape[-1]
    if n < 2:
        return jnp.float32(0.0)
    a = (adj & alive[:, None] & alive[None, :]).astype(jnp.float32)
    lap = jnp.diag(a.sum(axis=-1)) - a
    vals = jnp.linalg.eigvalsh(lap)
    n_dead = jnp.sum(~alive)
    # dead robots are isolated nodes: skip their zero eigenvalues
    lam = jnp.maximum(vals[jnp.minimum(n_dead + 1, n - 1)], 0.0)
    return jnp.where((components == 1) & (n - n_dead >= 2), lam, 0.0)
