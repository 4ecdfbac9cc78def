"""The batched swarm env and its native SB3 ``VecEnv``: the SB3 contract, seeding, equivalences.

Contract checked against ``stable_baselines3.common.vec_env`` (``VecEnv`` / ``DummyVecEnv``
semantics): shapes and dtypes, auto-reset with ``terminal_observation``,
``TimeLimit.truncated`` exactly at ``max_cycles``, per-slot dones, ``episode`` infos,
seeding, ``get_attr`` / ``set_attr`` / ``env_method``, rendering, and that the batched step
equals stepping each swarm alone (through ``Scenario.step`` and through the PettingZoo env).
"""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv, VecMonitor, VecNormalize

import swarm_marl
from swarm_marl.envs.batched import BatchedSwarmEnv
from swarm_marl.envs.sb3 import sb3_vec_env
from swarm_marl.scenarios import make_scenario
from swarm_marl.scenarios.aggregation import Aggregation

B, N = 3, 4


def make(num_swarms=B, seed=0, **kw):
    kw.setdefault("n_agents", N)
    kw.setdefault("max_cycles", 6)
    return sb3_vec_env("aggregation", num_swarms=num_swarms, seed=seed, **kw)


def actions_for(venv, rng, scale=1.0):
    return (scale * rng.uniform(-1, 1, (venv.num_envs, venv.action_space.shape[0]))).astype(
        np.float32)


class StaggeredStop(Aggregation):
    """Test-only scenario (not registered): agent i terminates once t >= 2 + i."""

    def terminations(self, state, graph):
        return state.t[:, None] >= 2 + np.arange(state.alive.shape[1])[None, :]


# ---------------------------------------------------------------------------------------------
# shapes, dtypes, spaces
# ---------------------------------------------------------------------------------------------
def test_reset_and_step_shapes_dtypes_and_spaces(rng):
    venv = make()
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == B * N
    obs_dim = venv.observation_layout.size
    assert venv.observation_space.shape == (obs_dim,)
    assert venv.observation_space.dtype == np.float32
    assert venv.action_space.shape == (2,) and venv.action_space.dtype == np.float32
    assert np.all(venv.action_space.low == -1) and np.all(venv.action_space.high == 1)
    assert np.all(np.isfinite(venv.observation_space.low))
    obs = venv.reset()
    assert obs.shape == (B * N, obs_dim) and obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    for _ in range(15):  # crosses two auto-resets
        obs, rew, dones, infos = venv.step(actions_for(venv, rng, scale=1.5))
        assert obs.shape == (B * N, obs_dim) and obs.dtype == np.float32
        assert rew.shape == (B * N,) and rew.dtype == np.float32
        assert dones.shape == (B * N,) and dones.dtype == bool
        assert isinstance(infos, list) and len(infos) == B * N
        assert all(venv.observation_space.contains(o) for o in obs)
        assert np.isfinite(rew).all()
        for k, info in enumerate(infos):
            # lean infos: the slot's cost, and what SB3 reads only on the steps it is done
            assert isinstance(info["cost"], float) and info["cost"] >= 0
            extra = set(info) - {"cost"}
            assert extra <= {"terminal_observation", "TimeLimit.truncated", "episode"}
            assert bool(extra) == bool(dones[k])
            if dones[k]:
                assert isinstance(info["TimeLimit.truncated"], bool)
        # the terms and metrics as arrays on the VecEnv
        assert set(venv.reward_terms) == {"cohesion", "collision", "connectivity", "effort"}
        assert all(v.shape == (B, N) for v in venv.reward_terms.values())
        assert set(venv.metrics) >= {"radius_max", "components", "saturation_fraction"}
        assert all(np.shape(v) == (B,) for v in venv.metrics.values())
        assert "lambda2" not in venv.metrics  # λ2 only on request
        assert venv.lambda2().shape == (B,)


def test_agent_infos_opt_in_gives_per_slot_copies_of_the_arrays(rng):
    venv = make(num_swarms=3, n_agents=N, max_cycles=7, seed=1, agent_infos=True)
    venv.reset()
    for _ in range(9):
        _, rew, dones, infos = venv.step(actions_for(venv, rng))
        for k, info in enumerate(infos):
            b, i = divmod(k, N)
            assert set(info) >= {"metrics", "reward_terms", "saturated", "TimeLimit.truncated"}
            assert info["reward_terms"] == {t: v[b, i] for t, v in venv.reward_terms.items()}
            assert info["metrics"] == {m: v[b] for m, v in venv.metrics.items()}
            assert info["saturated"] == bool(venv.last_step.saturated[b, i])
        w = venv.params.reward_weights
        want = sum(w[t] * v for t, v in venv.reward_terms.items()).reshape(-1)
        np.testing.assert_allclose(rew, want * venv.last_step.active.reshape(-1), rtol=1e-6,
                                   atol=1e-6)


def test_importing_swarm_marl_imports_neither_torch_nor_sb3():
    code = ("import sys, swarm_marl, swarm_marl.envs.sb3, swarm_marl.envs.batched; "
            "bad = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bad_arguments_fail_early_with_named_parameter():
    with pytest.raises(ValueError, match="obs_mode"):
        sb3_vec_env("aggregation", obs_mode="dict")
    with pytest.raises(ValueError, match="num_swarms"):
        sb3_vec_env("aggregation", num_swarms=0)
    with pytest.raises(ValueError, match="n_agents"):
        sb3_vec_env("aggregation", n_agents=0)
    with pytest.raises(ValueError, match="render_mode"):
        sb3_vec_env("aggregation", render_mode="video")
    with pytest.raises(ValueError, match="unknown scenario"):
        sb3_vec_env("no_such_scenario")
    with pytest.raises(ValueError, match="seed"):
        make().seed(-1)


def test_actions_nan_raises_wrong_shape_raises_out_of_range_is_clipped(rng):
    venv = make()
    venv.reset()
    bad = np.zeros((venv.num_envs, 2), np.float32)
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.step(bad)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((venv.num_envs, 3), np.float32))
    big = actions_for(venv, rng, scale=4.0)
    a, b = make(seed=7), make(seed=7)
    a.reset(), b.reset()
    oa, ra, _, _ = a.step(big)
    ob, rb, _, _ = b.step(np.clip(big, -1, 1))
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    strict = make(out_of_bounds="error")
    strict.reset()
    with pytest.raises(ValueError, match="out_of_bounds"):
        strict.step(big)


# ---------------------------------------------------------------------------------------------
# auto-reset, terminal observations, time limits, episode infos
# ---------------------------------------------------------------------------------------------
def test_time_limit_terminal_observation_and_autoreset(rng):
    T = 6
    venv = make(max_cycles=T, seed=3)
    twin = BatchedSwarmEnv("aggregation", num_swarms=B, seed=3, n_agents=N, max_cycles=T)
    twin.reset()
    obs = venv.reset()
    returns = np.zeros(B * N)
    for _ in range(2):
        for t in range(1, T + 1):
            act = actions_for(venv, rng)
            before = venv.batched.state.copy()
            obs, rew, dones, infos = venv.step(act)
            returns += rew
            if t < T:
                assert not dones.any()
                assert not any(i.get("TimeLimit.truncated", False) for i in infos)
                assert not any("terminal_observation" in i or "episode" in i for i in infos)
                continue
            # exactly at max_cycles: every slot done, truncated (not terminated)
            assert dones.all()
            assert all(i["TimeLimit.truncated"] is True for i in infos)
            # the terminal observation is the true last observation (Scenario.step by hand)
            sc = venv.scenario
            res = sc.step(before, act.reshape(B, N, 2).astype(float))
            last = sc.layout.flatten(res.obs).reshape(B * N, -1)
            term = np.stack([i["terminal_observation"] for i in infos])
            np.testing.assert_array_equal(term, last)
            # the returned obs are the first obs of the next episode, not the terminal ones
            assert not np.allclose(obs, last)
            np.testing.assert_array_equal(obs, twin.reset_swarms(range(B)).reshape(B * N, -1))
            # episode statistics of every agent
            for k, info in enumerate(infos):
                assert info["episode"]["l"] == T
                assert info["episode"]["r"] == pytest.approx(returns[k], rel=1e-5, abs=1e-5)
                assert info["episode"]["t"] >= 0
            returns[:] = 0
            assert np.all(venv.batched.state.t == 0)


def test_vec_monitor_agrees_with_the_builtin_episode_infos(rng):
    venv = VecMonitor(make(max_cycles=4))
    venv.reset()
    for _ in range(4):
        _, _, dones, infos = venv.step(actions_for(venv, rng))
    assert dones.all()
    # VecMonitor overwrote "episode" with its own float32 sums: same numbers
    inner = make(max_cycles=4)
    inner.reset()
    rng2 = np.random.default_rng(12345)
    for _ in range(4):
        _, _, _, infos2 = inner.step(actions_for(inner, rng2))
    for a, b in zip(infos, infos2, strict=True):
        assert a["episode"]["l"] == b["episode"]["l"] == 4
        assert a["episode"]["r"] == pytest.approx(b["episode"]["r"], rel=1e-5, abs=1e-5)


def test_per_slot_dones_with_staggered_terminations(rng):
    T = 20
    sc = StaggeredStop(n_agents=N, max_cycles=T)
    venv = sb3_vec_env(sc, num_swarms=2, seed=0)
    venv.reset()
    ended_at = {}
    for t in range(1, N + 2):
        obs, rew, dones, infos = venv.step(actions_for(venv, rng))
        for k in np.flatnonzero(dones):
            ended_at.setdefault(int(k), []).append(t)
        agent = np.tile(np.arange(N), 2)
        if t <= N:
            # agent i terminates exactly at t = 2 + i (agent 0 at t = 2, ...)
            newly = agent == t - 2
            if t >= 2:
                assert np.array_equal(dones, newly | (t == N + 1))
            for k in np.flatnonzero(newly):
                assert infos[k]["episode"]["l"] == t
                assert infos[k]["TimeLimit.truncated"] is False
                assert "terminal_observation" in infos[k]
            # slots that finished earlier: zero obs, zero reward ("black death")
            dead = agent < t - 2
            assert np.all(obs[dead] == 0) and np.all(rew[dead] == 0)
            assert not np.all(obs[~dead] == 0)
    # the last agent (i = N - 1) terminates at t = N + 1: the swarm's episode ends, all slots
    # are done (the black-death ones without an "episode") and the swarm was reset
    assert dones.all()
    assert [("episode" in i) for i in infos] == [a == N - 1 for a in agent]
    assert np.all(venv.batched.state.t == 0)
    assert not np.any(np.all(obs == 0, axis=1))
    assert all(ended_at[k][0] == 2 + (k % N) for k in ended_at)


def test_dead_robots_keep_their_slot_with_an_alive_mask(rng):
    times = [-1, 2, -1, -1]
    env = BatchedSwarmEnv("aggregation", num_swarms=2, seed=0, n_agents=N, max_cycles=8,
                          faults={"failure_times": times})
    env.reset()
    outs = [env.step(rng.uniform(-1, 1, (2, N, 2))) for _ in range(8)]
    first_dead = next(t for t, o in enumerate(outs) if not o.alive[:, 1].all())
    o = outs[first_dead]
    assert o.terminated[:, 1].all() and not o.terminated[:, [0, 2, 3]].any()
    assert o.alive[:, [0, 2, 3]].all()
    # after it died: inactive, zero reward, never terminated again, fixed slot
    for later in outs[first_dead + 1:-1]:
        assert not later.active[:, 1].any() and np.all(later.reward[:, 1] == 0)
        assert not later.terminated[:, 1].any()
        assert later.obs.shape == (2, N, env.obs_dim)
    assert outs[-1].done.all() and outs[-1].truncated[:, [0, 2, 3]].all()
    assert not outs[-1].truncated[:, 1].any()


# ---------------------------------------------------------------------------------------------
# seeding
# ---------------------------------------------------------------------------------------------
def rollout(venv, steps, seed=99):
    rng = np.random.default_rng(seed)
    obs = [venv.reset()]
    rews = []
    for _ in range(steps):
        o, r, _, _ = venv.step(actions_for(venv, rng))
        obs.append(o)
        rews.append(r)
    return np.stack(obs), np.stack(rews)


def test_same_seed_same_trajectories_and_swarms_differ():
    o1, r1 = rollout(make(seed=5), 14)
    o2, r2 = rollout(make(seed=5), 14)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    o3, _ = rollout(make(seed=6), 14)
    assert not np.array_equal(o1[0], o3[0])
    # different swarms start differently
    first = o1[0].reshape(B, N, -1)
    assert not np.array_equal(first[0], first[1]) and not np.array_equal(first[1], first[2])
    # seed=None is fresh entropy, not a fixed seed
    assert not np.array_equal(make(seed=None).reset(), make(seed=None).reset())


def test_swarm_streams_do_not_depend_on_the_number_of_swarms():
    small = BatchedSwarmEnv("aggregation", num_swarms=2, seed=11, n_agents=N, max_cycles=3)
    large = BatchedSwarmEnv("aggregation", num_swarms=5, seed=11, n_agents=N, max_cycles=3)
    os_, _ = small.reset()
    ol, _ = large.reset()
    np.testing.assert_array_equal(os_, ol[:2])
    rng = np.random.default_rng(0)
    for _ in range(7):  # two auto-resets: the second and third episodes also agree
        a = rng.uniform(-1, 1, (5, N, 2))
        s, big = small.step(a[:2]), large.step(a)
        np.testing.assert_array_equal(s.obs, big.obs[:2])
        np.testing.assert_array_equal(s.reward, big.reward[:2])


def test_seed_method_takes_effect_at_next_reset_as_in_sb3():
    venv = make(seed=1)
    first = venv.reset()
    assert venv.seed(42) == [42] * venv.num_envs
    np.testing.assert_array_equal(venv.reset(), make(seed=42).reset())
    assert not np.array_equal(first, make(seed=42).reset())
    # without a new seed, reset() continues the streams (new starts)
    assert not np.array_equal(venv.reset(), make(seed=42).reset())


# ---------------------------------------------------------------------------------------------
# batched step == one swarm at a time
# ---------------------------------------------------------------------------------------------
def test_batched_step_equals_per_swarm_scenario_step(rng):
    env = BatchedSwarmEnv("aggregation", num_swarms=4, seed=2, n_agents=5, max_cycles=50)
    env.reset()
    sc = env.scenario
    for _ in range(5):
        before = env.state.copy()
        act = rng.uniform(-1, 1, (4, 5, 2))
        out = env.step(act)
        for b in range(4):
            ref = sc.step(before.select([b]), act[b:b + 1])
            np.testing.assert_allclose(out.obs[b], sc.layout.flatten(ref.obs)[0], atol=1e-6)
            np.testing.assert_allclose(out.reward[b], ref.reward[0], atol=1e-12)
            for k in ref.terms:
                np.testing.assert_allclose(out.terms[k][b], ref.terms[k][0], atol=1e-12)
            for k in ref.metrics:
                np.testing.assert_allclose(out.metrics[k][b], ref.metrics[k][0], atol=1e-9)


def test_vec_env_slots_match_the_pettingzoo_env_agent_by_agent(rng):
    """Slow double-loop reference: slot b*N+i of the VecEnv is agent_i of a ParallelEnv started
    from swarm b's positions."""
    T = 5
    venv = make(num_swarms=2, n_agents=N, max_cycles=T, seed=4)
    obs = venv.reset()
    starts = venv.batched.state.pos.copy()
    pz = []
    for b in range(2):
        env = swarm_marl.parallel_env("aggregation", n_agents=N, max_cycles=T, agent_infos=True)
        o, _ = env.reset(seed=0, options={"initial_positions": starts[b]})
        for i in range(N):
            np.testing.assert_allclose(obs[b * N + i], o[f"agent_{i}"], atol=1e-6)
        pz.append(env)
    for _ in range(T - 1):
        act = actions_for(venv, rng)
        obs, rew, _, infos = venv.step(act)
        for b, env in enumerate(pz):
            o, r, _, _, inf = env.step({f"agent_{i}": act[b * N + i] for i in range(N)})
            for i in range(N):
                k = b * N + i
                np.testing.assert_allclose(obs[k], o[f"agent_{i}"], atol=1e-6)
                assert rew[k] == pytest.approx(r[f"agent_{i}"], rel=1e-6, abs=1e-6)
                terms = {t: v[b, i] for t, v in venv.reward_terms.items()}
                assert terms == pytest.approx(inf[f"agent_{i}"]["reward_terms"])
                metrics = {m: v[b] for m, v in venv.metrics.items()}
                assert metrics == pytest.approx(inf[f"agent_{i}"]["metrics"])


@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_every_scenario_runs_through_the_native_vec_env(name, rng):
    venv = sb3_vec_env(name, num_swarms=2, seed=0, n_agents=4, max_cycles=5)
    obs = venv.reset()
    assert obs.shape == (venv.num_envs, venv.observation_space.shape[0])
    for _ in range(6):
        obs, rew, dones, infos = venv.step(actions_for(venv, rng))
        assert all(venv.observation_space.contains(o) for o in obs)
        assert np.isfinite(rew).all()
    assert len(infos) == venv.num_envs


# ---------------------------------------------------------------------------------------------
# attributes, methods, rendering, wrappers
# ---------------------------------------------------------------------------------------------
def test_get_attr_set_attr_env_method_env_is_wrapped():
    venv = make()
    venv.reset()
    params = venv.get_attr("params")
    assert len(params) == venv.num_envs and all(p is venv.params for p in params)
    assert venv.get_attr("agent_index") == list(range(N)) * B
    assert venv.get_attr("swarm_index") == [k // N for k in range(B * N)]
    assert venv.get_attr("agent_id", [N + 2]) == ["agent_2"]
    assert venv.get_attr("n_agents") == [N] * venv.num_envs  # falls back to the params
    assert venv.get_attr("name", 0) == ["aggregation"]  # falls back to the scenario
    np.testing.assert_array_equal(venv.get_attr("positions", [N + 1])[0],
                                  venv.batched.state.pos[1])
    np.testing.assert_array_equal(venv.get_attr("position", [N + 1])[0],
                                  venv.batched.state.pos[1, 1])
    assert venv.get_attr("np_random", [0])[0] is venv.batched.rngs[0]
    assert venv.has_attr("observation_layout") and not venv.has_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    with pytest.raises(ValueError, match="indices"):
        venv.get_attr("params", [venv.num_envs])
    # user attributes are per slot
    venv.set_attr("tag", "x", indices=[1, 2])
    assert venv.get_attr("tag", [1, 2]) == ["x", "x"]
    assert not venv.has_attr("tag")
    # shared configuration: all slots at once, then it applies
    with pytest.raises(ValueError, match="shared"):
        venv.set_attr("max_cycles", 3, indices=[0])
    with pytest.raises(ValueError, match="read-only"):
        venv.set_attr("positions", 0.0)
    venv.set_attr("max_cycles", 2)
    assert venv.get_attr("max_cycles") == [2] * venv.num_envs
    zero = np.zeros((venv.num_envs, 2), np.float32)
    assert not venv.step(zero)[2].any() and venv.step(zero)[2].all()
    assert venv.env_is_wrapped(VecMonitor) == [False] * venv.num_envs
    img = venv.env_method("render", indices=[N])[0]
    assert img.dtype == np.uint8 and img.ndim == 3


def test_render_returns_uint8_image_of_swarm_zero():
    venv = make()
    venv.reset()
    img = venv.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.std() > 0
    assert len(venv.get_images()) == venv.num_envs
    quiet = make(render_mode=None)
    quiet.reset()
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None
    venv.close()


def test_sb3_wrappers_and_pickling(rng):
    venv = VecNormalize(VecCheckNan(make(), raise_exception=True))
    venv.reset()
    for _ in range(8):
        venv.step(actions_for(venv, rng, scale=2.0))
    raw = make(seed=9)
    raw.reset()
    raw.step(actions_for(raw, rng))
    copy = pickle.loads(pickle.dumps(raw))
    a = actions_for(raw, rng)
    np.testing.assert_array_equal(raw.step(a)[0], copy.step(a)[0])


def test_batched_env_rejects_bad_reset_options():
    env = BatchedSwarmEnv("aggregation", num_swarms=2, seed=0, n_agents=3)
    with pytest.raises(ValueError, match="initial_positions"):
        env.reset(options={"initial_positions": np.zeros((4, 3, 2))})
    with pytest.raises(ValueError, match="one dict per swarm"):
        env.reset(options=[{}])
    with pytest.raises(RuntimeError, match="reset"):
        BatchedSwarmEnv("aggregation", num_swarms=2).step(np.zeros((2, 10, 2)))
    pos = np.random.default_rng(0).uniform(-1, 1, (2, 3, 2))
    env.reset(options={"initial_positions": pos})
    np.testing.assert_array_equal(env.state.pos, pos)
    sc = make_scenario("aggregation", n_agents=3)
    assert BatchedSwarmEnv(sc, num_swarms=1).scenario is sc


def test_stochastic_faults_are_reproducible_and_random_failures_end_agent_episodes(rng):
    faults = {"failure_rate": 0.05, "position_noise": 0.05, "actuation_noise": 0.1}

    def run(seed):
        venv = make(num_swarms=4, seed=seed, max_cycles=30, faults=faults)
        obs, rews, dones = [venv.reset()], [], []
        r = np.random.default_rng(1)
        for _ in range(30):
            o, rew, d, _ = venv.step(actions_for(venv, r))
            obs.append(o), rews.append(rew), dones.append(d)
        return np.stack(obs), np.stack(rews), np.stack(dones)

    o1, r1, d1 = run(8)
    o2, r2, d2 = run(8)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(d1, d2)
    assert not np.array_equal(o1, run(9)[0])
    # some robots failed before the time limit: their slots were done early, exactly once
    early = d1[:-1].sum(axis=0)
    assert early.max() == 1 and early.sum() > 0
    assert d1[-1].all()
