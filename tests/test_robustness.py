"""Robustness: communication delay, property tests over random configurations, a long run.

* ``rendezvous``'s ``message_delay``: exact delivery D rounds later, identity at D = 0,
  validation, combination with packet loss, and what it does to ``consensus_rendezvous``.
* Property tests (hypothesis) over every registered scenario with random sizes, dimensions,
  saturation models, interaction families, fault options, coincident robots, robots on and
  inside obstacles, and action sequences with huge, tiny and zero actions: no NaN/inf
  anywhere, observations inside their declared spaces, the agent list consistent.
* A long run of the batched ``Scenario.step``: no NaN/inf, observations inside the layout
  bounds at every step.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm_marl
from baselines.rendezvous import ConsensusRendezvous
from swarm_marl.scenarios import make_scenario

pytestmark = [pytest.mark.filterwarnings("ignore:actions outside the action space"),
              pytest.mark.filterwarnings("ignore:reset\\(\\) ignores unknown options")]


# ================================================================ communication delay


def _round_messages(scenario, batch, rounds, rng, *, tag_sender=False):
    """Step ``scenario`` ``rounds`` times; robot j broadcasts ``[k + 1, j + 1, ...]`` at
    round k. Returns the per-round observation fields and the states (after each step)."""
    p = scenario.params
    state, _, _ = scenario.reset(rng, batch)
    sl = scenario.action_slices()["message"]
    fields, states = [], []
    for k in range(rounds):
        a = np.zeros((batch, p.n_agents, scenario.action_size))
        a[..., sl.start] = k + 1.0
        if tag_sender:
            a[..., sl.start + 1] = np.arange(1, p.n_agents + 1)
        res = scenario.step(state, a, rng)
        state = res.state
        fields.append(scenario.layout.unflatten(scenario.layout.flatten(res.obs)))
        states.append(state)
    return fields, states


@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_delay_delivers_the_message_of_exactly_d_rounds_earlier(delay):
    """The observation of round t holds the messages broadcast at round t - 1 - D (none before)."""
    n, batch, rounds = 5, 3, 14
    sc = make_scenario("rendezvous", n_agents=n, message_delay=delay, max_cycles=50)
    fields, states = _round_messages(sc, batch, rounds, np.random.default_rng(1), tag_sender=True)
    adj = states[0].extras["adjacency"]
    k_in = sc.params.max_in_neighbors
    for k, f in enumerate(fields):
        t = k + 1  # round of this observation
        mask = f["message_mask"] > 0
        msgs = f["messages"]
        sent = t - 1 - delay  # round whose broadcasts arrive now
        if sent < 0:
            assert not mask.any() and not msgs.any(), t
            continue
        # every in-link delivers (no loss, nobody fails): as many messages as in-neighbours
        np.testing.assert_array_equal(mask.sum(-1), np.minimum((adj > 0).sum(-1), k_in))
        np.testing.assert_array_equal(msgs[..., 0][mask], sent + 1.0)
        np.testing.assert_array_equal(msgs[~mask], 0.0)
        # ... and each slot carries the message of the sender it claims (heaviest link first)
        senders = msgs[..., 1][mask].astype(int) - 1
        bi, ii, _ = np.nonzero(mask)
        np.testing.assert_array_equal(f["message_weights"][mask], adj[bi, ii, senders])
        w = np.where(mask, f["message_weights"], -1.0)
        assert np.all(np.diff(w, axis=-1)[mask[..., 1:]] <= 0)
        assert np.all(f["round"] == t)


def test_delay_zero_is_the_synchronous_channel_bit_for_bit():
    """``message_delay=0`` (explicit) gives the same trajectory, state and extras as the
    scenario without the parameter, with packet loss, failures and a position-dependent graph
    (no ring buffer is kept). (When ``message_delay`` was added this was also checked against
    the previous file: identical, numpy and compiled backends.)"""
    kw = dict(n_agents=7, target="measurement", packet_loss=0.3, comm_topology="position",
              faults={"failure_rate": 0.02, "failure_mode": "drift", "position_noise": 0.05},
              max_cycles=40)
    a_sc = make_scenario("rendezvous", **kw)
    b_sc = make_scenario("rendezvous", message_delay=0, **kw)
    assert a_sc.params == b_sc.params
    ra, rb = np.random.default_rng(3), np.random.default_rng(3)
    sa, _, oa = a_sc.reset(ra, 2)
    sb, _, ob = b_sc.reset(rb, 2)
    act_rng = np.random.default_rng(4)
    lo, hi = a_sc.action_bounds()
    for _ in range(30):
        a = act_rng.uniform(lo, hi, size=(2, 7, a_sc.action_size))
        resa, resb = a_sc.step(sa, a, ra), b_sc.step(sb, a, rb)
        sa, sb = resa.state, resb.state
        np.testing.assert_array_equal(a_sc.layout.flatten(resa.obs), b_sc.layout.flatten(resb.obs))
        np.testing.assert_array_equal(resa.reward, resb.reward)
        assert set(sa.extras) == set(sb.extras)
        for key in sa.extras:
            np.testing.assert_array_equal(sa.extras[key], sb.extras[key])
    assert "message_ring" not in sa.extras  # no buffer at D = 0


@pytest.mark.parametrize("delay", [1, 4])
def test_delayed_stream_is_the_synchronous_one_shifted_by_d(delay):
    """Without loss on a fixed graph, random messages observed at round t with delay D are
    those observed at round t - D without delay; motion and rewards do not depend on D."""
    n, batch, rounds = 6, 2, 12
    sync = make_scenario("rendezvous", n_agents=n, max_cycles=40)
    late = make_scenario("rendezvous", n_agents=n, max_cycles=40, message_delay=delay)
    ra, rb = np.random.default_rng(5), np.random.default_rng(5)
    sa, _, _ = sync.reset(ra, batch)
    sb, _, _ = late.reset(rb, batch)
    lo, hi = sync.action_bounds()
    act_rng = np.random.default_rng(6)
    seen_sync, seen_late = [], []
    for _ in range(rounds):
        a = act_rng.uniform(lo, hi, size=(batch, n, sync.action_size))
        x, y = sync.step(sa, a, ra), late.step(sb, a, rb)
        sa, sb = x.state, y.state
        np.testing.assert_array_equal(sa.pos, sb.pos)
        np.testing.assert_array_equal(x.reward, y.reward)
        seen_sync.append(np.asarray(x.obs["messages"]).copy())
        seen_late.append(np.asarray(y.obs["messages"]).copy())
    for k in range(rounds):
        if k < delay:
            assert not seen_late[k].any()
        else:
            np.testing.assert_array_equal(seen_late[k], seen_sync[k - delay])


@pytest.mark.parametrize("bad", [-1, 1.5, "2", True, None, 50, 10**9])
def test_invalid_delay_raises_naming_it(bad):
    with pytest.raises(ValueError, match="message_delay"):
        swarm_marl.parallel_env("rendezvous", n_agents=4, max_cycles=50, message_delay=bad)


def test_largest_valid_delay_delivers_only_at_the_last_round():
    sc = make_scenario("rendezvous", n_agents=3, max_cycles=6, message_delay=5)
    fields, _ = _round_messages(sc, 1, 6, np.random.default_rng(0))
    assert [bool((f["message_mask"] > 0).any()) for f in fields] == [False] * 5 + [True]


@pytest.mark.parametrize("delay", [1, 3])
def test_packet_loss_and_delay_combine(delay):
    """Loss is drawn at the delivery round: the delayed channel with loss delivers the message
    of round t - 1 - D over exactly the links the undelayed lossy channel keeps at round t."""
    n, batch, rounds, loss = 6, 4, 16, 0.4
    kw = dict(n_agents=n, packet_loss=loss, max_cycles=40)
    rng0 = np.random.default_rng(7)
    sync = make_scenario("rendezvous", **kw)
    late = make_scenario("rendezvous", message_delay=delay, **kw)
    f0, s0 = _round_messages(sync, batch, rounds, rng0)
    f1, s1 = _round_messages(late, batch, rounds, np.random.default_rng(7))
    np.testing.assert_array_equal(s0[0].extras["adjacency"], s1[0].extras["adjacency"])
    kept = dropped = 0
    for k in range(rounds):
        t = k + 1
        d0, d1 = s0[k].extras["delivered"], s1[k].extras["delivered"]
        if t - 1 - delay < 0:
            assert not d1.any()
            continue
        np.testing.assert_array_equal(d1, d0)  # same links survive the same draws
        m = f1[k]["message_mask"] > 0
        np.testing.assert_array_equal(m, f0[k]["message_mask"] > 0)
        np.testing.assert_array_equal(f1[k]["messages"][..., 0][m], t - delay)
        adj = s1[k].extras["adjacency"] > 0
        kept += int((d1 > 0).sum())
        dropped += int((adj & (d1 == 0)).sum())
    frac = dropped / (kept + dropped)
    assert abs(frac - loss) < 0.08, frac


def test_delay_skips_senders_dead_at_broadcast_and_still_delivers_in_silent_rounds():
    """A message in transit arrives even when its round is silent for everybody, and a robot
    that failed before broadcasting sends nothing (its earlier messages still arrive)."""
    n, delay = 5, 2
    sc = make_scenario("rendezvous", n_agents=n, message_delay=delay, max_cycles=30,
                       faults={"failure_times": [3, -1, -1, -1, -1]})
    rng = np.random.default_rng(2)
    state, _, _ = sc.reset(rng, 1)
    sl = sc.action_slices()["message"]
    got = []
    for k in range(9):
        if k == 4:  # a silent round: motion only, no broadcast
            a = np.zeros((1, n, sc.params.dim))
        else:
            a = np.zeros((1, n, sc.action_size))
            a[..., sl.start] = k + 1.0
            a[..., sl.start + 1] = np.arange(1, n + 1)
        res = sc.step(state, a, rng)
        state = res.state
        f = sc.layout.unflatten(sc.layout.flatten(res.obs))
        m = f["message_mask"][0] > 0
        got.append((sorted(set(f["messages"][0][..., 0][m].tolist())),
                    sorted(set(f["messages"][0][..., 1][m].astype(int).tolist()))))
    assert not state.alive[0, 0]
    failed_round = 3  # robot 0 fails in the step of round 3, before it broadcasts
    for k, (rounds, senders) in enumerate(got):
        sent = k - delay  # broadcast round delivered in the observation of round k + 1
        if sent < 0:
            assert rounds == [] and senders == []
        elif sent == 4:
            assert rounds == [] and senders == []  # the silent round arrives as silence
        else:
            assert rounds == [sent + 1.0], (k, rounds)
            assert (1 in senders) == (sent < failed_round), (k, senders)


# ----------------------------------------------------------- the baseline under delay


def _run_policy(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    infos = None
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
    policy.act(obs)
    return infos


@pytest.mark.parametrize("delay", [1, 2])
def test_consensus_rendezvous_under_delay(delay):
    """The documented behaviour (baselines/rendezvous.py, "Communication delay"), n = 6, seed 0:
    ignoring the delay misreads the verification; with the verification stretched the
    corrected estimates agree on a biased value; ``delay="hold"`` is exact again."""
    n, seed = 6, 0
    make = lambda cycles: swarm_marl.parallel_env(  # noqa: E731
        "rendezvous", n_agents=n, max_cycles=cycles, message_delay=delay, compute_lambda2=False,
        agent_infos=True)
    env = make(300)
    naive = ConsensusRendezvous(env)
    _run_policy(env, naive, seed)
    x0 = env.swarm_state.extras["initial_values"][0]
    mean = x0.mean(axis=0)
    assert naive.info["strongly_connected"] is False  # a false "not strongly connected"
    assert env.swarm_state.extras["strongly_connected"][0]
    stretched = ConsensusRendezvous(env, n_bound=(delay + 1) * (n - 1) + 1)
    _run_policy(env, stretched, seed)
    assert stretched.info["strongly_connected"] is True
    est = stretched.estimates
    assert np.ptp(est, axis=0).max() < 1e-6  # they agree ...
    err = np.linalg.norm(est - mean, axis=1).max()
    assert 0.05 < err < 1.0  # ... on the wrong point (0.19 m at D=1, 0.28 m at D=2)
    env = make(150 * (delay + 1))
    hold = ConsensusRendezvous(env, delay="hold")
    infos = _run_policy(env, hold, seed)
    assert hold.info["strongly_connected"] is True and hold.period == delay + 1
    np.testing.assert_allclose(hold.estimates, np.broadcast_to(mean, (n, 2)), rtol=0, atol=1e-9)
    assert infos["agent_0"]["metrics"]["consensus_error"] < 1e-6


def test_hold_is_the_default_algorithm_without_delay():
    env = swarm_marl.parallel_env("rendezvous", n_agents=5, max_cycles=60, compute_lambda2=False)
    a, b = ConsensusRendezvous(env), ConsensusRendezvous(env, delay="hold")
    _run_policy(env, a, 1)
    _run_policy(env, b, 1)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    with pytest.raises(ValueError, match="delay"):
        ConsensusRendezvous(env, delay="wait")


# ================================================================ property tests


def _assert_finite(value, where: str, *, allow_lonely_min_distance: bool = False) -> None:
    """No NaN/inf anywhere in ``value`` (numbers, arrays, dicts, lists), recursively.

    ``allow_lonely_min_distance`` exempts the one known case (see
    :func:`test_min_distance_is_finite_with_fewer_than_two_robots`): ``metrics["min_distance"]``
    is ``+inf`` while fewer than two robots are alive.
    """
    if isinstance(value, Mapping):
        for k, v in value.items():
            if (allow_lonely_min_distance and k == "min_distance" and value.get("alive", 2) < 2
                    and v == np.inf):
                continue
            _assert_finite(v, f"{where}[{k!r}]", allow_lonely_min_distance=allow_lonely_min_distance)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _assert_finite(v, f"{where}[{i}]")
    elif isinstance(value, (bool, np.bool_, str)) or value is None:
        return
    else:
        arr = np.asarray(value)
        if arr.dtype.kind in "fc":
            assert np.all(np.isfinite(arr)), f"non-finite value in {where}: {arr}"


def _out_of_space(env, agent, obs) -> str:
    """Why ``obs`` is not in the agent's observation space ('' if it is)."""
    space = env.observation_space(agent)
    if space.contains(obs):
        return ""
    if env.obs_mode != "flat":
        return f"{agent}: dict observation outside its space"
    lay = env.observation_layout
    parts = []
    for f in lay.fields:
        v = np.asarray(obs)[lay.slices[f.name]]
        if v.size and (v.min() < f.low or v.max() > f.high or not np.isfinite(v).all()):
            parts.append(f"{f.name} in [{v.min():.6g}, {v.max():.6g}] not in [{f.low:g}, {f.high:g}]")
    return f"{agent}: dtype {np.asarray(obs).dtype}; " + "; ".join(parts)


SPECIAL = np.array([1e6, -1e12, 1e-300, -1e-300, 0.0, 1.0, -1.0, 5e-324])


def _actions(env, rng, kind):
    """One joint action of the given kind for the live agents."""
    lo, hi = env.scenario.action_bounds()
    size = env.scenario.action_size
    out = {}
    for a in env.agents:
        if kind == "uniform":
            v = rng.uniform(lo, hi)
        elif kind == "special":
            v = rng.choice(SPECIAL, size=size)
        elif kind == "huge":
            v = np.full(size, 1e6) * rng.choice([1.0, -1e6], size=size)
        elif kind == "tiny":
            v = np.full(size, 1e-300) * rng.choice([1.0, -1.0, 0.0], size=size)
        else:
            v = np.zeros(size)
        out[a] = v
    return out


FAULTS = st.fixed_dictionaries({
    "failure_rate": st.sampled_from([0.0, 0.05, 0.3]),
    "failure_mode": st.sampled_from(["stop", "drift"]),
    "position_noise": st.sampled_from([0.0, 0.1, 2.0]),
    "range_noise_db": st.sampled_from([0.0, 3.0, 12.0]),
    "field_of_view": st.sampled_from([2 * math.pi, 1e-6, 1.0, math.pi]),
    "actuation_noise": st.sampled_from([0.0, 0.2, 3.0]),
    "min_speed": st.sampled_from([0.0, 0.3, 0.999]),
})

CONFIGS = st.fixed_dictionaries({
    "scenario": st.sampled_from(swarm_marl.scenario_names()),
    "n_agents": st.integers(1, 12),
    "dim": st.sampled_from([2, 3]),
    "saturation": st.sampled_from(["norm", "box", "smooth"]),
    "interaction": st.sampled_from(["exponential", "inverse_square"]),
    "faults": FAULTS,
    "use_faults": st.sampled_from([True, True, False]),
    "max_cycles": st.integers(1, 10),
    "obs_mode": st.sampled_from(["flat", "flat", "dict"]),
    "start": st.sampled_from(["random", "coincident", "all_coincident", "on_obstacle"]),
    "steps": st.integers(1, 12),
    "kinds": st.lists(st.sampled_from(["uniform", "special", "huge", "tiny", "zero"]),
                      min_size=12, max_size=12),
    "seed": st.integers(0, 2**16),
    "rendezvous": st.fixed_dictionaries({
        "message_delay": st.sampled_from([0, 1, 3]),
        "packet_loss": st.sampled_from([0.0, 0.5, 1.0]),
        "target": st.sampled_from(["positions", "measurement"]),
        "comm_topology": st.sampled_from(["fixed", "position"]),
        "link_model": st.sampled_from(["range", "path_loss"]),
    }),
})


def _make_env(cfg):
    kw = dict(n_agents=cfg["n_agents"], dim=cfg["dim"], saturation=cfg["saturation"],
              interaction=cfg["interaction"], faults=cfg["faults"] if cfg["use_faults"] else None,
              obs_mode=cfg["obs_mode"], max_cycles=cfg["max_cycles"],
              backend=cfg.get("backend", "auto"))
    if cfg["scenario"] == "rendezvous":
        kw.update(cfg["rendezvous"])
        kw["message_delay"] = min(kw["message_delay"], cfg["max_cycles"] - 1)
        if cfg["start"] != "random":  # a given start need not be strongly connected
            kw["require_strongly_connected"] = False
    try:
        return swarm_marl.parallel_env(cfg["scenario"], **kw)
    except ValueError as err:  # path_following is planar
        assert cfg["dim"] == 3 and "dim" in str(err), err
        kw["dim"] = 2
        return swarm_marl.parallel_env(cfg["scenario"], **kw)


def _start_positions(env, cfg, rng):
    """Initial positions for the ``start`` option (None: the scenario's own start)."""
    start = cfg["start"]
    if start == "random":
        return None
    env.reset(seed=cfg["seed"])
    pos = env.positions.copy()
    n, d = pos.shape
    if start == "all_coincident":
        return np.broadcast_to(pos[:1], pos.shape).copy()
    if start == "coincident" or env.scenario.name != "obstacles":
        src = rng.integers(0, n, size=n)
        dup = rng.random(n) < 0.5
        pos[dup] = pos[src[dup]]
        return pos
    # obstacles: a robot exactly on a disc boundary, one at a disc centre, one inside
    opts = {"initial_positions": pos}
    env.reset(seed=cfg["seed"], options=opts)
    obs_set = env.scenario.obstacles_for(env.swarm_state, 0)
    centers, radii = obs_set.disc_centers, obs_set.disc_radii
    cfg["_discs"] = (centers.copy(), radii.copy())  # the layout the next reset must rebuild
    if len(radii) == 0:
        return pos
    j = int(rng.integers(0, len(radii)))
    u = rng.normal(size=d)
    u /= np.linalg.norm(u)
    pos[0] = centers[j] + radii[j] * u
    if n > 1:
        pos[1] = centers[j]
    if n > 2:
        pos[2] = centers[j] + 0.5 * radii[j] * u
    if n > 3:
        pos[3] = pos[0]
    return pos


def _check_episode(cfg) -> None:
    env = _make_env(cfg)
    rng = np.random.default_rng(cfg["seed"])
    init = _start_positions(env, cfg, rng)
    options = None if init is None else {"initial_positions": init}
    obs, infos = env.reset(seed=cfg["seed"], options=options)
    if init is not None:
        np.testing.assert_array_equal(env.positions, init)
    if cfg["start"] == "on_obstacle" and env.scenario.name == "obstacles":
        layout = env.scenario.obstacles_for(env.swarm_state, 0)
        np.testing.assert_array_equal(layout.disc_centers, cfg["_discs"][0])
        np.testing.assert_array_equal(layout.disc_radii, cfg["_discs"][1])
    _check_obs(env, obs, env.agents)
    _assert_finite(env.state(), "state()")
    for k in range(cfg["steps"]):
        agents = list(env.agents)
        if not agents:
            break
        actions = _actions(env, rng, cfg["kinds"][k])
        obs, rew, term, trunc, infos = env.step(actions)
        for out in (obs, rew, term, trunc, infos):
            assert set(out) == set(agents)
        _check_obs(env, obs, agents)
        _assert_finite(rew, "rewards")
        assert all(isinstance(r, float) for r in rew.values())
        _assert_finite(infos, "infos", allow_lonely_min_distance=True)
        _assert_finite(env.state(), "state()")
        _assert_finite(env.positions, "positions")
        assert env.state_space.contains(env.state())
        assert env.agents == [a for a in agents if not (term[a] or trunc[a])]
        alive = env.swarm_state.alive[0]
        for a in agents:
            i = env.possible_agents.index(a)
            if not alive[i]:
                assert term[a], f"{a} failed but is not terminated"


def _check_obs(env, obs, agents) -> None:
    assert set(obs) == set(agents)
    for a, o in obs.items():
        _assert_finite(o, f"obs[{a!r}]")
        why = _out_of_space(env, a, o)
        assert not why, why


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(cfg=CONFIGS)
def test_random_configurations_stay_finite_and_inside_their_spaces(cfg):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "actions outside the action space")
        _check_episode(cfg)


@settings(max_examples=12, deadline=None, derandomize=True, database=None)
@given(cfg=CONFIGS)
def test_random_configurations_on_the_numpy_backend(cfg):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "actions outside the action space")
        _check_episode({**cfg, "backend": "numpy"})


@pytest.mark.parametrize("scenario", swarm_marl.scenario_names())
@pytest.mark.parametrize("saturation", ["norm", "box", "smooth"])
def test_every_scenario_with_every_special_action(scenario, saturation):
    """Deterministic sweep (not left to hypothesis): each special value on every component."""
    env = swarm_marl.parallel_env(scenario, n_agents=4, saturation=saturation, max_cycles=20)
    obs, _ = env.reset(seed=0)
    size = env.scenario.action_size
    for value in SPECIAL:
        obs, rew, term, trunc, infos = env.step({a: np.full(size, value) for a in env.agents})
        _check_obs(env, obs, env.agents)
        _assert_finite(rew, "rewards")
        _assert_finite(infos, "infos")
        _assert_finite(env.state(), "state()")


def test_robots_on_and_inside_every_obstacle_kind():
    """A robot exactly on a disc boundary, at its centre, inside it; on a wall's axis, end
    points and surface; on a box corner, face and centre: finite, in-space observations."""
    for d in (2, 3):
        e = np.eye(d)
        lay = {"disc_centers": -e[:1], "disc_radii": np.array([0.5]),
               "wall_starts": e[:1], "wall_ends": e[:1] + 2 * e[1:2],
               "wall_half_widths": np.array([0.1]),
               "box_lows": np.full((1, d), 3.0), "box_highs": np.full((1, d), 4.0)}
        c, r = lay["disc_centers"][0], lay["disc_radii"][0]
        u = np.ones(d) / math.sqrt(d)
        ws, we = lay["wall_starts"][0], lay["wall_ends"][0]
        pos = np.array([c + r * u, c, c + 0.5 * r * u, ws, we, (ws + we) / 2,
                        (ws + we) / 2 + 0.1 * e[0], lay["box_lows"][0], np.full(d, 3.5),
                        np.r_[3.0, np.full(d - 1, 3.5)]])
        for saturation in ("norm", "box", "smooth"):
            env = swarm_marl.parallel_env("obstacles", n_agents=len(pos), dim=d, obstacles=lay,
                                          saturation=saturation)
            obs, _ = env.reset(seed=0, options={"initial_positions": pos})
            np.testing.assert_array_equal(env.positions, pos)
            _check_obs(env, obs, env.agents)
            sd = env.scenario._sensed(env.swarm_state, None)[2][0]
            np.testing.assert_allclose(sd[[0, 1, 2]], [0.0, -r, -0.5 * r], atol=1e-12)
            np.testing.assert_allclose(sd[[3, 4, 5, 6, 7, 8]], [-0.1, -0.1, -0.1, 0.0, 0.0, -0.5],
                                       atol=1e-12)
            rng = np.random.default_rng(1)
            for kind in ("zero", "tiny", "special", "huge", "uniform"):
                agents = list(env.agents)
                obs, rew, _, _, infos = env.step(_actions(env, rng, kind))
                _check_obs(env, obs, agents)
                _assert_finite(rew, "rewards")
                _assert_finite(infos, "infos")


# ------------------------------------------------ bad input that would give NaN/inf


@pytest.mark.parametrize("kw, name", [
    (dict(target="measurement", measurement_range=(-1e300, 1e300)), "measurement_range"),
    (dict(target="measurement", measurement_range=(0.0, 1e39)), "measurement_range"),
    (dict(weight_range=(1.0, 1e300)), "weight_range"),
    (dict(weight_range=(1e-300, 1e-300)), "weight_range"),
    (dict(init_spread=1e-300), "init_spread"),
    (dict(visibility_radius=1e-300), "visibility_radius"),
])
def test_rendezvous_refuses_ranges_that_overflow_float32(kw, name):
    """Before: inf in ``own_value`` / the observation bounds, weights rounded to 0 or inf, or
    a zero distance normalisation (-inf rewards)."""
    with pytest.raises(ValueError, match=name):
        swarm_marl.parallel_env("rendezvous", **kw)


def _step_finite(scenario, steps=5, **kw):
    """Build, reset and step ``scenario``; assert finite spaces, observations and infos."""
    env = swarm_marl.parallel_env(scenario, **kw)
    box = env.observation_space(env.possible_agents[0])
    assert np.isfinite(box.low).all() and np.isfinite(box.high).all()
    obs, _ = env.reset(seed=0)
    _check_obs(env, obs, env.agents)
    rng = np.random.default_rng(0)
    for k in range(steps):
        agents = list(env.agents)
        obs, rew, _, _, infos = env.step(_actions(env, rng, ("uniform", "huge", "zero")[k % 3]))
        _check_obs(env, obs, agents)
        _assert_finite(rew, "rewards")
        _assert_finite(infos, "infos")


def _refused_or_finite(param, scenario="aggregation", steps=5, **kw):
    """Either an early ValueError naming ``param``, or finite spaces, observations and infos."""
    try:
        swarm_marl.parallel_env(scenario, **kw)
    except ValueError as err:
        assert param in str(err), err
        return
    _step_finite(scenario, steps, **kw)


def test_min_distance_is_finite_with_fewer_than_two_robots():
    _step_finite("aggregation", n_agents=1)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("kw", [dict(max_speed=1e39), dict(visibility_radius=1e39)])
def test_huge_speed_or_radius_refused_or_finite(kw):
    _refused_or_finite(next(iter(kw)), **kw)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("speed", [1e-300, 1e-200])
def test_extreme_max_speed_refused_or_finite(speed):
    _refused_or_finite("max_speed", max_speed=speed)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("scenario", ["aggregation", "obstacles", "rendezvous"])
def test_huge_dt_refused_or_finite(scenario):
    _refused_or_finite("dt", scenario, dt=1e300)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("faults", [{"range_noise_db": 3000.0},
                                    {"range_noise_db": 10.0, "path_loss_exponent": 1e-6}])
def test_extreme_range_noise_refused_or_finite(faults):
    _refused_or_finite("faults.", faults=faults, steps=20)


def test_default_spread_is_positive_for_a_tiny_radius():
    from swarm_marl.scenarios.base import SCALE_MIN, ScenarioParams

    assert ScenarioParams(visibility_radius=SCALE_MIN).spread > 0
    with pytest.raises(ValueError, match="visibility_radius"):
        ScenarioParams(visibility_radius=1e-200)


# ================================================================ long run


def _long_run(steps: int, check_every: int = 1) -> None:
    """``steps`` batched steps of two aggregation scenarios (both interaction families)."""
    batch, n = 4, 5
    rng = np.random.default_rng(2024)
    for family, saturation in (("exponential", "norm"), ("inverse_square", "smooth")):
        sc = make_scenario("aggregation", n_agents=n, interaction=family, saturation=saturation,
                           init_spread=1.0)
        lay = sc.layout
        low, high = lay.low.astype(np.float32), lay.high.astype(np.float32)
        state, _, _ = sc.reset(rng, batch)
        block = 1000
        for start in range(0, steps, block):
            m = min(block, steps - start)
            acts = rng.uniform(-1.0, 1.0, size=(m, batch, n, sc.action_size))
            # bursts of huge, tiny and zero actions
            for value in (1e6, -1e12, 1e-300, 0.0):
                at = int(rng.integers(0, max(m - 20, 1)))
                acts[at:at + 20] = value * rng.choice([1.0, -1.0], size=(min(20, m - at), batch, n, 1))
            for k in range(m):
                res = sc.step(state, acts[k], rng)
                state = res.state
                if k % check_every:
                    continue
                flat = lay.flatten(res.obs)
                assert flat.dtype == np.float32 and np.isfinite(flat).all(), start + k
                bad = (flat < low) | (flat > high)
                assert not bad.any(), (start + k, [f.name for f in lay.fields
                                                   if bad[..., lay.slices[f.name]].any()])
                assert np.isfinite(res.reward).all(), start + k
                assert np.isfinite(state.pos).all() and np.isfinite(state.vel).all(), start + k
                for key, v in res.metrics.items():
                    assert np.isfinite(v).all(), (start + k, key)


def test_long_run_10k_steps():
    _long_run(10_000)


@pytest.mark.slow
def test_long_run_100k_steps():
    _long_run(100_000)
