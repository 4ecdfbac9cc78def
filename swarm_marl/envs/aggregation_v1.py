"""``aggregation`` v1 (the latest) as a PettingZoo-style module.

``env()``, ``parallel_env()`` and ``raw_env()``; see :mod:`swarm_marl.scenarios.aggregation`
for the full description.
"""

from swarm_marl.envs._versioned import versioned

env, parallel_env, raw_env = versioned("aggregation_v1")
__all__ = ["env", "parallel_env", "raw_env"]
