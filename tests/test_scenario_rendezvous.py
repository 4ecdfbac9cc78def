"""The ``rendezvous`` scenario: PettingZoo contracts, the directed comm graph, message delivery."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test

import swarm_marl
from swarm_marl.core import comm
from swarm_marl.envs import rendezvous_v0
from swarm_marl.scenarios import make_scenario

pytestmark = [pytest.mark.filterwarnings("ignore:actions outside the action space"),
              pytest.mark.filterwarnings("ignore:reset\\(\\) ignores unknown options")]


def _sample_actions(env, rng):
    space = env.action_space(env.agents[0])
    lo, hi = space.low.astype(float), space.high.astype(float)
    return {a: rng.uniform(lo, hi).astype(np.float32) for a in env.agents}


# ------------------------------------------------------------------- PettingZoo checkers


def test_pettingzoo_parallel_api_and_seed():
    parallel_api_test(rendezvous_v0.parallel_env(n_agents=6), num_cycles=60)
    parallel_api_test(rendezvous_v0.parallel_env(n_agents=6, obs_mode="dict"), num_cycles=20)
    parallel_api_test(rendezvous_v0.parallel_env(n_agents=1), num_cycles=10)
    parallel_api_test(rendezvous_v0.parallel_env(n_agents=5, target="measurement",
                                                 link_model="path_loss", packet_loss=0.3,
                                                 comm_topology="position"), num_cycles=30)
    parallel_seed_test(lambda: rendezvous_v0.parallel_env(n_agents=6, packet_loss=0.2),
                       num_cycles=60)


def test_pettingzoo_aec_api_and_max_cycles():
    api_test(rendezvous_v0.env(n_agents=6), num_cycles=30)
    max_cycles_test(rendezvous_v0)
    par = rendezvous_v0.parallel_env(max_cycles=7)
    assert par.metadata["name"] == "rendezvous_v0" and par.max_cycles == 7
    assert "rendezvous" in swarm_marl.scenario_names()


# --------------------------------------------------------------------- spaces and layout


def test_action_and_observation_spaces():
    n, d = 6, 2
    env = swarm_marl.parallel_env("rendezvous", n_agents=n)
    p = env.params
    s = comm.consensus_message_size(n, d)
    assert p.message_size == s == 3 * n + 2 * d + 1
    act = env.action_space("agent_0")
    assert isinstance(act, spaces.Box) and act.dtype == np.float32 and act.shape == (d + s,)
    np.testing.assert_array_equal(act.low[:d], -1.0)
    np.testing.assert_array_equal(act.high[:d], 1.0)
    np.testing.assert_array_equal(act.high[d:], p.message_bound)
    np.testing.assert_array_equal(act.low[d:], -p.message_bound)
    box = env.observation_space("agent_0")
    assert np.isfinite(box.low).all() and np.isfinite(box.high).all()
    lay = env.observation_layout
    assert lay.shapes["messages"] == (n - 1, s)
    assert lay.shapes["robot_id"] == (n,) and lay.shapes["own_value"] == (d,)
    meas = swarm_marl.parallel_env("rendezvous", n_agents=n, target="measurement",
                                   measurement_dim=3, measurement_range=(-2.0, 5.0))
    sl = meas.scenario.action_slices()
    assert meas.params.message_size == 3 * n + 2 * 3 + 1
    lo, hi = meas.scenario.action_bounds()
    np.testing.assert_array_equal(lo[sl["estimate"]], -2.0)
    np.testing.assert_array_equal(hi[sl["estimate"]], 5.0)
    assert sl["message"].stop == meas.scenario.action_size


def test_observations_stay_in_space_and_finite_over_random_steps():
    rng = np.random.default_rng(0)
    for kw in ({}, {"comm_topology": "position", "packet_loss": 0.3},
               {"target": "measurement", "link_model": "path_loss"}):
        env = swarm_marl.parallel_env("rendezvous", n_agents=6, max_cycles=40, **kw)
        obs, _ = env.reset(seed=1)
        box = env.observation_space("agent_0")
        while env.agents:
            for o in obs.values():
                assert o.dtype == np.float32 and box.contains(o)
            obs, rewards, *_ , infos = env.step(_sample_actions(env, rng))
            assert np.isfinite(list(rewards.values())).all()


def test_reset_observation_fields():
    env = swarm_marl.parallel_env("rendezvous", n_agents=6)
    obs, _ = env.reset(seed=3)
    st = env.swarm_state
    lay = env.observation_layout
    for i, a in enumerate(env.agents):
        f = lay.unflatten(obs[a])
        np.testing.assert_array_equal(f["robot_id"], np.eye(6)[i])
        # sampled starts are float32-representable: the observation carries x_i^0 exactly
        np.testing.assert_array_equal(f["own_value"].astype(float), st.pos[0, i])
        np.testing.assert_array_equal(f["position"].astype(float), st.pos[0, i])
        assert f["round"][0] == 0 and not f["message_mask"].any() and not f["messages"].any()
    np.testing.assert_allclose(st.extras["target"][0], st.pos[0].mean(axis=0), rtol=0, atol=1e-15)
    env.step({a: np.zeros(env.scenario.action_size, np.float32) for a in env.agents})
    obs, *_ = env.step({a: np.zeros(env.scenario.action_size, np.float32) for a in env.agents})
    assert lay.unflatten(obs["agent_0"])["round"][0] == 2


# ------------------------------------------------------------------- the comm digraph


def test_range_adjacency_convention_against_double_loop():
    sc = make_scenario("rendezvous", n_agents=12)
    st = sc.initial_state(np.random.default_rng(4), 3)
    pos, ranges, wts = st.pos, st.extras["ranges"], st.extras["link_weights"]
    adj = st.extras["adjacency"]
    for b in range(3):
        for i in range(12):
            for j in range(12):
                hears = i != j and np.linalg.norm(pos[b, i] - pos[b, j]) <= ranges[b, j]
                assert adj[b, i, j] == (wts[b, i, j] if hears else 0.0)
    assert comm.is_strongly_connected(adj).all() and st.extras["strongly_connected"].all()
    # heterogeneous ranges give one-way links
    assert np.any((adj > 0) != (np.swapaxes(adj, 1, 2) > 0))
    # weights are float32-representable and inside weight_range
    w = adj[adj > 0]
    np.testing.assert_array_equal(w, w.astype(np.float32).astype(float))
    assert w.min() >= 0.1 and w.max() <= 1.0


def test_path_loss_without_shadowing_is_the_range_graph_and_shadowing_breaks_symmetry():
    kw = dict(n_agents=10, require_strongly_connected=False)
    a = make_scenario("rendezvous", link_model="path_loss", shadowing_std_db=0.0, **kw)
    st = a.initial_state(np.random.default_rng(5), 2)
    links = {k: st.extras[k] for k in ("ranges", "link_weights", "shadowing")}
    b = make_scenario("rendezvous", **kw)
    np.testing.assert_array_equal(st.extras["adjacency"], b.comm_adjacency(st.pos, links))
    c = make_scenario("rendezvous", link_model="path_loss", transmission_ranges=[3.0] * 10, **kw)
    st = c.initial_state(np.random.default_rng(6), 4)
    hears = st.extras["adjacency"] > 0
    assert np.any(hears != np.swapaxes(hears, 1, 2))  # equal ranges, asymmetric by shadowing


def test_fixed_topology_is_frozen_and_position_topology_follows_positions():
    rng = np.random.default_rng(8)
    for topo in ("fixed", "position"):
        env = swarm_marl.parallel_env("rendezvous", n_agents=8, comm_topology=topo,
                                      require_strongly_connected=False)
        env.reset(seed=8)
        start = env.swarm_state.extras["adjacency"].copy()
        for _ in range(30):
            env.step(_sample_actions(env, rng))
        st = env.swarm_state
        links = {k: st.extras[k] for k in ("ranges", "link_weights", "shadowing")}
        now = env.scenario.comm_adjacency(st.pos, links)
        if topo == "fixed":
            np.testing.assert_array_equal(st.extras["adjacency"], start)
        else:
            np.testing.assert_array_equal(st.extras["adjacency"], now)
            assert not np.array_equal(now, start)


def test_given_adjacency_and_non_sc_start():
    A = comm.ring_with_chords(6, np.random.default_rng(9))
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=6, adjacency=A)
    env.reset(seed=0)
    np.testing.assert_allclose(env.swarm_state.extras["adjacency"][0], A, rtol=1e-7)
    B = A.copy()
    B[0] = 0.0  # robot 0 hears nobody
    with pytest.raises(ValueError, match="adjacency"):
        swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=6, adjacency=B)
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=6, adjacency=B,
                                  require_strongly_connected=False)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(env.scenario.action_size, np.float32)
                                  for a in env.agents})
    assert infos["agent_0"]["metrics"]["strongly_connected"] == 0


# ------------------------------------------------------------------- message delivery


def test_messages_are_delivered_to_out_neighbours_only_heaviest_first():
    n = 7
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, max_in_neighbors=3)
    env.reset(seed=10)
    rng = np.random.default_rng(10)
    acts = _sample_actions(env, rng)
    obs, *_ = env.step(acts)
    st = env.swarm_state
    adj = st.extras["adjacency"][0]
    msg_sl = env.scenario.action_slices()["message"]
    lay = env.observation_layout
    for i in range(n):
        f = lay.unflatten(obs[f"agent_{i}"])
        senders = [j for j in np.argsort(-adj[i], kind="stable") if adj[i, j] > 0][:3]
        k = len(senders)
        np.testing.assert_array_equal(f["message_mask"], [1.0] * k + [0.0] * (3 - k))
        np.testing.assert_array_equal(f["message_weights"][:k], adj[i, senders].astype(np.float32))
        for slot, j in enumerate(senders):
            np.testing.assert_array_equal(f["messages"][slot], acts[f"agent_{j}"][msg_sl])
        assert not f["messages"][k:].any() and not f["message_weights"][k:].any()


def test_packet_loss_drops_links_at_the_configured_rate():
    rate = 0.3
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=20, packet_loss=rate,
                                  max_cycles=200)
    env.reset(seed=11)
    zero = {a: np.zeros(env.scenario.action_size, np.float32) for a in env.agents}
    sent = kept = 0
    while env.agents:
        *_, infos = env.step(zero)
        m = infos["agent_0"]["metrics"]
        sent += m["comm_links"]
        kept += m["delivered_links"]
    assert sent > 10_000
    assert abs(kept / sent - (1 - rate)) < 0.02
    for p, expect in ((0.0, 1.0), (1.0, 0.0)):
        env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=8, packet_loss=p)
        env.reset(seed=12)
        *_, infos = env.step({a: np.zeros(env.scenario.action_size, np.float32)
                              for a in env.agents})
        m = infos["agent_0"]["metrics"]
        assert m["delivered_links"] == expect * m["comm_links"]


def test_link_uniforms_are_uniform_and_batched_equals_per_swarm():
    u = comm.link_uniforms(np.array([1, 2, 3], np.uint64), np.array([0, 5, 9]), 30)
    assert u.shape == (3, 30, 30) and u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.02
    one = comm.link_uniforms(np.array([2], np.uint64), np.array([5]), 30)[0]
    np.testing.assert_array_equal(u[1], one)
    sc = make_scenario("rendezvous", n_agents=8, packet_loss=0.4, comm_topology="position")
    rng = np.random.default_rng(13)
    state = sc.initial_state(rng, 3)
    lo, hi = sc.action_bounds()
    for _ in range(5):
        actions = rng.uniform(lo, hi, (3, 8, sc.action_size))
        res = sc.step(state, actions)
        for b in range(3):
            one = sc.step(state.select(slice(b, b + 1)), actions[b:b + 1])
            for k, v in one.obs.items():
                np.testing.assert_array_equal(v[0], res.obs[k][b], err_msg=k)
            np.testing.assert_array_equal(one.reward[0], res.reward[b])
        state = res.state


# ------------------------------------------------------------------- rewards and metrics


def test_metrics_and_rewards_measure_distance_to_the_true_average():
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=6, max_cycles=50)
    env.reset(seed=14)
    x0 = env.swarm_state.pos[0].copy()
    target = x0.mean(axis=0)
    rng = np.random.default_rng(14)
    _, rewards, _, _, infos = env.step(_sample_actions(env, rng))
    pos = env.positions
    err = np.linalg.norm(pos - target, axis=1)
    m = infos["agent_0"]["metrics"]
    assert m["consensus_error"] == pytest.approx(err.max(), rel=1e-12)
    assert m["disagreement"] == pytest.approx(
        np.linalg.norm(pos - pos.mean(0), axis=1).max(), rel=1e-12)
    assert m["strongly_connected"] == 1
    scale = env.params.spread * np.sqrt(2)
    w = env.params.reward_weights
    for i, a in enumerate(env.possible_agents):
        t = infos[a]["reward_terms"]
        assert t["distance_to_target"] == pytest.approx(-err[i] / scale, rel=1e-12)
        assert rewards[a] == pytest.approx(sum(w[k] * v for k, v in t.items()), rel=1e-12)
    # measurement target: the reported estimate is what is scored
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=4, target="measurement",
                                  measurements=[1.0, 2.0, 3.0, 6.0])
    env.reset(seed=0)
    act = {a: np.zeros(env.scenario.action_size, np.float32) for a in env.agents}
    est = env.scenario.action_slices()["estimate"]
    for a in act:
        act[a][est] = 3.0
    *_, infos = env.step(act)
    assert infos["agent_0"]["metrics"]["consensus_error"] == 0.0


def test_render_overlay_draws_directed_links():
    env = swarm_marl.parallel_env("rendezvous", n_agents=6, render_mode="rgb_array")
    env.reset(seed=15)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[-1] == 3 and frame.std() > 0
    env.close()


# ------------------------------------------------------------------- validation


@pytest.mark.parametrize("kwargs, name", [
    ({"transmission_range": (0.0, 2.0)}, "transmission_range"),
    ({"transmission_range": (3.0, 2.0)}, "transmission_range"),
    ({"transmission_ranges": [1.0, 2.0, 0.0, 1.0]}, "transmission_ranges"),
    ({"transmission_ranges": [1.0, 2.0]}, "transmission_ranges"),
    ({"packet_loss": 1.5}, "packet_loss"),
    ({"packet_loss": -0.1}, "packet_loss"),
    ({"message_size": 0}, "message_size"),
    ({"message_bound": 0.0}, "message_bound"),
    ({"message_bound": float("inf")}, "message_bound"),
    ({"max_in_neighbors": 4}, "max_in_neighbors"),
    ({"target": "velocity"}, "target"),
    ({"comm_topology": "dynamic"}, "comm_topology"),
    ({"link_model": "disc"}, "link_model"),
    ({"weight_range": (-1.0, 1.0)}, "weight_range"),
    ({"shadowing_std_db": -1.0}, "shadowing_std_db"),
    ({"measurement_range": (1.0, 1.0)}, "measurement_range"),
    ({"measurements": [1.0, 2.0, 3.0, 99.0], "target": "measurement"}, "measurements"),
    ({"adjacency": np.ones((4, 4))}, "adjacency"),
    ({"adjacency": np.ones((4, 4)) - np.eye(4), "comm_topology": "position"}, "adjacency"),
    ({"position_bound": 0.5}, "position_bound"),
    ({"require_strongly_connected": 1}, "require_strongly_connected"),
])
def test_invalid_params_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        swarm_marl.parallel_env("rendezvous", n_agents=4, **kwargs)


def test_unreachable_strongly_connected_start_raises():
    start = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    env = swarm_marl.parallel_env("rendezvous", n_agents=3, transmission_ranges=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="strongly connected"):
        env.reset(seed=0, options={"initial_positions": start})
    env = swarm_marl.parallel_env("rendezvous", n_agents=30, transmission_range=(0.1, 0.2),
                                  max_init_tries=3)
    with pytest.raises(ValueError, match="max_init_tries"):
        env.reset(seed=0)


# ------------------------------------------------------------------- derived defaults


def test_transmission_range_follows_the_visibility_radius():
    """Issue: with r = 8 the fixed default ranges (2, 4) could not sample a strongly connected
    start (the spread grows with r). ``transmission_range=None`` is (2r/3, 4r/3) now."""
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, visibility_radius=8.0)
    p = env.params
    assert p.transmission_range == pytest.approx((16 / 3, 32 / 3))
    assert p.is_derived("transmission_range")
    env.reset(seed=0)
    assert env.swarm_state.extras["strongly_connected"].all()
    ranges = env.swarm_state.extras["ranges"]
    assert ranges.min() >= 16 / 3 and ranges.max() <= 32 / 3
    _, _, _, _, infos = env.step(_sample_actions(env, np.random.default_rng(0)))
    assert infos["agent_0"]["metrics"]["strongly_connected"] == 1
    # the numbers at the default r = 3 are unchanged
    default = make_scenario("rendezvous").params
    assert default.transmission_range == (2.0, 4.0) and default.position_bound == 1e3
    # a scaled start: the same draws at r = 3 and r = 8, positions and ranges times 8/3
    a = make_scenario("rendezvous", n_agents=12).initial_state(np.random.default_rng(3), 2)
    b = make_scenario("rendezvous", n_agents=12,
                      visibility_radius=8.0).initial_state(np.random.default_rng(3), 2)
    np.testing.assert_allclose(b.extras["ranges"], a.extras["ranges"] * 8 / 3, rtol=1e-12)
    np.testing.assert_array_equal(a.extras["adjacency"] > 0, b.extras["adjacency"] > 0)


@pytest.mark.parametrize("r", [0.3, 1.0, 10.0])
@pytest.mark.parametrize("n", [1, 2, 60])
def test_derived_defaults_sample_a_start_at_any_radius(r, n):
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, visibility_radius=r,
                                  compute_lambda2=False)
    env.reset(seed=0)
    assert env.swarm_state.extras["strongly_connected"].all()
    env.step(_sample_actions(env, np.random.default_rng(1)))


def test_replace_rederives_only_derived_defaults_and_explicit_values_are_refused_by_name():
    p = make_scenario("rendezvous").params
    q = p.replace(visibility_radius=6.0)
    assert q.transmission_range == (4.0, 8.0) and q.is_derived("transmission_range")
    explicit = make_scenario("rendezvous", transmission_range=(1.0, 2.0)).params
    assert explicit.replace(visibility_radius=6.0).transmission_range == (1.0, 2.0)
    assert p.replace(visibility_radius=6.0, transmission_range=(1.0, 1.5)).transmission_range \
        == (1.0, 1.5)
    big = make_scenario("rendezvous", n_agents=10, visibility_radius=500.0).params
    assert big.position_bound == pytest.approx(100 * big.spread) and big.position_bound > 1e3
    assert p.replace(visibility_radius=500.0).position_bound == big.position_bound
    with pytest.raises(ValueError, match="position_bound"):  # given explicitly: checked
        make_scenario("rendezvous", visibility_radius=500.0, position_bound=400.0)
    # an explicit transmission_range that cannot connect the start: named, not "derived"
    env = swarm_marl.parallel_env("rendezvous", visibility_radius=8.0,
                                  transmission_range=(2.0, 4.0), max_init_tries=5)
    with pytest.raises(ValueError, match=r"transmission_range=\(2, 4\), init_spread") as err:
        env.reset(seed=0)
    assert "transmission_range=(2, 4) (derived" not in str(err.value)


def test_scenario_step_accepts_full_or_motion_only_actions():
    sc = make_scenario("rendezvous", n_agents=3)
    state = sc.initial_state(np.random.default_rng(0), 1)
    full = sc.step(state, np.ones((1, 3, sc.action_size)))
    assert full.metrics["delivered_links"][0] == full.metrics["comm_links"][0] > 0
    silent = sc.step(state, np.ones((1, 3, 2)))  # motion only: a silent round
    np.testing.assert_array_equal(silent.state.pos, full.state.pos)
    assert silent.metrics["delivered_links"][0] == 0 and not silent.obs["messages"].any()
    with pytest.raises(ValueError, match="components"):
        sc.step(state, np.zeros((1, 3, 3)))
