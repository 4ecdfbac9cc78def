"""States between the two engines: a numpy swarm as a JAX state and back.

The numpy engine is the reference; these two functions let a test (or a user) start the JAX
engine from a state the numpy engine drew or stepped, and read a JAX state with the numpy
tools (renderer, metrics, baselines). Values are rounded to float32 on the way in.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from swarm_marl.jax.env import EnvState, SwarmJaxEnv
from swarm_marl.jax.scenarios.base import SwarmState
from swarm_marl.scenarios import SwarmState as NumpySwarmState

__all__ = ["state_from_numpy", "state_to_numpy"]


def state_from_numpy(env: SwarmJaxEnv, state: NumpySwarmState, index: int = 0,
                     finished: Any = None, key=None) -> EnvState:
    """The JAX :class:`~swarm_marl.jax.env.EnvState` of swarm ``index`` of a numpy state.

    Args:
        env: the JAX env (its scenario converts the extras).
        state: a numpy :class:`~swarm_marl.scenarios.SwarmState` (leading axis B).
        index: which swarm.
        finished: optional ``(N,)`` mask of agents whose episode has ended (default: the dead).
        key: PRNG key of the observation's sensing noise (default ``key(0)``).
    """
    sc = env.scenario
    extras = sc.extras_from_numpy({k: np.asarray(v[index]) for k, v in state.extras.items()})
    swarm = SwarmState(jnp.asarray(state.pos[index], jnp.float32),
                       jnp.asarray(state.vel[index], jnp.float32),
                       jnp.asarray(state.alive[index], bool),
                       jnp.int32(state.t[index]), extras)
    obs = env.observe_state(swarm, jax.random.key(0) if key is None else key)
    fin = ~swarm.alive if finished is None else jnp.asarray(finished, bool)
    return EnvState(swarm, obs, fin, jnp.bool_(False), swarm.t)


def state_to_numpy(env: SwarmJaxEnv, state: EnvState) -> NumpySwarmState:
    """The numpy :class:`~swarm_marl.scenarios.SwarmState` (a batch of one, float64) of a
    JAX state of one swarm."""
    sw = state.swarm
    extras = env.scenario.extras_to_numpy({k: np.asarray(v) for k, v in sw.extras.items()})
    return NumpySwarmState(np.asarray(sw.pos, np.float64)[None],
                           np.asarray(sw.vel, np.float64)[None],
                           np.asarray(sw.alive, bool)[None],
                           np.asarray(sw.t, np.int64).reshape(1),
                           {k: v[None] for k, v in extras.items()})
