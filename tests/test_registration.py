"""Registration: PettingZoo registry ids and Gymnasium ids of the centralized view, every scenario."""

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env

import swarm_marl
from swarm_marl.envs.registration import gym_id, pettingzoo_id

NAMES = swarm_marl.scenario_names()


@pytest.mark.parametrize("name", NAMES)
def test_gymnasium_id_passes_checkers(name):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(gym_id(name), n_agents=4, max_cycles=20)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    obs, _ = env.reset(seed=0)
    n, size = 4, env.unwrapped.observation_layout.size
    assert obs.shape == (n * size,)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.isfinite(r)
    assert set(info) >= {"metrics", "reward_terms"}


def test_gym_id_naming_and_team_reward_matches_parallel_env():
    assert gym_id("aggregation") == "SwarmMARL/Aggregation-v1"
    assert gym_id("aggregation_v0") == "SwarmMARL/Aggregation-v0"
    start = np.array([[0.0, 0.0], [1.0, 0.3], [0.2, 1.4], [1.5, 1.2]])
    g = gymnasium.make("SwarmMARL/Aggregation-v1", n_agents=4).unwrapped
    p = swarm_marl.parallel_env("aggregation", n_agents=4)
    og, _ = g.reset(seed=3, options={"initial_positions": start})
    op, _ = p.reset(seed=3, options={"initial_positions": start})
    np.testing.assert_array_equal(og.reshape(4, -1), np.stack([op[a] for a in p.possible_agents]))
    act = np.random.default_rng(0).uniform(-1, 1, (4, 2)).astype(np.float32)
    og, rg, *_ = g.step(act.reshape(-1))
    op, rp, *_ = p.step({a: act[i] for i, a in enumerate(p.possible_agents)})
    assert rg == pytest.approx(np.mean([rp[a] for a in p.possible_agents]), rel=1e-12)
    np.testing.assert_array_equal(og.reshape(4, -1), np.stack([op[a] for a in p.possible_agents]))


def test_truncates_at_max_cycles():
    env = gymnasium.make("SwarmMARL/Aggregation-v0", n_agents=3, max_cycles=5)
    env.reset(seed=0)
    flags = [env.step(env.action_space.sample())[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("kind", ["parallel", "aec"])
def test_pettingzoo_registry(name, kind):
    env = pettingzoo.make(kind, pettingzoo_id(name), n_agents=3, max_cycles=7)
    env.reset(seed=0)
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    if kind == "parallel":
        assert isinstance(env, swarm_marl.envs.SwarmParallelEnv) and env.max_cycles == 7


def test_plain_sb3_ppo_trains_on_gym_id():
    from stable_baselines3 import PPO

    env = gymnasium.make("SwarmMARL/Aggregation-v0", n_agents=3, max_cycles=32)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    assert model.num_timesteps >= 128
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(action)
