"""``rendezvous`` v0 as a PettingZoo-style module: ``env()``, ``parallel_env()``, ``raw_env()``.

See :mod:`swarm_marl.scenarios.rendezvous` for the full description.
"""

from swarm_marl.envs._versioned import versioned

env, parallel_env, raw_env = versioned("rendezvous")
__all__ = ["env", "parallel_env", "raw_env"]
