"""The JaxMARL interface of ``swarm_marl.jax_env`` (issue 21, item 1): agents, spaces, reset
options, jit and vmap over keys, auto-reset, the adapter masks, infos, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

jax = pytest.importorskip("jax")
jnp = pytest.importorskip("jax.numpy")

import swarm_marl  # noqa: E402
from swarm_marl.jax import state_from_numpy, state_to_numpy  # noqa: E402


@pytest.fixture(scope="module")
def env():
    return swarm_marl.jax_env("aggregation", n_agents=5, max_cycles=4)


@pytest.fixture(scope="module")
def batched(env):
    """``reset`` and ``step`` vmapped over 3 keys, jitted once for the module."""
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    return reset, step


def test_interface_is_jaxmarl(env):
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv

    assert isinstance(env, MultiAgentEnv)
    pz = swarm_marl.parallel_env("aggregation", n_agents=5, max_cycles=4)
    assert env.agents == pz.possible_agents and env.num_agents == 5
    for a in env.agents:
        ob, ac = env.observation_space(a), env.action_space(a)
        np.testing.assert_array_equal(ob.low, pz.observation_space(a).low)
        np.testing.assert_array_equal(ob.high, pz.observation_space(a).high)
        assert ob.shape == pz.observation_space(a).shape and ob.dtype == jnp.float32
        np.testing.assert_array_equal(ac.low, pz.action_space(a).low)
        np.testing.assert_array_equal(ac.high, pz.action_space(a).high)


def test_reset_options_fix_the_start(env):
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    obs, state = env.reset(jax.random.key(0), options={"initial_positions": pos})
    np.testing.assert_allclose(np.asarray(state.swarm.pos), pos)
    pz = swarm_marl.parallel_env("aggregation", n_agents=5)
    want, _ = pz.reset(seed=0, options={"initial_positions": pos})
    for a in env.agents:
        np.testing.assert_allclose(np.asarray(obs[a]), want[a], atol=1e-6)
    with pytest.raises(ValueError, match="initial_positions.*shape"):
        env.reset(jax.random.key(0), options={"initial_positions": pos[:3]})
    with pytest.raises(ValueError, match="finite"):
        env.reset(jax.random.key(0), options={"initial_positions": pos * np.nan})
    with pytest.warns(UserWarning, match="ignores unknown options"):
        env.reset(jax.random.key(0), options={"initial_speed": 1.0})


def test_unicycle_headings_option():
    env = swarm_marl.jax_env("aggregation", n_agents=3, dynamics="unicycle")
    theta = np.array([0.5, 4.0, -1.0])  # 4.0 is wrapped into [-π, π)
    obs, state = env.reset(jax.random.key(1), options={"initial_headings": theta})
    got = np.asarray(state.swarm.extras["heading"])
    np.testing.assert_allclose(got, [0.5, 4.0 - 2 * math.pi, -1.0], atol=1e-6)
    lay = env.observation_layout
    np.testing.assert_allclose(np.asarray(obs["agent_1"])[lay.slices["heading"]],
                               [math.cos(4.0), math.sin(4.0)], atol=1e-6)


def test_jit_vmap_auto_reset_and_infos(env, batched):
    reset, step = batched
    keys = jax.random.split(jax.random.key(3), 3)
    obs, state = reset(keys)
    assert obs["agent_0"].shape == (3, env.obs_dim)
    act = {a: jnp.full((3, 2), 0.3) for a in env.agents}
    for k in range(1, 5):
        obs, state, rew, dones, infos = step(jax.random.split(jax.random.key(10 + k), 3),
                                             state, act)
        flat = np.stack([np.asarray(obs[a]) for a in env.agents])
        assert np.all(np.isfinite(flat))
        space = env.observation_space("agent_0")
        assert np.all((flat >= space.low) & (flat <= space.high))
        done = np.asarray(dones["__all__"])
        np.testing.assert_array_equal(done, k == 4)  # max_cycles = 4 truncates
        np.testing.assert_array_equal(np.asarray(state.step), 0 if k == 4 else k)  # auto-reset
        for a in env.agents:
            np.testing.assert_array_equal(np.asarray(dones[a]), k == 4)
    leaves = jax.tree.leaves(infos)
    assert leaves and all(x.shape == (3, env.num_agents) for x in leaves)
    assert set(infos["reward_terms"]) == {"cohesion", "collision", "connectivity", "effort"}
    assert "radius_max" in infos["metrics"]
    assert set(infos["cost_terms"]) == {"proximity"} and infos["success"].dtype == bool
    np.testing.assert_array_equal(np.asarray(infos["cost"]),
                                  np.asarray(infos["cost_terms"]["proximity"]))
    # the reward is the weighted sum of the terms
    w = env.params.reward_weights
    total = sum(w[k] * np.asarray(v) for k, v in infos["reward_terms"].items())
    np.testing.assert_allclose(np.stack([np.asarray(rew[a]) for a in env.agents], -1), total,
                               rtol=1e-5, atol=1e-6)


def test_auto_reset_is_jaxmarls(env, batched):
    """``step`` draws a new start only where an episode ended, with JaxMARL's values."""
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv

    reset, step = batched
    obs, state = reset(jax.random.split(jax.random.key(8), 3))
    state = state.replace(swarm=state.swarm.replace(t=jnp.array([0, 3, 1], jnp.int32)))
    act = {a: jnp.full((3, 2), -0.4) for a in env.agents}
    keys = jax.random.split(jax.random.key(9), 3)
    got = step(keys, state, act)
    want = jax.jit(jax.vmap(lambda k, s, a: MultiAgentEnv.step(env, k, s, a)))(keys, state, act)
    np.testing.assert_array_equal(np.asarray(got[3]["__all__"]), [False, True, False])
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    np.testing.assert_array_equal(np.asarray(got[1].step), [1, 0, 2])  # lane 1 started again


def test_jaxmarl_log_wrapper_takes_it(env):
    from jaxmarl.wrappers.baselines import LogWrapper

    wrapped = LogWrapper(env)
    obs, state = wrapped.reset(jax.random.key(0))
    act = {a: jnp.zeros(2) for a in env.agents}
    for i in range(4):
        obs, state, rew, dones, infos = wrapped.step(jax.random.key(i), state, act)
    assert bool(infos["returned_episode"].all())
    assert infos["returned_episode_lengths"].shape == (env.num_agents,)


def test_failed_robots_are_masked():
    """A failed robot stays in its slot: done, its actions ignored, its rewards 0."""
    env = swarm_marl.jax_env("aggregation", n_agents=4,
                             faults={"failure_times": [1, -1, -1, -1]})
    obs, state = env.reset(jax.random.key(0))
    act = {a: jnp.array([1.0, 0.0]) for a in env.agents}
    step = jax.jit(env.step_env)
    obs, state, rew, dones, infos = step(jax.random.key(1), state, act)
    assert not bool(dones["agent_0"])
    obs, state, rew, dones, infos = step(jax.random.key(2), state, act)   # t = 1: agent_0 fails
    assert bool(dones["agent_0"]) and not bool(dones["agent_1"])
    assert not bool(state.swarm.alive[0]) and bool(infos["terminated"][0])
    pos0 = np.asarray(state.swarm.pos[0])
    obs, state, rew, dones, infos = step(jax.random.key(3), state, act)
    assert float(rew["agent_0"]) == 0.0 and float(rew["agent_1"]) != 0.0
    np.testing.assert_array_equal(np.asarray(state.swarm.pos[0]), pos0)  # a stopped robot


def test_actions_are_clipped_and_nan_is_zero(env):
    obs, state = env.reset(jax.random.key(0))
    step = jax.jit(env.step_env)
    big = {a: jnp.array([5.0, 0.0]) for a in env.agents}
    one = {a: jnp.array([1.0, 0.0]) for a in env.agents}
    nan = {a: jnp.array([jnp.nan, 0.0]) for a in env.agents}
    zero = {a: jnp.zeros(2) for a in env.agents}
    a1 = step(jax.random.key(1), state, big)[1].swarm.pos
    a2 = step(jax.random.key(1), state, one)[1].swarm.pos
    np.testing.assert_array_equal(np.asarray(a1), np.asarray(a2))
    b1 = step(jax.random.key(1), state, nan)
    b2 = step(jax.random.key(1), state, zero)
    np.testing.assert_array_equal(np.asarray(b1[1].swarm.pos), np.asarray(b2[1].swarm.pos))
    assert np.all(np.isfinite(np.asarray(b1[1].obs)))


def test_state_roundtrip_with_numpy(env):
    obs, state = env.reset(jax.random.key(5))
    back = state_from_numpy(env, state_to_numpy(env, state))
    np.testing.assert_array_equal(np.asarray(back.swarm.pos), np.asarray(state.swarm.pos))
    np.testing.assert_allclose(np.asarray(back.obs), np.asarray(state.obs), atol=1e-6)


def test_bad_config_fails_early_naming_the_parameter():
    with pytest.raises(ValueError, match="n_agents"):
        swarm_marl.jax_env("aggregation", n_agents=0)
    with pytest.raises(ValueError, match="unknown parameter"):
        swarm_marl.jax_env("aggregation", speed=2)
    with pytest.raises(ValueError, match="out_of_bounds"):
        swarm_marl.jax_env("aggregation", out_of_bounds="error")
    with pytest.raises(ValueError, match="obs_mode"):
        swarm_marl.jax_env("aggregation", obs_mode="dict")
    with pytest.raises(ValueError, match="could not sample a connected"):
        swarm_marl.jax_env("aggregation", n_agents=20, init_spread=50.0, max_init_tries=2)


@pytest.mark.slow
def test_throughput_benchmark_runs():
    from benchmarks.jax_env_fps import measure

    rows = measure(b=2, n=3, t=30, repeats=1)
    assert [r["system"].split("(")[0] for r in rows][0] == "swarm_marl.jax_env"
    assert all(r["agent_steps_per_s"] > 0 for r in rows)
    if len(rows) == 2:
        assert rows[1]["ratio"] == 1.0
