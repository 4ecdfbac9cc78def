"""Local visibility (Eq. 3.1.2): a robot perceives exactly the robots within r (non-strict).

Known answers on hand-placed swarms of the ``aggregation`` scenario (r = 3 by default).
"""

from __future__ import annotations

import numpy as np
import pytest

import swarm_marl

R = 3.0


def _fields(env, obs, agent):
    return env.observation_layout.unflatten(obs[agent])


def _env(n, **kw):
    return swarm_marl.parallel_env("aggregation", n_agents=n, visibility_radius=R,
                                   **{"agent_infos": True, **kw})


def test_isolated_agent_sees_nothing_and_is_penalised():
    n = 5
    env = _env(n)
    start = np.array([[100.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    obs, _ = env.reset(seed=0, options={"initial_positions": start})
    k = env.params.max_neighbors
    f = _fields(env, obs, "agent_0")
    np.testing.assert_array_equal(f["neighbor_mask"], np.zeros(k))
    np.testing.assert_array_equal(f["neighbor_rel_pos"], np.zeros((k, 2)))
    np.testing.assert_array_equal(f["neighbor_rel_vel"], np.zeros((k, 2)))
    assert f["neighbor_count"][0] == 0
    # the others see each other (3 neighbours each), never agent_0
    for a in ("agent_1", "agent_2", "agent_3", "agent_4"):
        g = _fields(env, obs, a)
        assert g["neighbor_count"][0] == 3 and g["neighbor_mask"].sum() == 3
        assert np.abs(g["neighbor_rel_pos"]).max() <= np.sqrt(2) + 1e-6
    # moving everyone with velocity keeps agent_0's neighbour block empty
    actions = {a: np.array([0.0, 0.5], np.float32) for a in env.agents}
    obs, rewards, _, _, infos = env.step(actions)
    f = _fields(env, obs, "agent_0")
    assert not f["neighbor_mask"].any() and not f["neighbor_rel_pos"].any()
    assert not f["neighbor_rel_vel"].any() and f["neighbor_count"][0] == 0
    # isolation -1 plus the shared components term -(C - 1)/(n - 1) with C = 2
    terms0 = infos["agent_0"]["reward_terms"]
    assert terms0["connectivity"] == pytest.approx(-1.0 - 1.0 / (n - 1))
    assert terms0["cohesion"] == 0.0 and terms0["collision"] == 0.0
    for a in ("agent_1", "agent_2"):
        assert infos[a]["reward_terms"]["connectivity"] == pytest.approx(-1.0 / (n - 1))
    assert rewards["agent_0"] < min(rewards[a] for a in ("agent_1", "agent_2", "agent_3"))
    assert infos["agent_0"]["metrics"]["components"] == 2


def test_robot_exactly_at_r_is_visible_and_just_beyond_is_not():
    env = _env(3)
    # (0, 3) is exactly at r = 3; below, |(3, 4)| = 5 is exactly at r = 5
    start = np.array([[0.0, 0.0], [0.0, R], [0.0, -R - 1e-9]])
    obs, _ = env.reset(seed=0, options={"initial_positions": start})
    f = _fields(env, obs, "agent_0")
    assert f["neighbor_count"][0] == 1
    np.testing.assert_array_equal(f["neighbor_mask"], [1.0, 0.0])
    np.testing.assert_array_equal(f["neighbor_rel_pos"][0], [0.0, R])
    assert _fields(env, obs, "agent_2")["neighbor_count"][0] == 0
    env5 = swarm_marl.parallel_env("aggregation", n_agents=2, visibility_radius=5.0)
    obs, _ = env5.reset(seed=0, options={"initial_positions": np.array([[0.0, 0.0],
                                                                        [3.0, 4.0]])})
    for a in ("agent_0", "agent_1"):
        f = env5.observation_layout.unflatten(obs[a])
        assert f["neighbor_mask"][0] == 1.0 and f["neighbor_count"][0] == 1


def test_neighbor_slots_nearest_first_with_relative_values():
    env = _env(4, max_neighbors=2)
    start = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, -1.0], [0.0, 2.5]])
    obs, _ = env.reset(seed=0, options={"initial_positions": start})
    f = _fields(env, obs, "agent_0")
    assert f["neighbor_count"][0] == 3            # all within r, only K = 2 slots
    np.testing.assert_array_equal(f["neighbor_rel_pos"], [[0.0, -1.0], [2.0, 0.0]])
    vel = {"agent_0": [0.5, 0.0], "agent_1": [0.0, 0.0], "agent_2": [0.0, 1.0],
           "agent_3": [0.0, 0.0]}
    obs, *_ = env.step({a: np.asarray(v, np.float32) for a, v in vel.items()})
    f = _fields(env, obs, "agent_0")
    np.testing.assert_allclose(f["velocity"], [0.5, 0.0])
    # after the step robot 2 is at (0, -0.95) and robot 0 at (0.025, 0): v_2 - v_0 = (-0.5, 1)
    np.testing.assert_allclose(f["neighbor_rel_vel"][0], [-0.5, 1.0])
    np.testing.assert_allclose(f["neighbor_rel_pos"][0], [-0.025, -0.95], atol=1e-6)


def test_nothing_beyond_r_leaks_into_the_observation():
    n = 6
    near = np.array([[0.0, 0.0], [1.0, 0.5], [-0.5, 1.5]])
    far_a = np.array([[10.0, 0.0], [-8.0, 3.0], [0.0, -20.0]])
    far_b = np.array([[4.0, 4.0], [-30.0, -30.0], [4.5, -1.5]])
    env_a, env_b = _env(n), _env(n)
    obs_a, _ = env_a.reset(seed=0, options={"initial_positions": np.concatenate([near, far_a])})
    obs_b, _ = env_b.reset(seed=0, options={"initial_positions": np.concatenate([near, far_b])})
    for a in ("agent_0", "agent_1", "agent_2"):
        np.testing.assert_array_equal(obs_a[a], obs_b[a])
    rng = np.random.default_rng(0)
    for _ in range(3):
        mine = {f"agent_{i}": rng.uniform(-1, 1, 2) for i in range(3)}
        # the far robots move differently in the two worlds but stay beyond r
        act_a = {**mine, **{f"agent_{i}": rng.uniform(-1, 1, 2) for i in range(3, n)}}
        act_b = {**mine, **{f"agent_{i}": rng.uniform(-1, 1, 2) for i in range(3, n)}}
        obs_a, *_ = env_a.step(act_a)
        obs_b, *_ = env_b.step(act_b)
        for pos in (env_a.positions, env_b.positions):
            d = np.linalg.norm(pos[3:, None] - pos[None, :3], axis=-1)
            assert d.min() > R
        for a in ("agent_0", "agent_1", "agent_2"):
            np.testing.assert_array_equal(obs_a[a], obs_b[a])
