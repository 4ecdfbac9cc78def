"""``aggregation`` in JAX (thesis Sec. 3.3; :mod:`swarm_marl.scenarios.aggregation`): the
base pipeline of :class:`~swarm_marl.jax.scenarios.base.JaxScenario`, and the success
criterion (docs/theory.md §7.7)."""

from __future__ import annotations

import jax.numpy as jnp

from swarm_marl.jax.core.rewards import cohesion_metrics
from swarm_marl.jax.scenarios.base import JaxScenario, SwarmState, register
from swarm_marl.scenarios.aggregation import Aggregation

__all__ = ["JaxAggregation", "radius_within_bound"]


def radius_within_bound(scenario: JaxScenario, state: SwarmState, tolerance: float):
    """The swarm's radius inside ``(1 + tolerance)`` times the theorem radius of its alive
    robots (Thm 3.2.2 / 3.2.3; :func:`swarm_marl.scenarios.aggregation.radius_within_bound`)."""
    inter = scenario.params.interaction
    n = jnp.maximum(state.alive.sum().astype(jnp.float32), 1.0)
    if inter.bounded_repulsion:
        metric, bound = "radius_max", (n - 1.0) * inter.beta / (n * inter.a)
    else:
        metric, bound = "radius_rms", jnp.sqrt((n - 1.0) * inter.b / (2.0 * n * inter.a))
    return cohesion_metrics(state.pos, state.alive)[metric] <= (1.0 + tolerance) * bound


@register(Aggregation)
class JaxAggregation(JaxScenario):
    """Aggregation with local interactions (the numpy scenario's docstring holds the spec)."""

    def task_done(self, state: SwarmState, graph):
        return (graph.components == 1) & radius_within_bound(self, state,
                                                             self.params.radius_tolerance)
