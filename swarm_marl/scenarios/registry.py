"""Scenario registry: every registered scenario gets the generic test-suite for free."""

from __future__ import annotations

from typing import TypeVar

from swarm_marl.scenarios.base import Scenario

__all__ = ["register", "get_scenario", "scenario_names"]

_REGISTRY: dict[str, type[Scenario]] = {}
S = TypeVar("S", bound=type[Scenario])


def register(cls: S) -> S:
    """Class decorator: register a :class:`Scenario` subclass under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__}.name must be a non-empty string")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"a scenario named {cls.name!r} is already registered")
    _REGISTRY[cls.name] = cls
    return cls


def get_scenario(name: str) -> type[Scenario]:
    """The scenario class registered as ``name``."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; registered: {scenario_names()}") from None


def scenario_names() -> list[str]:
    """Names of all registered scenarios, sorted."""
    return sorted(_REGISTRY)
