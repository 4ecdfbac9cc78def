"""Builds the functions of a PettingZoo-style versioned module (``<scenario>_v<N>``)."""

from __future__ import annotations

from functools import partial

from swarm_marl.envs import factory


def versioned(scenario: str) -> tuple:
    """``(env, parallel_env, raw_env)`` bound to ``scenario``."""
    out = []
    for name in ("env", "parallel_env", "raw_env"):
        fn = partial(getattr(factory, name), scenario)
        fn.__doc__ = f"{getattr(factory, name).__doc__}\n\nScenario: ``{scenario}``."
        out.append(fn)
    return tuple(out)
