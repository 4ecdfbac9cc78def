"""The per-step perception context: the proximity graph computed once and shared.

A step builds one :class:`LocalGraph` from the new positions; observations, reward terms and
metrics all read from it, so pairwise distances and neighbour selection are computed once.
Expensive global quantities (connected components, λ2) are computed lazily, only if asked for.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.graphs import algebraic_connectivity, connected_components, proximity_adjacency
from swarm_marl.core.neighbors import select_neighbors

__all__ = ["LocalGraph"]


class LocalGraph:
    """Proximity graph and K-nearest visible neighbours of a batch of swarms.

    Args:
        pos: positions ``(B, N, d)``.
        alive: alive mask ``(B, N)``.
        radius: visibility radius r.
        k: neighbour slots K.
        visible: optional ``(B, N, N)`` sensing restriction (e.g. a field of view); the
            proximity graph ``adj`` and its metrics stay the true, symmetric ones.

    Attributes:
        dist: pairwise distances ``(B, N, N)``.
        adj: boolean proximity adjacency ``(B, N, N)`` (``dist <= r``, alive robots only).
        nb_idx, nb_mask, nb_dist: ``(B, N, K)`` neighbour slots (see
            :func:`swarm_marl.core.neighbors.select_neighbors`).
    """

    def __init__(self, pos: np.ndarray, alive: np.ndarray, radius: float, k: int,
                 visible: np.ndarray | None = None) -> None:
        self.pos = pos
        self.alive = alive
        #: ``None`` when every robot is alive (lets kernels skip the masking)
        self.alive_or_none = None if alive.all() else alive
        self.radius = radius
        self.dist = pairwise_distances(pos)
        self.adj = proximity_adjacency(self.dist, radius, self.alive_or_none)
        #: what each robot senses: ``adj`` restricted by an optional field of view (not symmetric)
        self.sensed = self.adj if visible is None else self.adj & visible
        self.nb_idx, self.nb_mask, self.nb_dist = select_neighbors(self.dist, self.sensed, k)

    @cached_property
    def degree(self) -> np.ndarray:
        """Number of robots each robot senses ``(B, N)`` (all of them, not only the K slots)."""
        return self.sensed.sum(axis=-1)

    @cached_property
    def _components(self) -> tuple[np.ndarray, np.ndarray]:
        return connected_components(self.adj, self.alive_or_none)

    @property
    def components(self) -> np.ndarray:
        """Number of connected components of the proximity graph ``(B,)``."""
        return self._components[0]

    @property
    def component_labels(self) -> np.ndarray:
        """Component label of each robot (lowest member index; -1 for dead robots) ``(B, N)``."""
        return self._components[1]

    @cached_property
    def lambda2(self) -> np.ndarray:
        """Algebraic connectivity λ2 of the proximity graph ``(B,)`` (0 when disconnected)."""
        return algebraic_connectivity(self.adj, self.components, self.alive_or_none)
