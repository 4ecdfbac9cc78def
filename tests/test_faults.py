"""Each fault option does what it says (robustness issue): failures, sensing and actuation noise."""

import math

import numpy as np
import pytest

import swarm_marl
from swarm_marl.core.faults import (
    FAULT_STATE_KEY,
    FaultLayer,
    FaultModel,
    FaultState,
    FieldOfView,
    NoFaults,
    apply_actuation,
    perturb_relative,
    sample_failures,
)
from swarm_marl.envs.batched import BatchedSwarmEnv, concat_states
from swarm_marl.scenarios import SwarmState, make_scenario
from swarm_marl.scenarios.base import SUCCESS_STREAK_KEY, SUCCESS_VIOLATED_KEY


def rollout(n=8, steps=40, seed=0, **kw):
    env = swarm_marl.parallel_env("aggregation", n_agents=n, max_cycles=steps, agent_infos=True,
                                  **kw)
    obs, _ = env.reset(seed=seed)
    env.action_space("agent_0").seed(seed)  # one Box object is shared by all agents
    history = []
    while env.agents:
        acts = {a: env.action_space(a).sample() for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        history.append((obs, rew, term, trunc, infos, env.swarm_state))
    return env, history


def test_scheduled_failures_leave_agents_and_stop():
    times = [-1, 3, -1, 5, -1, -1]
    env, hist = rollout(n=6, steps=10, faults={"failure_times": times})
    # robot 1 fails at step index 3 (the 4th step), robot 3 at step index 5
    _, _, term3, _, _, st3 = hist[3]
    assert term3["agent_1"] and not term3["agent_0"]
    assert not st3.alive[0, 1] and st3.alive[0, 0]
    later = hist[6]
    assert "agent_1" not in later[0] and "agent_3" not in later[0]
    assert set(later[0]) == {"agent_0", "agent_2", "agent_4", "agent_5"}
    # a stopped robot does not move
    p_fail = hist[4][5].pos[0, 1]
    np.testing.assert_array_equal(hist[-1][5].pos[0, 1], p_fail)
    # failed robots are invisible to survivors: nobody's neighbour count includes them
    assert hist[-1][4]["agent_0"]["metrics"]["alive"] == 4


def test_drifting_failed_robot_moves_at_drift_speed():
    env, hist = rollout(n=5, steps=12, faults={"failure_times": [2, -1, -1, -1, -1],
                                               "failure_mode": "drift", "drift_speed": 0.5})
    p = np.stack([h[5].pos[0, 0] for h in hist])
    step = np.linalg.norm(np.diff(p[4:], axis=0), axis=1)
    np.testing.assert_allclose(step, 0.5 * env.params.max_speed * env.params.dt, rtol=1e-12)


def test_random_failure_rate_and_cap():
    fm = FaultModel(failure_rate=0.3, max_failures=3)
    rng = np.random.default_rng(0)
    alive = np.ones((2000, 10), bool)
    after = sample_failures(fm, alive, np.zeros(2000, np.int64), rng)
    fails = (~after).sum(axis=1)
    assert fails.max() <= 3
    # without the cap the per-robot rate would be 0.3; with it, the mean count is below 3
    uncapped = sample_failures(FaultModel(failure_rate=0.3), alive, np.zeros(2000, np.int64), rng)
    rate = (~uncapped).mean()
    assert abs(rate - 0.3) < 5 * math.sqrt(0.3 * 0.7 / alive.size)


def test_at_least_one_survivor_by_default():
    env, hist = rollout(n=4, steps=30, faults={"failure_rate": 0.9})
    assert all(h[5].alive.sum() >= 1 for h in hist)


def test_position_noise_statistics_and_bounds():
    fm = FaultModel(position_noise=0.1)
    rel = np.zeros((1, 500, 4, 2)) + 1.0
    mask = np.ones((1, 500, 4), bool)
    mask[:, :, 3] = False
    out = perturb_relative(fm, rel, mask, radius=3.0, rng=np.random.default_rng(1))
    err = out[:, :, :3] - 1.0
    assert abs(err.std() - 0.1) < 0.01 and abs(err.mean()) < 0.01
    assert np.all(out[:, :, 3] == 0.0)
    far = perturb_relative(FaultModel(position_noise=5.0), rel * 2.9, mask, 3.0,
                           np.random.default_rng(2))
    assert np.all(np.abs(far) <= 3.0)


def test_range_noise_is_lognormal_with_rssi_parameters():
    fm = FaultModel(range_noise_db=4.0, path_loss_exponent=2.5)
    rel = np.zeros((1, 4000, 1, 2))
    rel[..., 0] = 1.0
    out = perturb_relative(fm, rel, np.ones((1, 4000, 1), bool), 10.0, np.random.default_rng(3))
    log_ratio = 10 * 2.5 * np.log10(np.linalg.norm(out, axis=-1))
    assert abs(log_ratio.std() - 4.0) < 0.2
    # the bearing is kept
    np.testing.assert_allclose(out[..., 1], 0.0)


def test_sensing_noise_changes_observations_not_rewards():
    start = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.2], [1.1, 1.0]])
    a = swarm_marl.parallel_env("aggregation", n_agents=4)
    b = swarm_marl.parallel_env("aggregation", n_agents=4, faults={"position_noise": 0.2})
    oa, _ = a.reset(seed=0, options={"initial_positions": start})
    ob, _ = b.reset(seed=0, options={"initial_positions": start})
    sl = a.observation_layout.slices["neighbor_rel_pos"]
    assert not np.allclose(oa["agent_0"][sl], ob["agent_0"][sl])
    acts = {f"agent_{i}": np.zeros(2, np.float32) for i in range(4)}
    ra = a.step(acts)[1]
    rb = b.step(acts)[1]
    assert ra == rb  # rewards use the true state


def test_field_of_view_hides_robots_behind():
    # robot 0 heads +x (default heading); robot 1 ahead, robot 2 behind
    start = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    env = swarm_marl.parallel_env("aggregation", n_agents=3, connected_start=False,
                                  faults={"field_of_view": math.pi / 2})
    obs, _ = env.reset(seed=0, options={"initial_positions": start})
    lay = env.observation_layout
    o = obs["agent_0"]
    assert o[lay.slices["neighbor_count"]][0] == 1
    np.testing.assert_allclose(o[lay.slices["neighbor_rel_pos"]][:2], [1.0, 0.0])
    # full field of view sees both
    env2 = swarm_marl.parallel_env("aggregation", n_agents=3)
    o2 = env2.reset(seed=0, options={"initial_positions": start})[0]["agent_0"]
    assert o2[lay.slices["neighbor_count"]][0] == 2


def test_actuation_dead_band_and_noise_bounded():
    fm = FaultModel(min_speed=0.2)
    vel = np.array([[[0.1, 0.0], [0.5, 0.0]]])
    out = apply_actuation(fm, vel, 1.0, "norm", None)
    np.testing.assert_array_equal(out, [[[0.0, 0.0], [0.5, 0.0]]])
    noisy = apply_actuation(FaultModel(actuation_noise=2.0), np.ones((1, 1000, 2)) * 0.7, 1.0,
                            "norm", np.random.default_rng(0))
    assert np.all(np.linalg.norm(noisy, axis=-1) <= 1.0 + 1e-12)
    boxed = apply_actuation(FaultModel(actuation_noise=2.0), np.ones((1, 1000, 2)) * 0.7, 1.0,
                            "box", np.random.default_rng(0))
    assert np.all(np.abs(boxed) <= 1.0)


def test_faulty_runs_are_reproducible_with_seed():
    kw = {"faults": {"failure_rate": 0.02, "failure_mode": "drift", "position_noise": 0.05,
                     "actuation_noise": 0.1}}
    _, h1 = rollout(seed=3, **kw)
    _, h2 = rollout(seed=3, **kw)
    for x, y in zip(h1, h2):
        np.testing.assert_array_equal(x[5].pos, y[5].pos)
        assert x[1] == y[1]


def test_stochastic_faults_need_rng_in_pure_step():
    sc = make_scenario("aggregation", n_agents=4, faults={"actuation_noise": 0.1})
    st, _, _ = sc.reset(np.random.default_rng(0), 1)
    with pytest.raises(ValueError, match="rng"):
        sc.step(st, np.zeros((1, 4, 2)))


@pytest.mark.parametrize("bad", [
    {"failure_rate": 1.0}, {"failure_rate": -0.1}, {"failure_mode": "explode"},
    {"failure_times": [0, 1]}, {"failure_times": [0.5, 1, 2, 3]}, {"drift_speed": 2.0},
    {"position_noise": -1.0}, {"field_of_view": 0.0}, {"field_of_view": 7.0},
    {"min_speed": 1.0}, {"max_failures": 9}, {"unknown_key": 1},
])
def test_invalid_fault_options_raise_naming_parameter(bad):
    with pytest.raises(ValueError, match="faults"):
        swarm_marl.parallel_env("aggregation", n_agents=4, faults=bad)


# ------------------------------------------------------------------- the fault layer


def test_scenario_without_faults_gets_the_no_op_layer():
    for faults in (None, {}, FaultModel()):
        sc = make_scenario("aggregation", n_agents=4, faults=faults)
        assert type(sc.faults) is NoFaults
        state, _, _ = sc.reset(np.random.default_rng(0), 2)
        assert FAULT_STATE_KEY not in state.extras
    layer = NoFaults()
    state = SwarmState(np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.array([[True, False, True]]),
                       np.zeros(1, np.int64))
    vel = np.ones((1, 3, 2))
    same, applied = layer.before_dynamics(state, vel, None)
    assert same is state
    np.testing.assert_array_equal(applied, [[[1, 1], [0, 0], [1, 1]]])  # not alive: no motion
    assert layer.after_dynamics(state, same, applied) is same
    assert layer.visibility(state) is None and layer.exact_sensing
    rel = np.ones((1, 3, 2, 2))
    assert layer.sensing(rel, np.ones((1, 3, 2), bool), None) is rel
    assert layer.initial_extras(1, 3, 2) == {}


def test_fault_state_is_one_typed_extras_entry():
    sc = make_scenario("aggregation", n_agents=5, faults={"field_of_view": 2.0})
    assert isinstance(sc.faults, FaultLayer)
    state, _, _ = sc.reset(np.random.default_rng(0), 3)
    # the fault layer's state is one entry beside the success counters every scenario keeps
    assert sorted(state.extras) == sorted([FAULT_STATE_KEY, SUCCESS_STREAK_KEY, SUCCESS_VIOLATED_KEY])
    assert state.extras[FAULT_STATE_KEY].shape == (3, 5, 2, 2)
    fs = FaultState.read(state.extras)
    np.testing.assert_array_equal(fs.heading, np.broadcast_to([1.0, 0.0], (3, 5, 2)))
    np.testing.assert_array_equal(fs.drift_vel, 0.0)
    assert FaultState.read({}) is None
    back = FaultState.read(fs.write({"goal": np.zeros(3)}))
    np.testing.assert_array_equal(back.heading, fs.heading)
    # copy / select / assign / concat carry it like any other entry
    sub = state.select([0, 2])
    np.testing.assert_array_equal(FaultState.read(sub.extras).heading, fs.heading[[0, 2]])
    both = concat_states([sub, state.select(slice(1, 2))])
    assert both.extras[FAULT_STATE_KEY].shape == (3, 5, 2, 2)


def test_heading_follows_the_last_motion_and_steers_the_field_of_view():
    # robot 0 at the origin, robot 1 at +x, robot 2 at +y; a cone of width π/2
    start = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    sc = make_scenario("aggregation", n_agents=3, connected_start=False,
                       faults={"field_of_view": math.pi / 2})
    rng = np.random.default_rng(0)
    state, graph, _ = sc.reset(rng, 1, {"initial_positions": start})
    assert graph.nb_idx[0, 0, 0] == 1 and graph.degree[0, 0] == 1  # heading e_1: sees robot 1
    act = np.zeros((1, 3, 2))
    act[0, 0] = [0.0, 1e-9]  # robot 0 turns to +y (barely moving)
    res = sc.step(state, act, rng)
    np.testing.assert_allclose(FaultState.read(res.state.extras).heading[0, 0], [0.0, 1.0])
    assert res.graph.nb_idx[0, 0, 0] == 2 and res.graph.degree[0, 0] == 1
    # a robot that does not move keeps its heading
    res2 = sc.step(res.state, np.zeros((1, 3, 2)), rng)
    np.testing.assert_array_equal(FaultState.read(res2.state.extras).heading,
                                  FaultState.read(res.state.extras).heading)
    assert isinstance(sc.faults.visibility(res2.state), FieldOfView)
    # the proximity graph stays the true one
    assert res2.graph.components[0] == 1


def test_drift_velocity_is_drawn_once_and_kept():
    sc = make_scenario("aggregation", n_agents=4, faults={
        "failure_times": [1, -1, -1, -1], "failure_mode": "drift", "drift_speed": 0.5})
    rng = np.random.default_rng(0)
    state, _, _ = sc.reset(rng, 2)
    drifts = []
    for _ in range(5):
        state = sc.step(state, np.zeros((2, 4, 2)), rng).state
        drifts.append(FaultState.read(state.extras).drift_vel)
    assert not np.any(drifts[0])  # nobody failed yet
    d = drifts[1]
    np.testing.assert_allclose(np.linalg.norm(d[:, 0], axis=-1), 0.5 * sc.params.max_speed)
    assert not np.any(d[:, 1:])
    for later in drifts[2:]:
        np.testing.assert_array_equal(later, d)
    np.testing.assert_array_equal(state.vel[:, 0], d[:, 0])  # a failed robot moves at its drift


def test_fault_state_survives_per_swarm_resets_and_auto_reset():
    env = BatchedSwarmEnv("aggregation", num_swarms=3, seed=1, n_agents=4, max_cycles=3,
                          faults={"field_of_view": 1.0, "failure_rate": 0.2,
                                  "failure_mode": "drift"})
    env.reset()
    assert env.state.extras[FAULT_STATE_KEY].shape == (3, 4, 2, 2)
    act = np.full((3, 4, 2), 0.5)
    for _ in range(7):  # two auto-resets
        env.step(act)
        fs = FaultState.read(env.state.extras)
        np.testing.assert_allclose(np.linalg.norm(fs.heading, axis=-1), 1.0)
    fs, alive = FaultState.read(env.state.extras), env.state.alive
    assert env.state.t.max() < 7  # reset on the way
    np.testing.assert_allclose(fs.heading[alive], np.broadcast_to([1.0, 1.0], (alive.sum(), 2))
                               / math.sqrt(2.0), rtol=1e-15)
    drift = fs.drift_vel[~alive]  # failed robots drift: their heading is their drift's direction
    np.testing.assert_allclose(fs.heading[~alive],
                               drift / np.linalg.norm(drift, axis=-1, keepdims=True), rtol=1e-12)
