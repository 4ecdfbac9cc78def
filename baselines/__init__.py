"""Analytic baselines: the thesis control laws, theorem bounds and consensus estimators.

Submodules (imported on first use, so ``from baselines import consensus`` stays light):

* :mod:`baselines.laws`: the control laws as pure batched functions of the full state;
* :mod:`baselines.bounds`: the theorems' cohesion radii and finite entry times;
* :mod:`baselines.simulate`: a small-dt forward-Euler loop with the theorems' quantities;
* :mod:`baselines.policies`: the laws as decentralized policies on env observations;
* :mod:`baselines.consensus`: estimation and average consensus over digraphs (Ch. 5).

Quick use::

    import swarm_marl, baselines
    env = swarm_marl.parallel_env("aggregation", n_agents=10)
    policy = baselines.make("local_aggregation", env)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(policy.act(obs))
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["bounds", "consensus", "laws", "make", "names", "policies", "simulate"]

_SUBMODULES = ("bounds", "consensus", "laws", "policies", "simulate")


def make(name: str, env: Any, **params: Any):
    """A decentralized baseline policy ``name`` for ``env`` (see :func:`baselines.policies.make`)."""
    from baselines.policies import make as _make

    return _make(name, env, **params)


def names() -> list[str]:
    """Names of the baseline policies accepted by :func:`make`."""
    from baselines.policies import names as _names

    return _names()


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"baselines.{name}")
    raise AttributeError(f"module 'baselines' has no attribute {name!r}")
