"""Adapters: the only code that knows PettingZoo, Gymnasium and SB3 (dicts, spaces, time limits)."""

from swarm_marl.envs.batched import BatchedSwarmEnv
from swarm_marl.envs.factory import env, parallel_env, raw_env
from swarm_marl.envs.parallel import SwarmParallelEnv
from swarm_marl.envs.sb3 import sb3_vec_env

__all__ = ["BatchedSwarmEnv", "SwarmParallelEnv", "env", "parallel_env", "raw_env", "sb3_vec_env"]
