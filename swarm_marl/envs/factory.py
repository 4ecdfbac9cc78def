"""Constructors: ``parallel_env``, ``env`` (AEC) and ``raw_env`` for any registered scenario."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from swarm_marl.envs.parallel import SwarmParallelEnv

__all__ = ["parallel_env", "env", "raw_env"]


def parallel_env(scenario: str = "aggregation", **kwargs: Any) -> SwarmParallelEnv:
    """The scenario as a PettingZoo ``ParallelEnv`` (keyword arguments: the scenario's params,
    ``render_mode``, ``obs_mode``, ``out_of_bounds``)."""
    return SwarmParallelEnv(scenario, **kwargs)


def raw_env(scenario: str = "aggregation", **kwargs: Any):
    """The AEC form without the order-enforcing wrapper."""
    return parallel_to_aec_wrapper(SwarmParallelEnv(scenario, **kwargs))


def env(scenario: str = "aggregation", **kwargs: Any):
    """The scenario as a PettingZoo ``AECEnv`` (agents act in turn; wrapped to enforce order)."""
    return parallel_to_aec(SwarmParallelEnv(scenario, **kwargs))
