"""swarm_marl: a multi-agent RL benchmark for robot swarms (A. Priolo's thesis algorithms).

Quick use::

    import swarm_marl
    env = swarm_marl.parallel_env("aggregation", n_agents=10)   # PettingZoo ParallelEnv
    obs, infos = env.reset(seed=0)
"""

from swarm_marl.envs.factory import env, parallel_env, raw_env
from swarm_marl.envs.registration import register_all as _register_all
from swarm_marl.envs.sb3 import sb3_vec_env
from swarm_marl.scenarios import get_scenario, make_scenario, scenario_names, scenario_versions

__version__ = "0.1.0"

_register_all()


def torchrl_env(scenario="aggregation", num_swarms: int = 1, device="cpu", seed=None, **config):
    """The scenario as a batched TorchRL ``EnvBase`` (``batch_size=[num_swarms]``), laid out
    like TorchRL's ``VmasEnv``; see :mod:`swarm_marl.envs.torchrl_env` (imports torch on first
    call: ``pip install 'swarm-marl[torchrl]'``)."""
    try:
        from swarm_marl.envs.torchrl_env import torchrl_env as _make
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("torchrl_env needs torchrl: pip install 'swarm-marl[torchrl]'") from exc
    return _make(scenario, num_swarms=num_swarms, device=device, seed=seed, **config)


def jax_env(scenario="aggregation", **config):
    """The scenario as a JaxMARL ``MultiAgentEnv`` (pure, jittable ``reset``/``step`` of one
    swarm; vmap for a batch), with the same keywords as :func:`parallel_env`; see
    :mod:`swarm_marl.jax` (imports jax on first call: ``pip install 'swarm-marl[jax]'``)."""
    try:
        from swarm_marl.jax import jax_env as _make
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("jax_env needs jax, flax and jaxmarl: pip install 'swarm-marl[jax]'"
                          ) from exc
    return _make(scenario, **config)


__all__ = ["__version__", "env", "get_scenario", "jax_env", "make_scenario", "parallel_env",
           "raw_env", "sb3_vec_env", "scenario_names", "scenario_versions", "torchrl_env"]
