"""JAX ports of the scenarios, one file each mirroring :mod:`swarm_marl.scenarios`."""

from swarm_marl.jax.scenarios import (  # noqa: F401  (each registers its port)
    aggregation,
    obstacles,
    path_following,
    rendezvous,
)
from swarm_marl.jax.scenarios.base import JaxScenario, StepOut, SwarmState, jax_scenario_for

__all__ = ["JaxScenario", "StepOut", "SwarmState", "jax_scenario_for"]
