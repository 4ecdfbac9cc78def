"""Tests of swarm_marl.core.comm: link models, packet loss, step sizes, references.

The consensus kernel (``consensus_start`` / ``consensus_round``) is tested against a
plain-loop reference in ``tests/test_consensus.py``.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_marl.core import comm
from swarm_marl.core.graphs import laplacian
from tests.strategies import digraphs

FAST = settings(max_examples=60, deadline=None)

coords = st.floats(-10, 10, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def positions_and_ranges(draw, batch: bool = False):
    n = draw(st.integers(1, 7))
    d = draw(st.integers(1, 3))
    lead = (draw(st.integers(1, 3)),) if batch else ()
    pos = draw(arrays(np.float64, lead + (n, d), elements=coords))
    ranges = draw(arrays(np.float64, lead + (n,), elements=st.floats(0.01, 20)))
    return pos, ranges


def _to_networkx(A: np.ndarray) -> nx.DiGraph:
    G = nx.DiGraph()
    G.add_nodes_from(range(A.shape[0]))
    G.add_edges_from((j, i) for i, j in zip(*np.nonzero(A), strict=True))  # j -> i: i hears j
    return G


# --------------------------------------------------------------------------- range graph


def _range_reference(pos: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    n = pos.shape[0]
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j and np.sqrt(np.sum((pos[i] - pos[j]) ** 2)) <= ranges[j]:
                A[i, j] = 1.0
    return A


@FAST
@given(positions_and_ranges())
def test_range_adjacency_matches_double_loop(data):
    pos, ranges = data
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    assume(np.all(np.abs(dist - ranges[None, :]) > 1e-9))  # no link exactly at the boundary
    np.testing.assert_array_equal(comm.range_adjacency(pos, ranges), _range_reference(pos, ranges))


@FAST
@given(positions_and_ranges(batch=True))
def test_range_adjacency_batched_equals_per_swarm(data):
    pos, ranges = data
    batched = comm.range_adjacency(pos, ranges)
    for b in range(pos.shape[0]):
        np.testing.assert_array_equal(batched[b], comm.range_adjacency(pos[b], ranges[b]))


def test_heterogeneous_ranges_make_one_way_links():
    pos = np.array([[0.0, 0.0], [2.0, 0.0]])
    A = comm.range_adjacency(pos, ranges=[1.0, 3.0])
    # robot 1 (range 3) reaches robot 0, robot 0 (range 1) does not reach robot 1
    np.testing.assert_array_equal(A, [[0.0, 1.0], [0.0, 0.0]])
    assert not comm.is_strongly_connected(A)
    sym = comm.range_adjacency(pos, ranges=3.0)
    np.testing.assert_array_equal(sym, sym.T)


def test_range_adjacency_weights_and_validation():
    pos = np.array([[0.0], [1.0], [5.0]])
    W = np.full((3, 3), 0.4)
    A = comm.range_adjacency(pos, 2.0, weights=W)
    np.testing.assert_array_equal(A, [[0, 0.4, 0], [0.4, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="ranges"):
        comm.range_adjacency(pos, [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="ranges"):
        comm.range_adjacency(pos, [1.0, 2.0])
    with pytest.raises(ValueError, match="pos"):
        comm.range_adjacency(np.array([[0.0], [np.nan]]), 1.0)
    with pytest.raises(ValueError, match="weights"):
        comm.range_adjacency(pos, 2.0, weights=-W)


# --------------------------------------------------------------------------- path loss


def test_path_loss_reproducible_with_seeded_generator():
    pos = np.random.default_rng(3).uniform(0, 60, size=(2, 15, 2))
    a = comm.path_loss_adjacency(pos, np.random.default_rng(7))
    b = comm.path_loss_adjacency(pos, np.random.default_rng(7))
    c = comm.path_loss_adjacency(pos, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    r1 = comm.rssi(pos, np.random.default_rng(7))
    np.testing.assert_array_equal(r1, comm.rssi(pos, np.random.default_rng(7)))


def test_rssi_monotone_in_distance_without_shadowing():
    d = np.array([0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 100.0])
    pos = np.concatenate([[0.0], d])[:, None]  # robot 0 at the origin, others on a line
    power = comm.rssi(pos, None, shadowing_std_db=0.0)
    heard_by_0 = power[0, 1:]
    assert np.all(np.diff(heard_by_0[1:]) < 0)  # strictly decreasing beyond d0 = 1
    assert heard_by_0[0] == heard_by_0[1]  # clamped to d0 below the reference distance
    np.testing.assert_allclose(heard_by_0[1], 0.0 - 40.0)  # P_tx - PL(d0) at d0
    np.testing.assert_allclose(heard_by_0[3] - heard_by_0[4], 10 * 3.0 * np.log10(2.0))
    assert np.all(np.isneginf(np.diagonal(power)))


@pytest.mark.parametrize("d0", [1.0, comm.NEAR_FIELD_DISTANCE])
def test_path_loss_without_shadowing_is_range_graph_of_nominal_range(d0):
    pos = np.random.default_rng(0).uniform(0, 80, size=(30, 2))
    ranges = np.random.default_rng(1).uniform(15, 45, size=30)
    tx = comm.tx_power_for_range(ranges, reference_distance=d0)
    # the mean RSSI at distance R_j is exactly the sensitivity
    at_range = tx - 40.0 - 30.0 * np.log10(ranges / d0)
    np.testing.assert_allclose(at_range, -85.0, atol=1e-12)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    assert np.all(np.abs(dist - ranges[None]) > 1e-6)
    A = comm.path_loss_adjacency(pos, None, tx_power_dbm=tx, shadowing_std_db=0.0,
                                 reference_distance=d0)
    np.testing.assert_array_equal(A, comm.range_adjacency(pos, ranges))
    assert np.any(A != A.T)  # heterogeneous transmit powers give one-way links
    with pytest.raises(ValueError, match="ranges"):
        comm.tx_power_for_range([1.0, 0.0])


def test_given_shadowing_equals_drawn_shadowing():
    pos = np.random.default_rng(2).uniform(0, 40, size=(3, 12, 2))
    drawn = comm.path_loss_adjacency(pos, np.random.default_rng(9), shadowing_std_db=5.0)
    x = np.random.default_rng(9).normal(0.0, 5.0, size=(3, 12, 12))
    given_ = comm.path_loss_adjacency(pos, None, shadowing=x)
    np.testing.assert_array_equal(given_, drawn)
    np.testing.assert_array_equal(comm.rssi(pos, None, shadowing=x),
                                  comm.rssi(pos, np.random.default_rng(9), shadowing_std_db=5.0))
    with pytest.raises(ValueError, match="shadowing"):
        comm.rssi(pos, None, shadowing=np.zeros((12, 11)))


def test_shadowing_is_per_directed_link():
    pos = np.random.default_rng(2).uniform(0, 40, size=(40, 2))
    power = comm.rssi(pos, np.random.default_rng(5), shadowing_std_db=6.0)
    off = ~np.eye(40, dtype=bool)
    assert np.all(power[off] != power.T[off])
    A = comm.path_loss_adjacency(pos, np.random.default_rng(5), shadowing_std_db=6.0)
    assert np.any(A != A.T)


def test_path_loss_validation():
    pos = np.zeros((3, 2))
    with pytest.raises(TypeError, match="rng"):
        comm.path_loss_adjacency(pos, None, shadowing_std_db=2.0)
    with pytest.raises(ValueError, match="path_loss_exponent"):
        comm.rssi(pos, None, path_loss_exponent=0.0, shadowing_std_db=0.0)
    with pytest.raises(ValueError, match="shadowing_std_db"):
        comm.rssi(pos, None, shadowing_std_db=-1.0)
    with pytest.raises(ValueError, match="reference_distance"):
        comm.rssi(pos, None, shadowing_std_db=0.0, reference_distance=0.0)
    with pytest.raises(ValueError, match="sensitivity_dbm"):
        comm.path_loss_adjacency(pos, None, shadowing_std_db=0.0, sensitivity_dbm=np.nan)


# --------------------------------------------------------------------------- packet loss


def test_packet_loss_rate_near_loss_prob():
    A = np.ones((60, 60)) - np.eye(60)
    links = 60 * 59
    rng = np.random.default_rng(11)
    p = 0.3
    kept = sum(np.count_nonzero(comm.drop_packets(A, rng, p)) for _ in range(20))
    rate = 1.0 - kept / (20 * links)
    sigma = np.sqrt(p * (1 - p) / (20 * links))
    assert abs(rate - p) < 5 * sigma


def test_packet_loss_extremes_and_reproducibility():
    A = comm.ring_with_chords(10, np.random.default_rng(0), chord_prob=0.5)
    np.testing.assert_array_equal(comm.drop_packets(A, np.random.default_rng(0), 0.0), A)
    assert not np.any(comm.drop_packets(A, np.random.default_rng(0), 1.0))
    a = comm.drop_packets(A, np.random.default_rng(4), 0.5)
    np.testing.assert_array_equal(a, comm.drop_packets(A, np.random.default_rng(4), 0.5))
    assert np.all((a == 0) | (a == A))
    with pytest.raises(ValueError, match="loss_prob"):
        comm.drop_packets(A, np.random.default_rng(0), 1.5)
    with pytest.raises(TypeError, match="rng"):
        comm.drop_packets(A, 0, 0.5)


def test_packet_loss_from_given_uniforms():
    A = np.stack([comm.ring_with_chords(6, np.random.default_rng(s), chord_prob=0.5)
                  for s in range(4)])
    u = comm.link_uniforms(np.arange(4, dtype=np.uint64), np.full(4, 7), 6)
    kept = comm.drop_packets(A, None, 0.3, uniforms=u)
    np.testing.assert_array_equal(kept, np.where(u >= 0.3, A, 0.0))
    np.testing.assert_array_equal(comm.drop_packets(A, None, 0.0, uniforms=u), A)
    assert not comm.drop_packets(A, None, 1.0, uniforms=u).any()
    # a generator's draws given as uniforms drop the same links as the generator itself
    draws = np.random.default_rng(5).random(A.shape)
    np.testing.assert_array_equal(comm.drop_packets(A, None, 0.5, uniforms=draws),
                                  comm.drop_packets(A, np.random.default_rng(5), 0.5))
    with pytest.raises(ValueError, match="uniforms"):
        comm.drop_packets(A, None, 0.3, uniforms=u[0])


# --------------------------------------------------------------------------- step size


@FAST
@given(digraphs(), st.floats(0.01, 0.999))
def test_resolve_epsilon_gives_a_row_stochastic_nonnegative_perron_matrix(A, fraction):
    d = A.sum(axis=1)
    eps = fraction / d.max() if d.max() > 0 else fraction
    for e in (comm.resolve_epsilon(A, eps), comm.resolve_epsilon(A)):
        P = np.eye(A.shape[0]) - e * laplacian(A)
        np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(P >= 0)
        assert np.all(np.diagonal(P) > 0)
    assert comm.resolve_epsilon(A, eps) == eps


def test_default_epsilon_and_empty_graph():
    A = comm.ring_with_chords(6, np.random.default_rng(1))
    assert comm.default_epsilon(A) == pytest.approx(0.9 / A.sum(axis=1).max())
    empty = np.zeros((4, 4))
    assert comm.default_epsilon(empty) == comm.EMPTY_GRAPH_EPSILON
    assert comm.resolve_epsilon(empty) == comm.EMPTY_GRAPH_EPSILON
    assert comm.resolve_epsilon(empty, 7.0) == 7.0  # any epsilon > 0: P = I
    stack = np.stack([A, 2 * A])
    np.testing.assert_allclose(comm.default_epsilon(stack), [0.9, 0.45] / A.sum(1).max())
    np.testing.assert_allclose(comm.resolve_epsilon(stack), comm.default_epsilon(stack))
    np.testing.assert_allclose(comm.resolve_epsilon(stack, [0.1, 0.05]), [0.1, 0.05])


@pytest.mark.parametrize("factor", [1.0, 1.5, 0.0, -0.1, np.nan])
def test_resolve_epsilon_rejects_epsilon_outside_open_interval(factor):
    A = comm.ring_with_chords(6, np.random.default_rng(1))
    eps = factor / A.sum(axis=1).max()
    with pytest.raises(ValueError, match=r"epsilon must satisfy 0 < epsilon < 1/d_max"):
        comm.resolve_epsilon(A, eps)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.ones((2, 3)), "shape"),
        (np.ones(3), "shape"),
        (np.array([[0.0, -1.0], [1.0, 0.0]]), "non-negative"),
        (np.array([[0.0, np.inf], [1.0, 0.0]]), "finite"),
        (np.array([[1.0, 1.0], [1.0, 0.0]]), "diagonal"),
    ],
)
def test_invalid_adjacency_rejected(bad, match):
    for fn in (comm.default_epsilon, comm.resolve_epsilon, comm.is_strongly_connected,
               lambda A: comm.drop_packets(A, np.random.default_rng(0), 0.1)):
        with pytest.raises(ValueError, match=rf"A must .*{match}|A .*{match}"):
            fn(bad)


# --------------------------------------------------------------------------- references


@FAST
@given(digraphs())
def test_is_strongly_connected_matches_networkx(A):
    assert comm.is_strongly_connected(A) == nx.is_strongly_connected(_to_networkx(A))


def test_is_strongly_connected_batched_and_ring():
    rng = np.random.default_rng(0)
    A = comm.ring_with_chords(8, rng)
    B = A.copy()
    B[:, 0] = 0.0  # nobody hears robot 0
    out = comm.is_strongly_connected(np.stack([A, B]))
    np.testing.assert_array_equal(out, [True, False])
    assert comm.is_strongly_connected(np.zeros((1, 1)))
    assert isinstance(comm.is_strongly_connected(A), bool)


@pytest.mark.parametrize("n", [1, 2, 5, 17, comm.STRONG_CLOSURE_MAX_N, 90])
def test_is_strongly_connected_squaring_and_scipy_paths_match_networkx(n):
    """Both paths (boolean squaring up to STRONG_CLOSURE_MAX_N robots, one block-diagonal
    scipy call above) on a batch of sparse random digraphs, some of them strongly connected."""
    rng = np.random.default_rng(n)
    p = min(1.0, 1.3 * np.log(max(n, 2)) / max(n - 1, 1))  # near the connectivity threshold
    A = (rng.random((12, n, n)) < p).astype(float)
    A[:, np.arange(n), np.arange(n)] = 0
    A[0] = comm.ring_with_chords(n, rng)  # one strongly connected graph for sure
    truth = [nx.is_strongly_connected(_to_networkx(a)) for a in A]
    out = comm.is_strongly_connected(A)
    np.testing.assert_array_equal(out, truth)
    assert out.shape == (12,) and out[0]
    assert n < 5 or not out.all()  # both answers occur
    np.testing.assert_array_equal(comm.is_strongly_connected(A.reshape(3, 4, n, n)),
                                  np.reshape(truth, (3, 4)))


@pytest.mark.parametrize("n", [2, 6, 20])
def test_left_perron_vector(n):
    A = comm.ring_with_chords(n, np.random.default_rng(n))
    gamma = comm.left_perron_vector(A)
    assert gamma.sum() == pytest.approx(1.0)
    assert np.all(gamma > 0)
    np.testing.assert_allclose(gamma @ laplacian(A), 0.0, atol=1e-12)
    P = np.eye(n) - comm.resolve_epsilon(A) * laplacian(A)
    np.testing.assert_allclose(comm.left_perron_vector(P, kind="perron"), gamma, atol=1e-12)
    with pytest.raises(ValueError, match="kind"):
        comm.left_perron_vector(A, kind="laplacian")


def test_ring_with_chords_properties():
    A = comm.ring_with_chords(20, np.random.default_rng(0))
    assert comm.is_strongly_connected(A)
    assert np.all(np.diagonal(A) == 0)
    w = A[A > 0]
    assert w.min() >= 0.1 and w.max() <= 1.0
    assert np.all(A[np.arange(20), np.arange(-1, 19)] > 0)  # i hears i - 1
    with pytest.raises(ValueError, match="n must"):
        comm.ring_with_chords(0, np.random.default_rng(0))
