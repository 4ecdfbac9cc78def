"""JAX ports of the scenarios, one file each mirroring :mod:`swarm_marl.scenarios`."""

from swarm_marl.jax.scenarios import aggregation  # noqa: F401  (registers the port)
from swarm_marl.jax.scenarios.base import JaxScenario, StepOut, SwarmState, jax_scenario_for

__all__ = ["JaxScenario", "StepOut", "SwarmState", "jax_scenario_for"]
