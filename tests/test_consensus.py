"""Known-answer tests of baselines.consensus (docs/theory.md §5.2-§5.3, §8 row S6, §9 items 11-13)."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines import consensus
from swarm_marl.core import comm
from tests.strategies import digraphs, sc_digraphs

FAST = settings(max_examples=40, deadline=None)
K_S6 = 2000  # theory §8 row S6


# --------------------------------------------------------------------------- graphs


def _perron(A: np.ndarray, eps: float | np.ndarray | None = None) -> np.ndarray:
    """``P = I - diag(eps) L`` written out (eps: common, per robot, or 0.9 / d_max)."""
    d = A.sum(axis=-1)
    if eps is None:
        eps = 0.9 / d.max() if d.max() > 0 else 0.5
    return np.eye(A.shape[-1]) - np.broadcast_to(eps, d.shape)[:, None] * (np.diag(d) - A)


def _s6_graph(n: int, seed: int) -> np.ndarray:
    return comm.ring_with_chords(n, np.random.default_rng(seed), chord_prob=0.15)


def _non_sc_variants(A: np.ndarray) -> dict[str, np.ndarray]:
    """The non-strongly-connected cases of theory §5.2.1-§5.2.2, built from an SC graph."""
    n = A.shape[0]
    deaf = A.copy()
    deaf[0, :] = 0.0  # robot 0 hears nobody
    mute = A.copy()
    mute[:, 0] = 0.0  # nobody hears robot 0
    h = n // 2
    split = A.copy()
    split[:h, h:] = 0.0
    split[h:, :h] = 0.0  # two disjoint components
    chain = np.zeros_like(A)
    chain[np.arange(1, n), np.arange(n - 1)] = 0.5  # 0 -> 1 -> ... -> n-1, weakly connected
    return {"deaf": deaf, "mute": mute, "split": split, "chain": chain}


def _nx_strongly_connected(A: np.ndarray) -> bool:
    G = nx.DiGraph()
    G.add_nodes_from(range(A.shape[0]))
    G.add_edges_from((j, i) for i, j in zip(*np.nonzero(A), strict=True))
    return nx.is_strongly_connected(G)


def _assert_verdict_is_truth(A: np.ndarray, **kwargs) -> None:
    truth = _nx_strongly_connected(A)
    assert truth == comm.is_strongly_connected(A)
    for form in consensus.FORMS:
        verdicts = consensus.verify_strong_connectivity(A, form=form, **kwargs)
        assert verdicts.shape == (A.shape[0],)
        assert np.all(verdicts == truth), (form, verdicts, truth)


# --------------------------------------------------------------------------- theory §5.2 estimation


@FAST
@given(digraphs(), st.floats(0.05, 0.99))
def test_z_rows_sum_to_one_and_diagonal_positive_every_round(A, fraction):
    """Theory §9 item 11, first half: sum_j z_ij[k] = 1, z_ij >= 0, z_ii[k] > 0 for all k."""
    d_max = A.sum(axis=1).max()
    eps = fraction / d_max if d_max > 0 else fraction
    est = consensus.DigraphConsensus(epsilon=eps).init(np.zeros(A.shape[0]))
    for _ in range(4 * A.shape[0] + 10):
        est.step(A)
        np.testing.assert_allclose(est.z.sum(axis=-1), 1.0, atol=1e-12)
        assert np.all(est.z >= 0)
        assert np.all(est.gamma_hat > 0)
    np.testing.assert_allclose(est.z, consensus.estimate_left_eigenvector(A, est.round, eps))


@pytest.mark.parametrize("n", [6, 20])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_s6_estimates_converge_to_left_eigenvector(n, seed):
    """Theory §9 item 11: ||z_i[K] - gamma|| < 1e-9 (gamma from eig of L^T), S6 graphs, K = 2000."""
    A = _s6_graph(n, seed)
    gamma = comm.left_perron_vector(A)
    Z = consensus.estimate_left_eigenvector(A, K_S6)
    assert np.max(np.abs(Z - gamma[None, :])) < 1e-9
    assert np.max(np.abs(np.diagonal(Z) - gamma)) < 1e-9
    np.testing.assert_allclose(Z.sum(axis=1), 1.0, atol=1e-12)


def test_estimate_zero_rounds_is_identity_and_batched_matches_loop():
    graphs = np.stack([_s6_graph(6, s) for s in range(4)])
    np.testing.assert_array_equal(consensus.estimate_left_eigenvector(graphs, 0),
                                  np.broadcast_to(np.eye(6), graphs.shape))
    batched = consensus.estimate_left_eigenvector(graphs, 50)
    for b, A in enumerate(graphs):
        np.testing.assert_allclose(batched[b], consensus.estimate_left_eigenvector(A, 50),
                                   atol=1e-15)


# ------------------------------------------------------------------------- theory §5.2.1-§5.2.2 verification


@settings(max_examples=80, deadline=None)
@given(digraphs())
def test_verdict_equals_strong_connectivity_random(A):
    """Theory §9 item 12: verdict_i == is_strongly_connected(G) for every robot, both forms."""
    _assert_verdict_is_truth(A)


@FAST
@given(sc_digraphs())
def test_verdict_true_on_random_sc_graphs(A):
    assert _nx_strongly_connected(A)
    _assert_verdict_is_truth(A)
    hist = consensus.strong_connectivity_history(A)
    assert not hist.flag.any()  # strongly connected: no robot ever flags


@pytest.mark.parametrize("n", [6, 20])
def test_verdict_on_s6_graph_and_non_sc_variants(n):
    A = _s6_graph(n, seed=n)
    _assert_verdict_is_truth(A)
    for name, B in _non_sc_variants(A).items():
        assert not _nx_strongly_connected(B), name
        _assert_verdict_is_truth(B)
        hist = consensus.strong_connectivity_history(B)
        assert hist.flag[-1].all(), name  # every robot flagged by round 2(n-1)
        assert not hist.flag[: n - 1].any(), name  # nobody flags before round n-1


@pytest.mark.parametrize("n_bound", [7, 12])
def test_verdict_with_upper_bound_on_n(n_bound):
    """Theory §10.9: any known bound n_bar >= n gives the same verdict at 2(n_bar - 1)."""
    A = _s6_graph(6, seed=3)
    _assert_verdict_is_truth(A, n_bound=n_bound)
    for B in _non_sc_variants(A).values():
        _assert_verdict_is_truth(B, n_bound=n_bound)
    hist = consensus.strong_connectivity_history(A, n_bound=n_bound)
    assert hist.sigma.shape[0] == 2 * (n_bound - 1) + 1
    with pytest.raises(ValueError, match="n_bound"):
        consensus.verify_strong_connectivity(A, n_bound=5)


@FAST
@given(digraphs())
def test_support_equals_positive_entries_of_z(A):
    """Theory §9 item 12: sigma_i[k] == (z_i[k] > 0) while no underflow (weights >= 0.1, n <= 8)."""
    hist = consensus.strong_connectivity_history(A)
    P = _perron(A)
    Z = np.eye(A.shape[0])
    for k in range(hist.sigma.shape[0]):
        np.testing.assert_array_equal(hist.sigma[k], Z > 0)
        Z = P @ Z


@FAST
@given(digraphs())
def test_early_exit_round_and_local_answer(A):
    """Theory §5.2.1 early exit: support final after in-eccentricity + 1 rounds; all ones iff all reach i."""
    n = A.shape[0]
    hist = consensus.strong_connectivity_history(A)
    G = nx.DiGraph()
    G.add_nodes_from(range(n))
    G.add_edges_from((j, i) for i, j in zip(*np.nonzero(A), strict=True))
    for i in range(n):
        dist_to_i = nx.single_source_shortest_path_length(G.reverse(copy=False), i)
        assert hist.reaches_me[i] == (len(dist_to_i) == n)
        if n > 1:
            assert hist.local_round[i] == max(dist_to_i.values()) + 1
        np.testing.assert_array_equal(hist.sigma[-1][i], np.isin(np.arange(n), list(dist_to_i)))


# --------------------------------------------------------------------------- theory §5.3 consensus


@pytest.mark.parametrize("n", [6, 20])
@pytest.mark.parametrize("seed", [0, 1])
def test_s6_corrected_exact_plain_gamma_weighted(n, seed):
    """Theory §9 item 13: corrected -> mean(x0) < 1e-9; plain -> gamma^T x0 < 1e-9 and != mean."""
    rng = np.random.default_rng(100 + seed)
    A = _s6_graph(n, seed)
    x0 = rng.uniform(0, 10, size=n)
    gamma = comm.left_perron_vector(A)
    corrected = consensus.average_consensus(A, x0, K_S6)
    plain = consensus.average_consensus(A, x0, K_S6, method="plain")
    assert np.max(np.abs(corrected - x0.mean())) < 1e-9
    assert np.max(np.abs(plain - gamma @ x0)) < 1e-9
    assert abs(gamma @ x0 - x0.mean()) > 1e-3  # generic unbalanced graph
    assert np.min(np.abs(plain - x0.mean())) > 1e-3


@pytest.mark.parametrize("n", [6, 20])
def test_balancing_running_estimate_not_exact_exact_gamma_preserves_sum(n):
    """Theory §5.3 balancing variant: running gamma_hat is NOT exact; exact gamma preserves the sum."""
    rng = np.random.default_rng(7)
    A = _s6_graph(n, seed=4)
    x0 = rng.uniform(0, 10, size=n)
    gamma = comm.left_perron_vector(A)
    half = consensus.average_consensus(A, x0, K_S6 // 2, method="balancing")
    running = consensus.average_consensus(A, x0, K_S6, method="balancing")
    # once gamma_hat has converged the sum is conserved, so the limit is sum(x[K]) / n ...
    assert abs(running.sum() - half.sum()) < 1e-9 * n
    # ... which is not the average: the early rounds with gamma_hat != gamma moved the sum
    assert abs(running.mean() - x0.mean()) > 1e-6
    if n == 6:
        assert np.ptp(running) < 1e-9  # agreement reached, on the wrong value
    rounds = [0, 1, 10, 200, K_S6]
    for k in rounds:
        xk = consensus.average_consensus(A, x0, k, method="balancing", gamma=gamma)
        assert xk.sum() == pytest.approx(x0.sum(), abs=1e-10 * n)
    if n == 6:  # for n = 20 the step is scaled by gamma_i ~ 1/20: too slow for a unit test
        exact = consensus.average_consensus(A, x0, K_S6, method="balancing", gamma=gamma)
        assert np.max(np.abs(exact - x0.mean())) < 1e-9


def test_corrected_on_sparse_ring_needs_larger_p_ii():
    """Known limitation (module docstring): w_i ~ 1/(n p_ii^k) amplifies rounding on rings."""
    n = 20
    A = np.zeros((n, n))
    A[np.arange(n), np.arange(-1, n - 1)] = 1.0  # pure directed ring, d_max = 1
    x0 = np.random.default_rng(0).uniform(0, 10, size=n)
    safe = consensus.average_consensus(A, x0, 3000, epsilon=0.5)
    assert np.max(np.abs(safe - x0.mean())) < 1e-9
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        lossy = consensus.average_consensus(A, x0, 3000)  # epsilon = 0.9: p_ii = 0.1
    assert np.all(np.isfinite(lossy))
    assert np.max(np.abs(lossy - x0.mean())) > 1e-3


@FAST
@given(sc_digraphs(), st.integers(0, 60))
def test_corrected_invariant_gamma_weighted_sum(A, rounds):
    """Proof of theory §5.3: gamma^T x[k] = sum_i gamma_i w_i[k] x_i0 for every k."""
    n = A.shape[0]
    x0 = np.linspace(-3.0, 5.0, n)
    gamma = comm.left_perron_vector(A)
    est = consensus.DigraphConsensus().init(x0)
    scale = 1.0
    for _ in range(rounds):
        est.step(A)
        scale = max(scale, float(np.max(np.abs(est.x))))
    # w_i = 1/(n z_ii) can be large while z_ii ~ p_ii^k (sparse rings): rounding scales with x
    assert gamma @ est.x == pytest.approx(np.sum(gamma * est.w * x0), abs=1e-13 * scale)


def test_vector_values_and_batched_consensus_match_per_graph():
    rng = np.random.default_rng(5)
    graphs = np.stack([_s6_graph(6, s) for s in range(3)])
    pos = rng.uniform(-5, 5, size=(3, 6, 2))  # e.g. a rendezvous on positions
    out = consensus.average_consensus(graphs, pos, 600)
    np.testing.assert_allclose(out, np.broadcast_to(pos.mean(axis=1, keepdims=True), out.shape),
                               atol=1e-9)
    for method in consensus.METHODS:
        batched = consensus.average_consensus(graphs, pos[..., 0], 80, method=method)
        for b in range(3):
            single = consensus.average_consensus(graphs[b], pos[b, :, 0], 80, method=method)
            np.testing.assert_allclose(batched[b], single, atol=1e-13)
    np.testing.assert_array_equal(consensus.verify_strong_connectivity(graphs), True)


# --------------------------------------------------------------------------- the one kernel


def _reference_rounds(A, x0, rounds, eps, method, n_bound, gamma=None):
    """Slow plain-loop reference of docs/theory.md §5.2-§5.3: robot by robot, in-neighbour by
    in-neighbour, one scalar at a time. Returns the state after every round 0..rounds."""
    n, m = len(A), len(x0[0])
    last = 2 * (n_bound - 1)
    z = [[1.0 if c == i else 0.0 for c in range(n)] for i in range(n)]
    sigma = [[c == i for c in range(n)] for i in range(n)]
    flag = [False] * n
    w = [1.0 / n] * n
    x = [[x0[i][c] / n if method == "corrected" else x0[i][c] for c in range(m)]
         for i in range(n)]
    verdict = [None] * n

    def end_of_round(k):
        for i in range(n):
            if k == n_bound - 1 and not all(sigma[i]):
                flag[i] = True
            if k == last:
                verdict[i] = not flag[i]

    def snapshot():
        return {"z": np.array(z), "sigma": np.array(sigma), "flag": np.array(flag),
                "w": np.array(w), "x": np.array(x)}

    def perron_row(i, inn, p_ii, v):
        """Row ``i`` of ``P v``: ``p_ii v_i + sum_j eps_i a_ij v_j``, one scalar at a time."""
        row = []
        for c in range(len(v[i])):
            s = p_ii * v[i][c]
            for j in inn:
                s += eps[i] * A[i][j] * v[j][c]
            row.append(s)
        return row

    end_of_round(0)
    history = [snapshot()]
    for k in range(rounds):
        z_new, x_new, sigma_new, flag_new, w_new = [], [], [], [], []
        for i in range(n):
            inn = [j for j in range(n) if A[i][j] > 0]
            p_ii = 1.0 - eps[i] * sum(A[i][j] for j in inn)
            zi = perron_row(i, inn, p_ii, z)
            px = perron_row(i, inn, p_ii, x)
            sig, fl = list(sigma[i]), flag[i]
            if k < last:
                for j in inn:
                    sig = [a or b for a, b in zip(sig, sigma[j], strict=True)]
                    fl = fl or flag[j]
            wi = w[i]
            if method == "plain":
                xi = px
            elif method == "balancing":
                g = z[i][i] if gamma is None else gamma[i]
                xi = [x[i][c] + g * (px[c] - x[i][c]) for c in range(m)]
            else:
                if (k < last or verdict[i] is True) and zi[i] > 1e-150:
                    wi = 1.0 / (n * zi[i])
                xi = [px[c] + (wi - w[i]) * x0[i][c] for c in range(m)]
            z_new.append(zi)
            x_new.append(xi)
            sigma_new.append(sig)
            flag_new.append(fl)
            w_new.append(wi)
        z, x, sigma, flag, w = z_new, x_new, sigma_new, flag_new, w_new
        end_of_round(k + 1)
        history.append(snapshot())
    return history


def _assert_state_matches(state, ref, x0):
    np.testing.assert_allclose(state.z, ref["z"], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(state.sigma, ref["sigma"])
    np.testing.assert_array_equal(state.flag, ref["flag"])
    np.testing.assert_allclose(state.w, ref["w"], rtol=1e-10)
    # the corrected x swells as w x0 while z_ii is small: rounding scales with that
    scale = max(1.0, np.abs(ref["x"]).max(), ref["w"].max() * np.abs(x0).max())
    np.testing.assert_allclose(state.x, ref["x"], rtol=0, atol=1e-11 * scale)


@settings(max_examples=60, deadline=None)
@given(digraphs(), st.integers(0, 25), st.sampled_from(comm.CONSENSUS_METHODS),
       st.integers(1, 2), st.booleans(), st.integers(0, 2), st.floats(0.1, 0.9),
       st.booleans(), st.integers(0, 2**32 - 1))
def test_kernel_equals_plain_loop_reference(A, rounds, method, m, local, extra, frac,
                                            exact_gamma, seed):
    """comm.consensus_round, with the shared inbox of the matrix form and with per-receiver
    slots (as the policy gets them, shuffled, with empty slots full of garbage), equals the
    plain-loop reference round by round: z, sigma, flag, w and x."""
    n = A.shape[0]
    rng = np.random.default_rng(seed)
    d = A.sum(axis=1)
    if local:  # node-local eps_i = frac / d_i
        eps = np.where(d > 0, frac / np.where(d > 0, d, 1.0), 0.0)
    else:  # common eps = frac / d_max
        eps = np.full(n, frac / d.max() if d.max() > 0 else frac)
    n_bound = n + extra
    x0 = rng.uniform(-5, 5, size=(n, m))
    gamma = rng.uniform(0.05, 1.0, size=n) if method == "balancing" and exact_gamma else None
    history = _reference_rounds(A.tolist(), x0.tolist(), rounds, eps.tolist(), method,
                                n_bound, None if gamma is None else gamma.tolist())
    kw = {"method": method, "n_bound": n_bound, "gamma": gamma}
    shared = comm.consensus_start(x0, method=method, n_bound=n_bound)
    slots = shared
    k_slots = n + 1
    for k in range(rounds + 1):
        _assert_state_matches(shared, history[k], x0)
        _assert_state_matches(slots, history[k], x0)
        if k == rounds:
            break
        shared = comm.consensus_round(shared, A, comm.consensus_message(shared), eps, **kw)
        # per-receiver inbox: the in-neighbours' messages in a random slot order
        weights = np.zeros((n, k_slots))
        inbox = comm.ConsensusMessage(rng.uniform(-9, 9, (n, k_slots, n)),
                                      rng.uniform(-9, 9, (n, k_slots, m)),
                                      np.ones((n, k_slots, n), bool), np.ones((n, k_slots), bool))
        for i in range(n):
            senders = np.flatnonzero(A[i] > 0)
            where = rng.permutation(k_slots)[:len(senders)]
            weights[i, where] = A[i, senders]
            for field, value in zip(inbox, comm.consensus_message(slots), strict=True):
                field[i, where] = value[senders]
        slots = comm.consensus_round(slots, weights, inbox, eps, per_receiver=True, **kw)
    decided, verdict = comm.consensus_verdict(shared, n_bound)
    last = history[-1]
    assert decided.all() == (rounds >= 2 * (n_bound - 1))
    if decided.all():
        np.testing.assert_array_equal(verdict, ~last["flag"])


def test_kernel_is_batched_over_swarms_and_one_robot_at_a_time():
    """A batch of swarms in one call equals one call per swarm, and one robot held alone
    (index, n given: the message-passing form) equals its row of the whole swarm."""
    graphs = np.stack([_s6_graph(7, s) for s in range(3)])
    x0 = np.random.default_rng(3).uniform(0, 10, size=(3, 7, 2))
    eps = comm.resolve_epsilon(graphs)[:, None]
    batch = comm.consensus_start(x0)
    singles = [comm.consensus_start(x0[b]) for b in range(3)]
    for _ in range(30):
        batch = comm.consensus_round(batch, graphs, comm.consensus_message(batch), eps)
        singles = [comm.consensus_round(s, graphs[b], comm.consensus_message(s), eps[b])
                   for b, s in enumerate(singles)]
    for b, single in enumerate(singles):
        for got, want in zip(batch, single, strict=True):
            np.testing.assert_allclose(np.asarray(got)[b], want, rtol=0, atol=1e-13)
    A, x0 = graphs[0], x0[0]
    whole = comm.consensus_start(x0)
    robot = comm.consensus_start(x0[2:3], n=7, index=[2])
    for _ in range(30):
        inn = np.flatnonzero(A[2] > 0)
        msg = comm.ConsensusMessage(*(np.asarray(f)[inn] for f in comm.consensus_message(whole)))
        robot = comm.consensus_round(robot, A[2:3, inn], msg, eps[0])
        whole = comm.consensus_round(whole, A, comm.consensus_message(whole), eps[0])
        for got, want in zip(robot, whole, strict=True):
            np.testing.assert_allclose(np.asarray(got)[0], np.asarray(want)[2], atol=1e-13)


def test_one_round_from_identity_is_the_perron_matrix():
    """Z[1] = P: non-negative, row-stochastic, positive diagonal for 0 < eps < 1/d_max."""
    A = _s6_graph(9, seed=2)
    for eps in (None, 0.3 / A.sum(axis=1).max()):
        e = comm.resolve_epsilon(A, eps)
        state = comm.consensus_start(np.zeros((9, 1)), method="plain")
        Z = comm.consensus_round(state, A, comm.consensus_message(state), e, method="plain").z
        np.testing.assert_allclose(Z, _perron(A, e), atol=1e-15)
        np.testing.assert_allclose(Z.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(Z >= 0) and np.all(np.diagonal(Z) > 0)


# --------------------------------------------------------------------------- forms agree


@settings(max_examples=40, deadline=None)
@given(digraphs(max_n=7), st.integers(0, 30), st.sampled_from(consensus.METHODS),
       st.integers(1, 2))
def test_message_passing_equals_matrix_form(A, rounds, method, m):
    n = A.shape[0]
    x0 = np.random.default_rng(n + rounds).uniform(0, 10, size=(n, m))
    Zm = consensus.estimate_left_eigenvector(A, rounds)
    Zp = consensus.estimate_left_eigenvector(A, rounds, form="message_passing")
    np.testing.assert_allclose(Zp, Zm, rtol=0, atol=1e-12)
    xm = consensus.average_consensus(A, x0, rounds, method=method)
    xp = consensus.average_consensus(A, x0, rounds, method=method, form="message_passing")
    scale = max(1.0, float(np.max(np.abs(xm))))
    np.testing.assert_allclose(xp, xm, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("method", consensus.METHODS)
def test_message_passing_equals_matrix_on_s6_graph(method):
    A = _s6_graph(20, seed=9)
    x0 = np.random.default_rng(9).uniform(0, 10, size=20)
    gamma = comm.left_perron_vector(A) if method == "balancing" else None
    kw = {"method": method, "gamma": gamma}
    xm = consensus.average_consensus(A, x0, 150, **kw)
    xp = consensus.average_consensus(A, x0, 150, form="message_passing", **kw)
    np.testing.assert_allclose(xp, xm, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- hygiene


@pytest.mark.parametrize("variant", ["deaf", "mute", "split", "chain"])
def test_no_nan_or_division_by_zero_on_non_sc_graphs(variant):
    """Theory §10.10: z_ii > 0 up to the verdict; afterwards w is frozen; never NaN or a warning."""
    A = _non_sc_variants(_s6_graph(20, seed=1))[variant]
    x0 = np.random.default_rng(1).uniform(0, 10, size=20)
    with np.errstate(divide="raise", over="raise", invalid="raise"):  # underflow is fine
        est = consensus.DigraphConsensus().init(x0)
        for _ in range(consensus.verification_rounds(20)):
            est.step(A)
            assert np.all(est.gamma_hat > 0)
            assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.w))
        assert est.verdict is not None and not est.verdict.any()
        w_at_verdict = est.w.copy()
        for _ in range(3000):
            est.step(A)
        np.testing.assert_array_equal(est.w, w_at_verdict)
        assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.z))
        for method in consensus.METHODS:
            x = consensus.average_consensus(A, x0, 3000, method=method)
            assert np.all(np.isfinite(x))


def test_state_object_api():
    A = _s6_graph(6, seed=0)
    x0 = np.arange(6.0)
    est = consensus.DigraphConsensus(method="corrected").init(x0, n=6)
    np.testing.assert_allclose(est.x, x0 / 6)  # x_i[0] = w_i x_i0 = x_i0 / n
    for k in range(consensus.verification_rounds(6)):
        assert est.verdict is None
        assert est.round == k
        est.step(A)
    np.testing.assert_array_equal(est.verdict, True)
    for _ in range(400):
        est.step(A)
    np.testing.assert_allclose(est.x, consensus.average_consensus(A, x0, est.round), atol=1e-15)
    np.testing.assert_allclose(est.gamma_hat, comm.left_perron_vector(A), atol=1e-12)
    assert est.reaches_me.all() and est.sigma.all()
    with pytest.raises(RuntimeError, match="init"):
        consensus.DigraphConsensus().step(A)
    with pytest.raises(ValueError, match="n = 5"):
        consensus.DigraphConsensus().init(x0, n=5)
    with pytest.raises(ValueError, match="A must have shape"):
        est.step(np.zeros((5, 5)))
    with pytest.raises(ValueError, match="epsilon"):
        est.step(A, epsilon=1.0 / A.sum(axis=1).max())


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("factor", [1.0, 1.01, 0.0, -0.5])
def test_invalid_epsilon_raises(factor):
    A = _s6_graph(6, seed=0)
    eps = factor / A.sum(axis=1).max()
    x0 = np.ones(6)
    calls = [
        lambda: consensus.estimate_left_eigenvector(A, 5, epsilon=eps),
        lambda: consensus.average_consensus(A, x0, 5, epsilon=eps),
        lambda: consensus.average_consensus(A, x0, 5, epsilon=eps, form="message_passing"),
        lambda: consensus.estimate_left_eigenvector(A, 5, epsilon=eps, form="message_passing"),
    ]
    for call in calls:
        with pytest.raises(ValueError, match=r"epsilon must satisfy 0 < epsilon < 1/d_max"):
            call()


@pytest.mark.parametrize(
    "bad",
    [np.ones((3, 4)), np.array([[0.0, -0.1], [1, 0]]), np.array([[0.0, np.nan], [1, 0]]),
     np.array([[0.5, 1.0], [1.0, 0.0]])],
)
def test_invalid_adjacency_raises(bad):
    for call in (
        lambda: consensus.estimate_left_eigenvector(bad, 3),
        lambda: consensus.verify_strong_connectivity(bad),
        lambda: consensus.average_consensus(bad, np.ones(bad.shape[-1]), 3),
    ):
        with pytest.raises(ValueError, match="A must"):
            call()


def test_invalid_method_form_rounds_x0_gamma():
    A = _s6_graph(6, seed=0)
    x0 = np.ones(6)
    with pytest.raises(ValueError, match=r"method must be one of \['corrected', 'plain', "):
        consensus.average_consensus(A, x0, 3, method="average")
    with pytest.raises(ValueError, match="method"):
        consensus.DigraphConsensus(method="weighted")
    with pytest.raises(ValueError, match="form must be one of"):
        consensus.average_consensus(A, x0, 3, form="gossip")
    for rounds in (-1, 2.0, True):
        with pytest.raises(ValueError, match="rounds"):
            consensus.average_consensus(A, x0, rounds)
        with pytest.raises(ValueError, match="rounds"):
            consensus.estimate_left_eigenvector(A, rounds)
    for bad_x0 in (np.ones(5), np.ones((6, 2, 2)), np.array([1, 2, 3, 4, 5, np.nan])):
        with pytest.raises(ValueError, match="x0"):
            consensus.average_consensus(A, bad_x0, 3)
    with pytest.raises(ValueError, match="gamma is only used"):
        consensus.average_consensus(A, x0, 3, gamma=np.full(6, 1 / 6))
    with pytest.raises(ValueError, match="gamma"):
        consensus.average_consensus(A, x0, 3, method="balancing", gamma=np.full(5, 0.2))
    with pytest.raises(ValueError, match="single graph"):
        consensus.average_consensus(np.stack([A, A]), np.ones((2, 6)), 3, form="message_passing")
