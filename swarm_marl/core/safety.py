"""Safety-cost kernels: per-robot violation indicators over ``(B, N)`` (docs/theory.md §7.7).

A cost is kept out of the reward (the convention of the safe-RL benchmarks): every component
is a per-robot, per-step indicator in ``{0, 1}``, always measured on the true state (never on
the sensed one), and 0 for robots that are not alive. The scenarios pick the components that
fit their task (:meth:`swarm_marl.scenarios.Scenario.cost_terms`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["outside_box", "obstacle_contact", "proximity_violation"]


def proximity_violation(graph, collision_distance: float) -> np.ndarray:
    """``(B, N)`` True where another alive robot is closer than ``collision_distance``.

    Uses the step's neighbour slots when they are the true nearest robots (no field of view,
    at least one slot and ``collision_distance <= r``: slot 0 is then the nearest alive robot
    whenever one is within r); otherwise the dense distances of the true graph.

    Args:
        graph: the step's :class:`~swarm_marl.core.LocalGraph`.
        collision_distance: the robots' contact distance (> 0).
    """
    alive = graph.alive
    if graph._visible is None and graph.nb_mask.shape[-1] >= 1 and collision_distance <= graph.radius:
        near = graph.nb_mask[..., 0] & (graph.nb_dist[..., 0] < collision_distance)
        return near & alive
    dist = graph.dist
    n = dist.shape[-1]
    pair = alive[..., :, None] & alive[..., None, :] & ~np.eye(n, dtype=bool)
    return (pair & (dist < collision_distance)).any(axis=-1)


def obstacle_contact(signed_distance: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """``(B, N)`` True where an alive robot touches or is inside an obstacle (σ <= 0)."""
    return alive & (signed_distance <= 0.0)


def outside_box(pos: np.ndarray, center: np.ndarray, half_width: float,
                alive: np.ndarray) -> np.ndarray:
    """``(B, N)`` True where an alive robot is outside the box ``center ± half_width``.

    Args:
        pos: positions ``(B, N, d)``.
        center: the box centre ``(d,)`` or ``(B, d)``.
        half_width: the box's half-side (> 0).
        alive: alive mask ``(B, N)``.
    """
    c = np.asarray(center, dtype=float)
    if c.ndim == 2:
        c = c[:, None, :]
    return alive & (np.abs(pos - c) > half_width).any(axis=-1)
