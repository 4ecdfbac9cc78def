"""The generic route: every scenario's PettingZoo env through SuperSuit into Stable-Baselines3.

``supersuit.pettingzoo_env_to_vec_env_v1(swarm_marl.parallel_env(name))`` then
``concat_vec_envs_v1(..., base_class="stable_baselines3")``. Known SuperSuit limitation (3.11):
the returned wrapper's ``seed()`` forwards to ``ConcatVecEnv``, which has none, so
``PPO(seed=...)`` raises; :class:`train.common.SeedableSB3VecEnvWrapper` is the workaround.
"""

from __future__ import annotations

import numpy as np
import pytest
import supersuit as ss
from stable_baselines3 import PPO

import swarm_marl
from train.common import SeedableSB3VecEnvWrapper, supersuit_vec_env

N_AGENTS, COPIES, MAX_CYCLES = 4, 2, 60


def supersuit_env(name, copies=COPIES, **kw):
    par = swarm_marl.parallel_env(name, n_agents=N_AGENTS, max_cycles=MAX_CYCLES, **kw)
    venv = ss.pettingzoo_env_to_vec_env_v1(par)
    return ss.concat_vec_envs_v1(venv, copies, num_cpus=1, base_class="stable_baselines3")


@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_supersuit_route_shapes_autoreset_and_short_ppo(name, rng):
    venv = supersuit_env(name)
    n = COPIES * N_AGENTS
    assert venv.num_envs == n
    obs = venv.reset()
    assert obs.shape == (n,) + venv.observation_space.shape
    act_dim = venv.action_space.shape[0]
    resets = 0
    for t in range(1, 2 * MAX_CYCLES + 31):
        act = rng.uniform(-1, 1, (n, act_dim)).astype(np.float32)
        obs, rew, dones, infos = venv.step(act)
        assert obs.shape == (n,) + venv.observation_space.shape and rew.shape == (n,)
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        assert all(venv.observation_space.contains(o) for o in obs)
        if t % MAX_CYCLES == 0:
            assert dones.all()
            assert all("terminal_observation" in i for i in infos)
            resets += 1
        else:
            assert not dones.any()
    assert resets == 2
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu",
                verbose=0)
    model.learn(total_timesteps=16 * n)
    assert model.num_timesteps == 16 * n
    venv.close()


def test_ppo_seed_fails_on_plain_supersuit_and_the_wrapper_fixes_it():
    venv = supersuit_env("aggregation")
    # if this starts passing, SuperSuit gained ConcatVecEnv.seed() and the note can go
    with pytest.raises(AttributeError, match="seed"):
        PPO("MlpPolicy", venv, seed=1, device="cpu")
    fixed = supersuit_vec_env("aggregation", COPIES, seed=None, monitor=False,
                              n_agents=N_AGENTS, max_cycles=MAX_CYCLES)
    assert isinstance(fixed, SeedableSB3VecEnvWrapper)
    model = PPO("MlpPolicy", fixed, seed=1, n_steps=8, batch_size=16, n_epochs=1, device="cpu")
    model.learn(total_timesteps=8 * fixed.num_envs)


def test_seedable_wrapper_is_reproducible_and_copies_differ():
    def first_obs(seed):
        venv = supersuit_vec_env("aggregation", COPIES, seed=seed, n_agents=N_AGENTS)
        return venv.reset()

    a, b, c = first_obs(3), first_obs(3), first_obs(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # copy i is seeded with seed + i: the two swarms start differently
    assert not np.array_equal(a[:N_AGENTS], a[N_AGENTS:])


def test_manual_workaround_without_the_wrapper_is_reproducible():
    """Without PPO(seed=...): seed the copies through the inner ConcatVecEnv's reset."""
    def run():
        venv = supersuit_env("aggregation")
        venv.venv.reset(seed=5)  # copy i gets seed 5 + i; later resets continue the streams
        return venv.reset()

    np.testing.assert_array_equal(run(), run())


def test_vec_monitor_route_logs_episodes(rng):
    venv = supersuit_vec_env("aggregation", COPIES, seed=0, n_agents=N_AGENTS, max_cycles=5)
    venv.reset()
    for _ in range(5):
        _, _, dones, infos = venv.step(
            rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
    assert dones.all() and all(i["episode"]["l"] == 5 for i in infos)
