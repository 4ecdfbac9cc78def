"""``path_following`` v0 (the earlier defaults, kept exactly) as a PettingZoo-style module.

``env()``, ``parallel_env()`` and ``raw_env()``; see :mod:`swarm_marl.scenarios.path_following`
for the full description.
"""

from swarm_marl.envs._versioned import versioned

env, parallel_env, raw_env = versioned("path_following_v0")
__all__ = ["env", "parallel_env", "raw_env"]
