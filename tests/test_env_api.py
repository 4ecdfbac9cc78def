"""PettingZoo contracts of every registered scenario, and the adapter's own API.

Parametrized over ``swarm_marl.scenario_names()`` at import, so a newly registered scenario
is covered automatically.
"""

from __future__ import annotations

import importlib
import pickle

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test

import swarm_marl
from swarm_marl.envs import SwarmParallelEnv

NAMES = swarm_marl.scenario_names()
SMALL = {"n_agents": 6}

pytestmark = pytest.mark.filterwarnings("ignore:reset\\(\\) ignores unknown options")


def _actions(env, rng):
    size = env.action_space(env.possible_agents[0]).shape[0]
    return {a: rng.uniform(-1, 1, size).astype(np.float32) for a in env.agents}


# ------------------------------------------------------------------- PettingZoo checkers


@pytest.mark.parametrize("name", NAMES)
def test_parallel_api(name):
    parallel_api_test(swarm_marl.parallel_env(name, **SMALL), num_cycles=60)


@pytest.mark.parametrize("name", NAMES)
def test_parallel_api_dict_obs_and_single_agent(name):
    parallel_api_test(swarm_marl.parallel_env(name, obs_mode="dict", **SMALL), num_cycles=20)
    parallel_api_test(swarm_marl.parallel_env(name, n_agents=1), num_cycles=20)


@pytest.mark.parametrize("name", NAMES)
def test_parallel_seed(name):
    parallel_seed_test(lambda: swarm_marl.parallel_env(name, **SMALL), num_cycles=60)


@pytest.mark.parametrize("name", NAMES)
def test_aec_api(name):
    api_test(swarm_marl.env(name, **SMALL), num_cycles=30)


def _versioned_modules():
    return [(name, v) for name in NAMES for v in swarm_marl.scenario_versions(name)]


@pytest.mark.parametrize("name,version", _versioned_modules())
def test_max_cycles_on_versioned_module(name, version):
    mod = importlib.import_module(f"swarm_marl.envs.{name}_v{version}")
    max_cycles_test(mod)


@pytest.mark.parametrize("name,version", _versioned_modules())
def test_versioned_module_api(name, version):
    mod = importlib.import_module(f"swarm_marl.envs.{name}_v{version}")
    par = mod.parallel_env(max_cycles=200)
    assert isinstance(par, SwarmParallelEnv)
    assert par.max_cycles == 200 and par.params.max_cycles == 200
    assert par.metadata["name"] == f"{name}_v{version}"
    assert par.scenario.version == version
    aec = mod.env()
    aec.reset(seed=0)
    assert aec.agents == aec.possible_agents
    raw = mod.raw_env(**SMALL)
    raw.reset(seed=0)
    assert len(raw.agents) == 6
    assert "name" in raw.metadata


def test_the_bare_name_is_the_latest_version():
    for name in NAMES:
        versions = swarm_marl.scenario_versions(name)
        assert swarm_marl.get_scenario(name) is swarm_marl.get_scenario(f"{name}_v{versions[-1]}")
    with pytest.raises(ValueError, match="no version 9"):
        swarm_marl.get_scenario("aggregation_v9")


def test_aggregation_module_and_registry():
    from swarm_marl.envs import aggregation_v0

    assert "aggregation" in swarm_marl.scenario_names()
    assert swarm_marl.scenario_names() == sorted(swarm_marl.scenario_names())
    env = aggregation_v0.parallel_env(max_cycles=200)
    obs, infos = env.reset(seed=0)
    assert env.scenario.name == "aggregation" and len(obs) == 10
    assert callable(aggregation_v0.raw_env) and callable(aggregation_v0.env)
    assert set(aggregation_v0.__all__) == {"env", "parallel_env", "raw_env"}
    assert swarm_marl.get_scenario("aggregation_v0") is type(env.scenario)


# --------------------------------------------------------------------- spaces and state


@pytest.mark.parametrize("name", NAMES)
def test_spaces_state_and_observations_over_many_steps(name):
    env = swarm_marl.parallel_env(name, max_cycles=300, **SMALL)
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=0)
    box = env.observation_space(env.agents[0])
    assert isinstance(box, spaces.Box) and box.dtype == np.float32
    assert np.isfinite(box.low).all() and np.isfinite(box.high).all()
    assert box.shape == (env.observation_layout.size,)
    act = env.action_space(env.agents[0])
    assert isinstance(act, spaces.Box) and act.dtype == np.float32
    d = env.params.dim  # the motion part is [-1, 1]^d; a scenario may append e.g. a message
    np.testing.assert_array_equal(act.low[:d], -1.0)
    np.testing.assert_array_equal(act.high[:d], 1.0)
    assert act.shape == (env.scenario.action_size,) and act.shape[0] >= d
    assert np.isfinite(act.low).all() and np.isfinite(act.high).all()
    assert env.state_space.contains(env.state())
    steps = 0
    while env.agents:
        for a, o in obs.items():
            assert o.dtype == np.float32 and box.contains(o), (a, steps)
        state = env.state()
        assert state.shape == env.state_space.shape and env.state_space.contains(state)
        np.testing.assert_allclose(state[: env.params.n_agents * env.params.dim],
                                   env.positions.ravel(), rtol=1e-6)
        obs, rewards, terms, truncs, infos = env.step(_actions(env, rng))
        steps += 1
    assert steps == 300


@pytest.mark.parametrize("name", NAMES)
def test_dict_observations_in_dict_space(name):
    env = swarm_marl.parallel_env(name, obs_mode="dict", max_cycles=50, **SMALL)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    space = env.observation_space("agent_0")
    assert isinstance(space, spaces.Dict) and set(space) == {"self", "neighbors", "mask"}
    flat = swarm_marl.parallel_env(name, max_cycles=50, **SMALL)
    fobs, _ = flat.reset(seed=1)
    lay = flat.observation_layout
    while env.agents:
        for a in obs:
            assert space.contains(obs[a]), a
            fields = lay.unflatten(fobs[a])
            k, d = env.params.max_neighbors, env.params.dim
            np.testing.assert_array_equal(obs[a]["mask"], fields["neighbor_mask"].astype(np.int8))
            np.testing.assert_array_equal(
                obs[a]["neighbors"], np.concatenate([fields["neighbor_rel_pos"],
                                                     fields["neighbor_rel_vel"]], -1))
            assert obs[a]["neighbors"].shape == (k, 2 * d)
        actions = _actions(env, rng)
        obs, *_ = env.step(actions)
        fobs, *_ = flat.step(actions)


@pytest.mark.parametrize("name", NAMES)
def test_agents_list_semantics_and_truncation(name):
    env = swarm_marl.parallel_env(name, max_cycles=5, **SMALL)
    rng = np.random.default_rng(2)
    assert env.agents == []
    assert env.possible_agents == [f"agent_{i}" for i in range(6)]
    env.reset(seed=2)
    assert env.agents == env.possible_agents and env.agents is not env.possible_agents
    assert env.num_agents == 6 and env.max_num_agents == 6
    for t in range(5):
        obs, rewards, terms, truncs, infos = env.step(_actions(env, rng))
        assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos)
        if t < 4:
            assert not any(truncs.values()) and len(env.agents) == 6
    assert all(truncs.values()) and len(truncs) == 6
    assert env.agents == []
    env.reset()
    assert env.agents == env.possible_agents
    env.max_cycles = 2
    env.reset(seed=3)
    env.step(_actions(env, rng))
    _, _, _, truncs, _ = env.step(_actions(env, rng))
    assert all(truncs.values()) and env.agents == []


@pytest.mark.parametrize("name", NAMES)
def test_infos_and_rewards_are_consistent(name):
    env = swarm_marl.parallel_env(name, agent_infos=True, max_cycles=20, **SMALL)
    rng = np.random.default_rng(4)
    obs, infos = env.reset(seed=4)
    assert set(infos) == set(env.agents)
    weights = env.params.reward_weights
    for _ in range(10):
        obs, rewards, terms, truncs, infos = env.step(_actions(env, rng))
        for a, info in infos.items():
            assert {"reward_terms", "metrics", "saturated", "saturation_rate"} <= set(info)
            want = sum(weights[k] * v for k, v in info["reward_terms"].items())
            assert rewards[a] == pytest.approx(want, rel=1e-9, abs=1e-12)
            assert isinstance(rewards[a], float)
            assert 0.0 <= info["saturation_rate"] <= 1.0
            assert isinstance(info["saturated"], bool)
            for key in ("radius_max", "radius_rms", "min_distance", "collisions",
                        "components", "alive", "saturation_fraction"):
                assert key in info["metrics"]
        assert all(i["metrics"] == infos["agent_0"]["metrics"] for i in infos.values())


@pytest.mark.parametrize("name", NAMES)
def test_positions_and_velocities_are_copies(name):
    env = swarm_marl.parallel_env(name, **SMALL)
    env.reset(seed=5)
    env.step(_actions(env, np.random.default_rng(5)))
    pos, vel = env.positions, env.velocities
    assert pos.shape == vel.shape == (6, env.params.dim)
    pos[:] = 1e6
    vel[:] = 1e6
    assert np.abs(env.positions).max() < 1e5 and np.abs(env.velocities).max() < 1e5
    st = env.swarm_state
    st.pos[:] = 1e6
    assert np.abs(env.positions).max() < 1e5
    s = env.state()
    s[:] = 1e6
    assert np.abs(env.state()).max() < 1e5


@pytest.mark.parametrize("name", NAMES)
def test_reset_with_initial_positions_starts_exactly_there(name):
    env = swarm_marl.parallel_env(name, **SMALL)
    start = np.random.default_rng(6).uniform(-1, 1, (6, env.params.dim))
    obs, _ = env.reset(seed=1, options={"initial_positions": start})
    np.testing.assert_array_equal(env.positions, start)
    np.testing.assert_array_equal(env.velocities, 0.0)
    fields = env.observation_layout.unflatten(obs["agent_0"])
    r = env.params.visibility_radius
    dist0 = np.linalg.norm(start - start[0], axis=1)
    assert fields["neighbor_count"][0] == np.sum((dist0 <= r)[1:])


@pytest.mark.parametrize("name", NAMES)
def test_pickle_round_trip(name):
    env = swarm_marl.parallel_env(name, **SMALL)
    env.reset(seed=7)
    rng = np.random.default_rng(7)
    for _ in range(3):
        env.step(_actions(env, rng))
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.positions, env.positions)
    for _ in range(10):
        actions = _actions(env, rng)
        out1 = env.step(actions)
        out2 = clone.step(actions)
        assert data_equivalence(out1, out2)
    # the generator travels with it: the next seedless resets agree
    o1, _ = env.reset()
    o2, _ = clone.reset()
    assert data_equivalence(o1, o2)


def test_observation_and_action_space_reject_unknown_agents():
    env = swarm_marl.parallel_env("aggregation", **SMALL)
    for fn in (env.observation_space, env.action_space):
        with pytest.raises(KeyError, match="agent_99"):
            fn("agent_99")
    assert env.observation_space("agent_0") is env.observation_space("agent_5")
