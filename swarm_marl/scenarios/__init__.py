"""Scenarios: one file each, registered by name (see :mod:`swarm_marl.scenarios.base`)."""

from swarm_marl.scenarios import (
    aggregation,  # noqa: F401  (registers the scenario)
    obstacles,  # noqa: F401  (registers the scenario)
    path_following,  # noqa: F401  (registers the scenario)
    rendezvous,  # noqa: F401  (registers the scenario)
)
from swarm_marl.scenarios.base import (
    MAX_NEIGHBORS_CAP,
    ObservationLayout,
    ObsField,
    Scenario,
    ScenarioParams,
    StepResult,
    SwarmState,
)
from swarm_marl.scenarios.registry import get_scenario, register, scenario_names, scenario_versions

__all__ = [
    "MAX_NEIGHBORS_CAP",
    "ObsField",
    "ObservationLayout",
    "Scenario",
    "ScenarioParams",
    "StepResult",
    "SwarmState",
    "get_scenario",
    "register",
    "scenario_names",
    "scenario_versions",
]


def make_scenario(name: str, **params) -> Scenario:
    """Instantiate the scenario ``name`` with validated parameters."""
    return get_scenario(name)(**params)


__all__.append("make_scenario")
