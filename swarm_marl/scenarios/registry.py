"""Scenario registry: every registered scenario gets the generic test-suite for free.

Scenarios are versioned like Gymnasium and PettingZoo environments: ``name`` is the latest
version and ``name_vN`` a given one (``"aggregation"`` is ``"aggregation_v1"``; ``"aggregation_v0"``
keeps the earlier defaults so that saved models and published numbers stay reproducible).
"""

from __future__ import annotations

import re
from typing import TypeVar

from swarm_marl.scenarios.base import Scenario

__all__ = ["register", "get_scenario", "scenario_names", "scenario_versions"]

_REGISTRY: dict[str, dict[int, type[Scenario]]] = {}
S = TypeVar("S", bound=type[Scenario])
_VERSIONED = re.compile(r"^(?P<name>.+)_v(?P<version>\d+)$")


def register(cls: S) -> S:
    """Class decorator: register a :class:`Scenario` subclass as ``cls.name`` version
    ``cls.version`` (the highest registered version is what ``cls.name`` alone gives)."""
    if not cls.name:
        raise ValueError(f"{cls.__name__}.name must be a non-empty string")
    if _VERSIONED.match(cls.name):
        raise ValueError(f"{cls.__name__}.name must not end in _v<N> (set .version): {cls.name!r}")
    versions = _REGISTRY.setdefault(cls.name, {})
    if cls.version in versions and versions[cls.version] is not cls:
        raise ValueError(f"a scenario named {cls.name!r} version {cls.version} is already "
                         "registered")
    versions[cls.version] = cls
    return cls


def get_scenario(name: str) -> type[Scenario]:
    """The scenario class registered as ``name`` (latest version) or ``name_vN``."""
    if name in _REGISTRY:
        versions = _REGISTRY[name]
        return versions[max(versions)]
    m = _VERSIONED.match(name)
    if m and m["name"] in _REGISTRY:
        versions = _REGISTRY[m["name"]]
        version = int(m["version"])
        if version in versions:
            return versions[version]
        raise ValueError(f"scenario {m['name']!r} has no version {version}; versions: "
                         f"{sorted(versions)}")
    raise ValueError(f"unknown scenario {name!r}; registered: {scenario_names()} (each also as "
                     "<name>_v<N>)")


def scenario_names() -> list[str]:
    """Names of all registered scenarios (their latest versions), sorted."""
    return sorted(_REGISTRY)


def scenario_versions(name: str) -> list[int]:
    """The registered versions of the scenario ``name``, ascending."""
    get_scenario(name)
    return sorted(_REGISTRY[_VERSIONED.match(name)["name"] if name not in _REGISTRY else name])
