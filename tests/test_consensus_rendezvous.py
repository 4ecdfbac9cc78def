"""The ``consensus_rendezvous`` baseline: the Chapter 5 estimators through the message channel."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_marl
from baselines.consensus import DigraphConsensus, average_consensus
from baselines.rendezvous import NAME, ConsensusRendezvous
from swarm_marl.core import comm
from swarm_marl.core.graphs import laplacian

pytestmark = pytest.mark.filterwarnings("ignore:reset\\(\\) ignores unknown options")


def _run(env, policy, seed=0, options=None, each=None):
    """Drive ``env`` with ``policy`` to truncation; ``each(k, policy, env)`` after each act."""
    obs, _ = env.reset(seed=seed, options=options)
    infos = None
    while env.agents:
        actions = policy.act(obs)
        if each is not None:
            each(policy.info["round"], policy, env)
        for a in actions.values():
            assert np.isfinite(a).all()
        obs, _, _, _, infos = env.step(actions)
    policy.act(obs)
    return infos


def _perron_vector_local(A, fraction):
    """gamma of P = I - diag(eps) L with the node-local eps_i = fraction / d_i (docs/theory.md §5.1.1)."""
    d = A.sum(axis=1)
    P = np.eye(len(A)) - (fraction / d)[:, None] * laplacian(A)
    return comm.left_perron_vector(P, kind="perron")


# --------------------------------------------------------------------- exact rendezvous


@pytest.mark.parametrize("n, seed, cycles", [(6, 0, 150), (20, 1, 420)])
def test_reaches_the_true_average_where_plain_consensus_does_not(n, seed, cycles):
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=n, max_cycles=cycles,
                                  compute_lambda2=False)
    policy = ConsensusRendezvous(env)
    infos = _run(env, policy, seed=seed)
    x0 = env.swarm_state.extras["initial_values"][0]
    mean = x0.mean(axis=0)
    assert policy.info["strongly_connected"] is True and not policy.info["message_overflow"]
    np.testing.assert_allclose(policy.estimates, np.broadcast_to(mean, (n, 2)), rtol=0, atol=1e-9)
    assert infos["agent_0"]["metrics"]["consensus_error"] < 1e-6  # the robots met there
    assert np.linalg.norm(env.positions - mean, axis=1).max() < 1e-6
    # plain consensus on the same graph meets at gamma^T x0 instead (theory §5.1.1)
    A = env.swarm_state.extras["adjacency"][0]
    plain = ConsensusRendezvous(env, method="plain")
    _run(env, plain, seed=seed)
    gamma = _perron_vector_local(A, plain.epsilon_fraction)
    np.testing.assert_allclose(plain.estimates, np.broadcast_to(gamma @ x0, (n, 2)), atol=1e-6)
    assert np.linalg.norm(gamma @ x0 - mean) > 1e-2


def test_exact_on_the_s6_ring_with_chords_digraph():
    n = 20
    A = comm.ring_with_chords(n, np.random.default_rng(20))
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, adjacency=A, max_cycles=400,
                                  compute_lambda2=False)
    policy = ConsensusRendezvous(env)
    _run(env, policy, seed=3)
    mean = env.swarm_state.extras["initial_values"][0].mean(axis=0)
    np.testing.assert_allclose(policy.estimates, np.broadcast_to(mean, (n, 2)), rtol=0, atol=1e-9)
    gamma = comm.left_perron_vector(env.swarm_state.extras["adjacency"][0])
    assert gamma.max() / gamma.min() > 2  # far from balanced: the correction matters


def test_measurement_target():
    n = 8
    env = swarm_marl.parallel_env("rendezvous", agent_infos=True, n_agents=n, target="measurement",
                                  measurement_dim=3, max_cycles=300, compute_lambda2=False)
    policy = ConsensusRendezvous(env)
    infos = _run(env, policy, seed=4)
    vals = env.swarm_state.extras["initial_values"][0]
    np.testing.assert_allclose(policy.estimates, np.broadcast_to(vals.mean(0), (n, 3)), atol=1e-9)
    assert infos["agent_0"]["metrics"]["consensus_error"] < 1e-6
    np.testing.assert_array_equal(env.velocities, 0.0)  # nobody needs to move


# --------------------------------------------------------------------- vs the matrix form


def test_round_by_round_equal_to_the_matrix_form():
    n = 12
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, max_cycles=120,
                                  compute_lambda2=False)
    env.reset(seed=5)
    A = env.swarm_state.extras["adjacency"][0]
    x0 = env.swarm_state.extras["initial_values"][0]
    eps = 0.5 / A.sum(axis=1).max()
    ref = DigraphConsensus("corrected", eps).init(x0)
    policy = ConsensusRendezvous(env, epsilon=eps)
    seen = []

    def check(k, pol, _env):
        while ref.round < k:
            ref.step(A)
        np.testing.assert_allclose(pol.estimates, ref.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pol.z[0], ref.z, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(pol.sigma[0], ref.sigma)
        np.testing.assert_array_equal(pol.flag[0], ref.flag)
        seen.append(k)

    _run(env, policy, seed=5, each=check)
    assert seen == list(range(120))
    ref.step(A)
    np.testing.assert_allclose(policy.estimates, average_consensus(A, x0, 120, epsilon=eps),
                               rtol=0, atol=1e-9)
    np.testing.assert_array_equal(policy.verdict, ref.verdict)


def test_node_local_epsilon_against_a_matrix_reference():
    n, frac = 10, 0.5
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, max_cycles=60, compute_lambda2=False)
    env.reset(seed=6)
    A = env.swarm_state.extras["adjacency"][0]
    x0 = env.swarm_state.extras["initial_values"][0]
    P = np.eye(n) - (frac / A.sum(axis=1))[:, None] * laplacian(A)
    state = {"Z": np.eye(n), "w": np.full(n, 1 / n), "x": x0 / n, "k": 0}

    def check(k, pol, _env):
        while state["k"] < k:
            state["Z"] = P @ state["Z"]
            w = 1 / (n * np.diag(state["Z"]))
            state["x"] = P @ state["x"] + (w - state["w"])[:, None] * x0
            state["w"], state["k"] = w, state["k"] + 1
        np.testing.assert_allclose(pol.estimates, state["x"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(pol.gamma_hat, np.diag(state["Z"]), rtol=0, atol=1e-12)

    _run(env, ConsensusRendezvous(env, epsilon="local", epsilon_fraction=frac), seed=6, each=check)


# --------------------------------------------------------------------- verification


def _hears_nobody_start(n):
    """Robot 0 far from a tight cluster; it is heard (R_0 large) but hears nobody."""
    ang = np.linspace(0, 2 * np.pi, n - 1, endpoint=False)
    pos = np.vstack([[3.0, 0.0], 0.5 * np.stack([np.cos(ang), np.sin(ang)], axis=1)])
    ranges = [5.0] + [1.5] * (n - 1)
    return pos, ranges


@pytest.mark.filterwarnings("ignore:consensus_rendezvous. a consensus value")
@pytest.mark.parametrize("n", [6, 20])
def test_verdict_equals_strong_connectivity(n):
    pos, ranges = _hears_nobody_start(n)
    cases = [({}, None)]
    cases.append(({"transmission_ranges": ranges, "require_strongly_connected": False},
                  {"initial_positions": pos}))
    A = comm.ring_with_chords(n, np.random.default_rng(n))
    A[:, 0] = 0.0  # nobody hears robot 0
    cases.append(({"adjacency": A, "require_strongly_connected": False}, None))
    R = 2 * (n - 1)
    for kw, options in cases:
        env = swarm_marl.parallel_env("rendezvous", n_agents=n, max_cycles=R + 5,
                                      compute_lambda2=False, **kw)
        policy = ConsensusRendezvous(env)
        rounds = []

        def check(k, pol, _env, rounds=rounds):
            if k < R:
                assert pol.verdict is None and pol.info["strongly_connected"] is None
            else:
                rounds.append(k)

        _run(env, policy, options=options, each=check)
        truth = comm.is_strongly_connected(env.swarm_state.extras["adjacency"][0])
        assert rounds[0] == R
        assert policy.info["verdict_round"] == R
        np.testing.assert_array_equal(policy.verdict, np.full(n, truth))  # all agree
        assert policy.info["strongly_connected"] is truth
        assert truth == (not kw)


def test_stop_or_fall_back_after_a_negative_verdict():
    n = 6
    pos, ranges = _hears_nobody_start(n)
    kw = dict(n_agents=n, transmission_ranges=ranges, require_strongly_connected=False,
              max_cycles=250, compute_lambda2=False)
    opts = {"initial_positions": pos}
    R = 2 * (n - 1)
    env = swarm_marl.parallel_env("rendezvous", **kw)
    stop = ConsensusRendezvous(env, move="always")
    frozen = {}

    def record(k, pol, _env):
        if k == R + 1:
            frozen["x"] = pol.estimates
        if k > R + 1:
            np.testing.assert_array_equal(pol.estimates, frozen["x"])

    _run(env, stop, options=opts, each=record)
    assert stop.info["stopped"] and stop.info["strongly_connected"] is False
    np.testing.assert_array_equal(env.velocities, 0.0)
    env = swarm_marl.parallel_env("rendezvous", **kw)
    plain = ConsensusRendezvous(env, on_disconnected="plain")
    _run(env, plain, options=opts)
    assert not plain.info["stopped"]
    # robot 0 hears nobody: plain consensus restarted from x0 ends at robot 0's value
    x0 = env.swarm_state.extras["initial_values"][0]
    assert np.isfinite(plain.estimates).all()
    np.testing.assert_allclose(plain.estimates, np.broadcast_to(x0[0], (n, 2)), atol=1e-6)
    np.testing.assert_allclose(env.positions, np.broadcast_to(x0[0], (n, 2)), atol=1e-6)


def test_n_bound_delays_the_verdict():
    n = 6
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, max_cycles=30, compute_lambda2=False)
    policy = ConsensusRendezvous(env, n_bound=9)
    first = []
    _run(env, policy, seed=7, each=lambda k, p, e: first.append(k) if p.verdict is not None
         else None)
    assert first[0] == 16 and policy.info["strongly_connected"] is True


# --------------------------------------------------------------------- channel hygiene


def test_messages_stay_inside_the_bound_and_overflow_is_reported():
    env = swarm_marl.parallel_env("rendezvous", n_agents=20, max_cycles=100,
                                  compute_lambda2=False)
    peak = []
    policy = ConsensusRendezvous(env)
    _run(env, policy, seed=8,
         each=lambda k, p, e: peak.append(np.abs(e.swarm_state.extras["outbox"]).max()))
    assert max(peak) < 1e3 < env.params.message_bound
    assert not policy.info["message_overflow"] and policy.info["max_abs_message"] < 1e3
    small = swarm_marl.parallel_env("rendezvous", n_agents=6, max_cycles=40, message_bound=2.0,
                                    target="measurement", measurement_range=(5.0, 10.0),
                                    compute_lambda2=False)
    policy = ConsensusRendezvous(small)
    with pytest.warns(UserWarning, match="exceeds message_bound"):
        _run(small, policy, seed=8)
    assert policy.info["message_overflow"]


def test_packet_loss_runs_without_nan_and_message_layout():
    env = swarm_marl.parallel_env("rendezvous", n_agents=10, packet_loss=0.3, max_cycles=150,
                                  compute_lambda2=False)
    policy = ConsensusRendezvous(env)
    _run(env, policy, seed=9)
    assert np.isfinite(policy.estimates).all() and np.isfinite(env.positions).all()
    sl = comm.consensus_message_slices(10, 2)
    assert sl["flag"].stop == env.params.message_size == 3 * 10 + 2 * 2 + 1
    assert sl["flag"].stop == comm.consensus_message_size(10, 2)
    sizes = [s.stop - s.start for s in sl.values()]
    assert sizes == [10, 10, 2, 2, 10, 1] and sl["z_hi"].start == 0
    assert all(a.stop == b.start for a, b in zip(list(sl.values()), list(sl.values())[1:]))


def test_robot_failures_keep_the_policy_finite_and_in_step_with_env_agents():
    env = swarm_marl.parallel_env("rendezvous", n_agents=8, max_cycles=120,
                                  faults={"failure_rate": 0.02}, compute_lambda2=False)
    policy = ConsensusRendezvous(env)
    obs, _ = env.reset(seed=12)
    while env.agents:
        actions = policy.act(obs)
        assert set(actions) == set(env.agents)
        obs, _, _, _, infos = env.step(actions)
    assert len(env.swarm_state.alive[0]) - env.swarm_state.alive[0].sum() > 0  # some failed
    assert np.isfinite(policy.estimates).all() and np.isfinite(env.positions).all()


def test_act_batch_on_the_scenario_equals_per_swarm_runs_and_reset_restarts():
    n, b = 6, 3
    sc = swarm_marl.scenarios.make_scenario("rendezvous", n_agents=n, compute_lambda2=False)
    rng = np.random.default_rng(10)
    state, _, fields = sc.reset(rng, b)
    obs = sc.layout.flatten(fields)
    batched = ConsensusRendezvous(sc)
    singles = [ConsensusRendezvous(sc) for _ in range(b)]
    for _ in range(25):
        act = batched.act_batch(obs)
        for i, pol in enumerate(singles):
            np.testing.assert_array_equal(pol.act_batch(obs[i:i + 1])[0], act[i])
        res = sc.step(state, act.astype(np.float64))
        state, obs = res.state, sc.layout.flatten(res.obs)
    # an env reset shows round 0 again: the policy restarts by itself
    env = swarm_marl.parallel_env("rendezvous", n_agents=n, max_cycles=15)
    policy = ConsensusRendezvous(env)
    _run(env, policy, seed=11)
    obs, _ = env.reset(seed=11)
    fresh = ConsensusRendezvous(env)
    a1, a2 = policy.act(obs), fresh.act(obs)
    for a in a1:
        np.testing.assert_array_equal(a1[a], a2[a])
    obs, *_ = env.step(a1)
    policy.act(obs)
    with pytest.raises(RuntimeError, match="missed a round"):
        policy.act(obs)


# --------------------------------------------------------------------- validation


def test_invalid_arguments_raise_naming_the_parameter():
    env = swarm_marl.parallel_env("rendezvous", n_agents=6)
    for kwargs, name in [({"epsilon": -0.1}, "epsilon"), ({"epsilon": "global"}, "epsilon"),
                         ({"epsilon": float("nan")}, "epsilon"),
                         ({"epsilon_fraction": 1.0}, "epsilon_fraction"),
                         ({"method": "push_sum"}, "method"),
                         ({"on_disconnected": "panic"}, "on_disconnected"),
                         ({"move": "never"}, "move"), ({"gain": 0.0}, "gain"),
                         ({"n_bound": 3}, "n_bound"), ({"alpha": 1.0}, "alpha")]:
        with pytest.raises(ValueError, match=name):
            ConsensusRendezvous(env, **kwargs)
    with pytest.raises(ValueError, match="message_size"):
        ConsensusRendezvous(swarm_marl.parallel_env("rendezvous", n_agents=6, message_size=20))
    with pytest.raises(ValueError, match="message_bound"):
        ConsensusRendezvous(swarm_marl.parallel_env("rendezvous", n_agents=6, message_bound=0.5))
    with pytest.raises(ValueError, match="rendezvous"):
        ConsensusRendezvous(swarm_marl.parallel_env("aggregation", n_agents=6))
    with pytest.raises(ValueError, match="obs_mode"):
        ConsensusRendezvous(swarm_marl.parallel_env("rendezvous", n_agents=6, obs_mode="dict"))
    # a common epsilon must satisfy epsilon < 1/d_i at every robot (theory §5.1.3)
    policy = ConsensusRendezvous(env, epsilon=10.0)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(policy.act(obs))
    with pytest.raises(ValueError, match="epsilon"):
        policy.act(obs)
    assert ConsensusRendezvous.NAME == ConsensusRendezvous.name == NAME == "consensus_rendezvous"
    assert policy.params["epsilon"] == 10.0 and "ConsensusRendezvous" in repr(policy)
