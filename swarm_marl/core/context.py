"""The per-step perception context: the proximity graph computed once and shared.

A step builds one :class:`LocalGraph` from the new positions; observations, reward terms and
metrics all read from it, so pairwise distances and neighbour selection are computed once.
Expensive global quantities (connected components, λ2) are computed lazily, only if asked for.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from swarm_marl.core import accel
from swarm_marl.core.faults import FieldOfView
from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.graphs import (
    DENSE_EIG_MAX_N,
    algebraic_connectivity,
    connected_components,
    proximity_adjacency,
    sparse_algebraic_connectivity,
)
from swarm_marl.core.metrics import collision_pairs, min_pairwise_distance
from swarm_marl.core.neighbors import select_neighbors

__all__ = ["LocalGraph"]


class LocalGraph:
    """Proximity graph and K-nearest visible neighbours of a batch of swarms.

    With the compiled backend (``backend="numba"``, :mod:`swarm_marl.core.accel`, the ``fast``
    extra) the neighbour slots, degrees, components, minimum distance and collisions come from
    one kernel that builds no ``(B, N, N)`` array, a field of view included; the dense
    ``dist``/``adj`` matrices are then computed only if asked for. With ``backend="numpy"`` (or
    a dense ``visible`` mask) everything comes from the dense numpy reference kernels. Both give
    identical values (tested).

    Args:
        pos: positions ``(B, N, d)``.
        alive: alive mask ``(B, N)``.
        radius: visibility radius r.
        k: neighbour slots K.
        visible: optional sensing restriction: a
            :class:`~swarm_marl.core.faults.FieldOfView`, or any ``(B, N, N)`` boolean mask
            (numpy path only). Neighbour slots and degrees count only the robots each robot
            senses; the proximity graph ``adj`` and its metrics stay the true, symmetric ones.
        collision_distance: pairs closer than this count as collisions (``collisions``).
        backend: ``"numba"``, ``"numpy"`` or ``"auto"``
            (:func:`swarm_marl.core.accel.resolve_backend`); a scenario passes its own.

    Attributes:
        nb_idx, nb_mask, nb_dist: ``(B, N, K)`` neighbour slots (see
            :func:`swarm_marl.core.neighbors.select_neighbors`).
        compiled: whether the compiled kernels computed them.
    """

    def __init__(self, pos: np.ndarray, alive: np.ndarray, radius: float, k: int,
                 visible: FieldOfView | np.ndarray | None = None, collision_distance: float = 0.0,
                 backend: str = "auto") -> None:
        self.pos = pos
        self.alive = alive
        #: ``None`` when every robot is alive (lets kernels skip the masking)
        self.alive_or_none = None if alive.all() else alive
        self.radius = radius
        self.collision_distance = collision_distance
        self.cache: dict = {}  # scenario hooks may memoise per-step work here
        self._visible = visible
        fov = visible if isinstance(visible, FieldOfView) else None
        if accel.resolve_backend(backend) == "numba" and (visible is None or fov is not None):
            cone = {} if fov is None else {"heading": fov.heading, "cos_min": fov.cos_min}
            out = accel.perceive(pos, alive, radius, k, collision_distance, **cone)
            self.nb_idx, self.nb_mask, self.nb_dist = out["nb_idx"], out["nb_mask"], out["nb_dist"]
            self.degree = out["degree"]
            self._components = (out["components"], out["labels"])
            self.min_distance = out["min_distance"]
            self.collisions = out["collisions"]
            self.compiled = True
        else:
            self.dist = pairwise_distances(pos)
            self.adj = proximity_adjacency(self.dist, radius, self.alive_or_none)
            self.nb_idx, self.nb_mask, self.nb_dist = select_neighbors(self.dist, self.sensed, k)
            self.compiled = False

    # dense matrices: eager on the numpy path, on demand on the compiled path
    @cached_property
    def dist(self) -> np.ndarray:
        """Pairwise distances ``(B, N, N)``."""
        return pairwise_distances(self.pos)

    @cached_property
    def adj(self) -> np.ndarray:
        """Boolean proximity adjacency ``(B, N, N)`` (``dist <= r``, alive robots only)."""
        return proximity_adjacency(self.dist, self.radius, self.alive_or_none)

    @cached_property
    def sensed(self) -> np.ndarray:
        """What each robot senses: ``adj`` restricted by the field of view (not symmetric)."""
        if self._visible is None:
            return self.adj
        if isinstance(self._visible, FieldOfView):
            return self.adj & self._visible.mask(self.pos)
        return self.adj & self._visible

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
    def min_distance(self) -> np.ndarray:
        """Smallest distance between two alive robots ``(B,)`` (-1 with fewer than two)."""
        return min_pairwise_distance(self.dist, self.alive_or_none)

    @cached_property
    def collisions(self) -> np.ndarray:
        """Pairs of alive robots closer than ``collision_distance`` ``(B,)``."""
        return collision_pairs(self.dist, self.alive_or_none, self.collision_distance)

    @cached_property
    def lambda2(self) -> np.ndarray:
        """Algebraic connectivity λ2 of the proximity graph ``(B,)`` (0 when disconnected)."""
        n = self.pos.shape[1]
        if self.compiled and n > DENSE_EIG_MAX_N and self.pos.shape[0] == 1:
            rows, cols = accel.edges(self.pos, self.alive, self.radius)
            return np.array([sparse_algebraic_connectivity(rows, cols, n, self.alive[0],
                                                           int(self.components[0]))])
        return algebraic_connectivity(self.adj, self.components, self.alive_or_none)
