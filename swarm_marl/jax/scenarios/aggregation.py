"""``aggregation`` in JAX (thesis Sec. 3.3; :mod:`swarm_marl.scenarios.aggregation`): exactly
the base pipeline of :class:`~swarm_marl.jax.scenarios.base.JaxScenario`."""

from __future__ import annotations

from swarm_marl.jax.scenarios.base import JaxScenario, register
from swarm_marl.scenarios.aggregation import Aggregation

__all__ = ["JaxAggregation"]


@register(Aggregation)
class JaxAggregation(JaxScenario):
    """Aggregation with local interactions (the numpy scenario's docstring holds the spec)."""
