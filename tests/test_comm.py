"""Tests of swarm_marl.core.comm: link models, Laplacian, Perron matrix, references."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_marl.core import comm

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


@st.composite
def adjacencies(draw, max_n: int = 8):
    """Random weighted digraphs, any connectivity, weights in [0.1, 1]."""
    n = draw(st.integers(1, max_n))
    support = draw(arrays(np.bool_, (n, n)))
    weights = draw(arrays(np.float64, (n, n), elements=st.floats(0.1, 1.0)))
    A = np.where(support, weights, 0.0)
    np.fill_diagonal(A, 0.0)
    return A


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


def test_path_loss_without_shadowing_is_range_graph_of_nominal_range():
    pos = np.random.default_rng(0).uniform(0, 80, size=(30, 2))
    tx = np.random.default_rng(1).uniform(-5, 5, size=30)
    ranges = comm.nominal_range(tx)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    assert np.all(np.abs(dist - ranges[None]) > 1e-6)
    A = comm.path_loss_adjacency(pos, None, tx_power_dbm=tx, shadowing_std_db=0.0)
    np.testing.assert_array_equal(A, comm.range_adjacency(pos, ranges))
    assert np.any(A != A.T)  # heterogeneous transmit powers give one-way links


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


# --------------------------------------------------------------------------- Laplacian, Perron


@FAST
@given(adjacencies())
def test_laplacian_rows_sum_to_zero_and_match_loop(A):
    L = comm.laplacian(A)
    np.testing.assert_allclose(L.sum(axis=1), 0.0, atol=1e-12)
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            expected = sum(A[i]) if i == j else -A[i, j]
            assert L[i, j] == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(comm.in_degree(A), A.sum(axis=1))
    assert comm.max_in_degree(A) == pytest.approx(A.sum(axis=1).max())


@FAST
@given(adjacencies(), st.floats(0.01, 0.999))
def test_perron_matrix_row_stochastic_nonnegative(A, fraction):
    d_max = A.sum(axis=1).max()
    eps = fraction / d_max if d_max > 0 else fraction
    for P in (comm.perron_matrix(A, eps), comm.perron_matrix(A)):
        np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(P >= 0)
        assert np.all(np.diagonal(P) > 0)


def test_default_epsilon_and_empty_graph():
    A = comm.ring_with_chords(6, np.random.default_rng(1))
    assert comm.default_epsilon(A) == pytest.approx(0.9 / A.sum(axis=1).max())
    empty = np.zeros((4, 4))
    assert comm.default_epsilon(empty) == comm.EMPTY_GRAPH_EPSILON
    np.testing.assert_array_equal(comm.perron_matrix(empty), np.eye(4))
    np.testing.assert_array_equal(comm.perron_matrix(empty, 7.0), np.eye(4))
    stack = np.stack([A, 2 * A])
    np.testing.assert_allclose(comm.default_epsilon(stack), [0.9, 0.45] / A.sum(1).max())
    np.testing.assert_allclose(comm.perron_matrix(stack)[1], comm.perron_matrix(2 * A))


@pytest.mark.parametrize("factor", [1.0, 1.5, 0.0, -0.1, np.nan])
def test_perron_matrix_rejects_epsilon_outside_open_interval(factor):
    A = comm.ring_with_chords(6, np.random.default_rng(1))
    eps = factor / A.sum(axis=1).max()
    with pytest.raises(ValueError, match=r"epsilon must satisfy 0 < epsilon < 1/d_max"):
        comm.perron_matrix(A, eps)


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
    for fn in (comm.laplacian, comm.in_degree, comm.perron_matrix, comm.is_strongly_connected):
        with pytest.raises(ValueError, match=rf"A must .*{match}|A .*{match}"):
            fn(bad)


# --------------------------------------------------------------------------- references


@FAST
@given(adjacencies())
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


@pytest.mark.parametrize("n", [2, 6, 20])
def test_left_perron_vector(n):
    A = comm.ring_with_chords(n, np.random.default_rng(n))
    gamma = comm.left_perron_vector(A)
    assert gamma.sum() == pytest.approx(1.0)
    assert np.all(gamma > 0)
    np.testing.assert_allclose(gamma @ comm.laplacian(A), 0.0, atol=1e-12)
    P = comm.perron_matrix(A)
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
