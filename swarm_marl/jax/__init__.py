"""The JAX engine (optional extra ``jax``): every scenario as a pure, jittable JaxMARL env.

    import jax, swarm_marl
    env = swarm_marl.jax_env("aggregation", n_agents=10)
    obs, state = env.reset(jax.random.key(0))
    obs, state, rewards, dones, infos = env.step(jax.random.key(1), state, actions)

The numpy/numba engine (:mod:`swarm_marl.envs`) is the reference and the default; this one
ports its pipeline kernel by kernel (:mod:`swarm_marl.jax.core`, one module per numpy module)
and scenario by scenario (:mod:`swarm_marl.jax.scenarios`), from the same validated
parameters, and is tested step for step against it.
"""

from swarm_marl.jax.env import EnvState, SwarmJaxEnv, jax_env
from swarm_marl.jax.interop import state_from_numpy, state_to_numpy
from swarm_marl.jax.scenarios import JaxScenario, SwarmState

__all__ = ["EnvState", "JaxScenario", "SwarmJaxEnv", "SwarmState", "jax_env",
           "state_from_numpy", "state_to_numpy"]
