"""Known-answer tests of baselines.consensus (spec §7.3-§7.5, §8 row S6, §9 items 11-13)."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from baselines import consensus
from swarm_marl.core import comm

FAST = settings(max_examples=40, deadline=None)
K_S6 = 2000  # spec §8 row S6


# --------------------------------------------------------------------------- graphs


@st.composite
def digraphs(draw, max_n: int = 8):
    """Random weighted digraphs of any connectivity, a_ij in [0.1, 1] (spec §8 S6 weights)."""
    n = draw(st.integers(1, max_n))
    support = draw(arrays(np.bool_, (n, n)))
    weights = draw(arrays(np.float64, (n, n), elements=st.floats(0.1, 1.0)))
    A = np.where(support, weights, 0.0)
    np.fill_diagonal(A, 0.0)
    return A


@st.composite
def sc_digraphs(draw, max_n: int = 8):
    """Directed ring plus hypothesis-chosen chords: always strongly connected."""
    A = draw(digraphs(max_n))
    n = A.shape[0]
    idx = np.arange(n)
    if n > 1:
        A[idx, (idx - 1) % n] = draw(arrays(np.float64, (n,), elements=st.floats(0.1, 1.0)))
    return A


def _s6_graph(n: int, seed: int) -> np.ndarray:
    return comm.ring_with_chords(n, np.random.default_rng(seed), chord_prob=0.15)


def _non_sc_variants(A: np.ndarray) -> dict[str, np.ndarray]:
    """The non-strongly-connected cases of spec §7.4, built from an SC graph."""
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


# --------------------------------------------------------------------------- §7.3 estimation


@FAST
@given(digraphs(), st.floats(0.05, 0.99))
def test_z_rows_sum_to_one_and_diagonal_positive_every_round(A, fraction):
    """§9 item 11, first half: sum_j z_ij[k] = 1, z_ij >= 0, z_ii[k] > 0 for all k."""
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
    """§9 item 11: ||z_i[K] - gamma|| < 1e-9 (gamma from eig of L^T), S6 graphs, K = 2000."""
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


# --------------------------------------------------------------------------- §7.4 verification


@settings(max_examples=80, deadline=None)
@given(digraphs())
def test_verdict_equals_strong_connectivity_random(A):
    """§9 item 12: verdict_i == is_strongly_connected(G) for every robot, both forms."""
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
    """§10.9: any known bound n_bar >= n gives the same verdict at 2(n_bar - 1)."""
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
    """§9 item 12: sigma_i[k] == (z_i[k] > 0) while no underflow (weights >= 0.1, n <= 8)."""
    hist = consensus.strong_connectivity_history(A)
    P = comm.perron_matrix(A)
    Z = np.eye(A.shape[0])
    for k in range(hist.sigma.shape[0]):
        np.testing.assert_array_equal(hist.sigma[k], Z > 0)
        Z = P @ Z


@FAST
@given(digraphs())
def test_early_exit_round_and_local_answer(A):
    """§7.4 early exit: support final after in-eccentricity + 1 rounds; all ones iff all reach i."""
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


# --------------------------------------------------------------------------- §7.5 consensus


@pytest.mark.parametrize("n", [6, 20])
@pytest.mark.parametrize("seed", [0, 1])
def test_s6_corrected_exact_plain_gamma_weighted(n, seed):
    """§9 item 13: corrected -> mean(x0) < 1e-9; plain -> gamma^T x0 < 1e-9 and != mean."""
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
    """§7.5 related variant: running gamma_hat is NOT exact; exact gamma preserves the sum."""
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
    """Proof of §7.5: gamma^T x[k] = sum_i gamma_i w_i[k] x_i0 for every k."""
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
    """§10.10: z_ii > 0 up to the verdict; afterwards w is frozen; never NaN or a warning."""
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
