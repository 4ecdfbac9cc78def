"""Adapters: the only code that knows PettingZoo, Gymnasium and SB3 (dicts, spaces, time limits)."""

from swarm_marl.envs.factory import env, parallel_env, raw_env
from swarm_marl.envs.parallel import SwarmParallelEnv

__all__ = ["SwarmParallelEnv", "env", "parallel_env", "raw_env"]
