"""Proximity-graph kernels (Sec. 3.1, Eq. 3.1.2; docs/theory.md §3.1) against slow references.

Every kernel is checked against a double loop or networkx/numpy, and batched calls against
per-swarm calls.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_marl.core import (
    LocalGraph,
    algebraic_connectivity,
    connected_components,
    degree,
    laplacian,
    num_edges,
    pairwise_distances,
    proximity_adjacency,
)
from swarm_marl.core import graphs as G

FAST = settings(max_examples=40, deadline=None, derandomize=True, database=None)


@st.composite
def grid_swarms(draw, max_n: int = 9, max_b: int = 3):
    """Integer positions, so distances equal to an integer radius occur exactly."""
    b = draw(st.integers(1, max_b))
    n = draw(st.integers(1, max_n))
    d = draw(st.sampled_from([2, 3]))
    return draw(arrays(np.float64, (b, n, d), elements=st.integers(-3, 3).map(float)))


@st.composite
def sym_adjacency(draw, max_n: int = 9, max_b: int = 3, weighted: bool = False):
    """Random symmetric adjacencies ``(B, N, N)`` with empty diagonals, any connectivity."""
    b = draw(st.integers(1, max_b))
    n = draw(st.integers(1, max_n))
    p = draw(st.sampled_from([0.15, 0.35, 0.7]))
    seed = draw(st.integers(0, 2**32 - 1))
    gen = np.random.default_rng(seed)
    upper = np.triu(gen.random((b, n, n)) < p, 1)
    adj = upper | np.swapaxes(upper, -1, -2)
    if weighted:
        w = np.triu(gen.uniform(0.1, 2.0, (b, n, n)), 1)
        return np.where(adj, w + np.swapaxes(w, -1, -2), 0.0)
    return adj


def _to_nx(adj: np.ndarray, nodes=None) -> nx.Graph:
    g = nx.Graph()
    n = adj.shape[0]
    nodes = range(n) if nodes is None else nodes
    g.add_nodes_from(nodes)
    g.add_edges_from((i, j) for i in nodes for j in nodes if i < j and adj[i, j])
    return g


def per_swarm(fn, x):
    outs = [fn(x[i:i + 1]) for i in range(x.shape[0])]
    if isinstance(outs[0], tuple):
        return tuple(np.concatenate([o[k] for o in outs]) for k in range(len(outs[0])))
    return np.concatenate(outs)


# ----------------------------------------------------------------------- proximity graph


@FAST
@given(grid_swarms(), st.sampled_from([0.5, 1.0, 2.0, 3.0]), st.integers(0, 2**32 - 1))
def test_proximity_adjacency_matches_double_loop(pos, r, seed):
    """Edge iff ||x_i - x_j|| <= r (non-strict), no self loops, dead robots have no edges."""
    alive = np.random.default_rng(seed).random(pos.shape[:2]) < 0.8
    dist = pairwise_distances(pos)
    for mask in (None, alive):
        adj = proximity_adjacency(dist.copy(), r, mask)
        assert adj.dtype == bool and adj.shape == dist.shape
        b, n = pos.shape[:2]
        for q in range(b):
            for i in range(n):
                for j in range(n):
                    d2 = float(((pos[q, i] - pos[q, j]) ** 2).sum())  # exact on the grid
                    want = i != j and d2 <= r * r
                    if mask is not None:
                        want = want and bool(mask[q, i]) and bool(mask[q, j])
                    assert adj[q, i, j] == want
        np.testing.assert_array_equal(adj, np.swapaxes(adj, -1, -2))
        got = per_swarm(lambda d_: proximity_adjacency(d_, r), dist)
        np.testing.assert_array_equal(got, proximity_adjacency(dist, r))


def test_proximity_adjacency_exactly_at_radius():
    pos = np.array([[[0.0, 0.0], [3.0, 4.0], [3.0, 4.0 + 1e-12]]])
    adj = proximity_adjacency(pairwise_distances(pos), 5.0)
    assert adj[0, 0, 1] and adj[0, 1, 0]       # exactly r: visible
    assert not adj[0, 0, 2]                    # just beyond r: not visible
    assert not adj[0].diagonal().any()


@FAST
@given(sym_adjacency(weighted=True))
def test_degree_laplacian_num_edges_match_references(w):
    adj = w != 0
    b, n, _ = w.shape
    for a in (adj, w):
        deg = degree(a)
        lap = laplacian(a)
        for q in range(b):
            for i in range(n):
                assert deg[q, i] == pytest.approx(sum(float(a[q, i, j]) for j in range(n)))
                for j in range(n):
                    want = deg[q, i] if i == j else -float(a[q, i, j])
                    assert lap[q, i, j] == pytest.approx(want)
        np.testing.assert_allclose(lap.sum(axis=-1), 0.0, atol=1e-12)  # rows sum to zero
        np.testing.assert_array_equal(lap, np.swapaxes(lap, -1, -2))  # symmetric adj
        assert np.all(np.linalg.eigvalsh(lap) >= -1e-9)                # PSD
        np.testing.assert_array_equal(per_swarm(laplacian, a), lap)
    ne = num_edges(adj)
    assert ne.dtype.kind == "i"
    for q in range(b):
        assert ne[q] == sum(bool(adj[q, i, j]) for i in range(n) for j in range(i + 1, n))
    np.testing.assert_allclose(num_edges(w), np.triu(w, 1).sum(axis=(-2, -1)))


# ------------------------------------------------------------------ connected components


def _labels_ref(adj, alive):
    n = adj.shape[0]
    live = [i for i in range(n) if alive[i]]
    g = _to_nx(adj, live)
    labels = np.full(n, -1)
    comps = list(nx.connected_components(g))
    for comp in comps:
        labels[list(comp)] = min(comp)
    return len(comps), labels


@FAST
@given(sym_adjacency(), st.integers(0, 2**32 - 1))
def test_connected_components_match_networkx(adj, seed):
    b, n, _ = adj.shape
    alive = np.random.default_rng(seed).random((b, n)) < 0.75
    count, labels = connected_components(adj)
    assert count.shape == (b,) and labels.shape == (b, n) and count.dtype == np.int64
    for q in range(b):
        c, lab = _labels_ref(adj[q], np.ones(n, bool))
        assert count[q] == c
        np.testing.assert_array_equal(labels[q], lab)
    got = per_swarm(connected_components, adj)
    np.testing.assert_array_equal(got[0], count)
    np.testing.assert_array_equal(got[1], labels)
    # alive mask with the adjacency masked as the proximity graph does (dead: no edges)
    masked = adj & alive[:, :, None] & alive[:, None, :]
    count, labels = connected_components(masked, alive)
    for q in range(b):
        c, lab = _labels_ref(masked[q], alive[q])
        assert count[q] == c
        np.testing.assert_array_equal(labels[q], lab)


def test_connected_components_ignore_dead_robots_edges():
    """The components of the swarm are those of the graph induced by the alive robots."""
    adj = np.zeros((1, 3, 3), bool)
    adj[0, 0, 1] = adj[0, 1, 0] = adj[0, 0, 2] = adj[0, 2, 0] = True   # 1 - 0 - 2
    alive = np.array([[False, True, True]])
    count, labels = connected_components(adj, alive)
    assert count[0] == 2
    np.testing.assert_array_equal(labels[0], [-1, 1, 2])


def test_connected_components_edge_cases():
    count, labels = connected_components(np.zeros((2, 1, 1), bool))
    np.testing.assert_array_equal(count, [1, 1])
    np.testing.assert_array_equal(labels, [[0], [0]])
    count, labels = connected_components(np.zeros((1, 4, 4), bool), np.zeros((1, 4), bool))
    assert count[0] == 0 and np.all(labels == -1)
    # a single leading batch axis or none
    adj = np.zeros((3, 3), bool)
    adj[0, 2] = adj[2, 0] = True
    count, labels = connected_components(adj)
    assert count.shape == () and count == 2
    np.testing.assert_array_equal(labels, [0, 1, 0])


# --------------------------------------------------------------- algebraic connectivity


@FAST
@given(sym_adjacency(weighted=True))
def test_algebraic_connectivity_matches_eigvalsh(w):
    b, n, _ = w.shape
    for a in (w != 0, w):
        lam = algebraic_connectivity(a)
        assert lam.shape == (b,)
        count, _ = connected_components(a != 0)
        for q in range(b):
            connected = _to_nx(a[q] != 0).number_of_nodes() > 0 and nx.is_connected(
                _to_nx(a[q] != 0))
            if n < 2:
                assert lam[q] == 0.0
                continue
            ref = np.sort(np.linalg.eigvalsh(np.diag(a[q].sum(1)) - a[q].astype(float)))[1]
            if connected:
                assert lam[q] == pytest.approx(ref, rel=1e-9, abs=1e-9)
                assert lam[q] > 1e-9                            # > 0 iff connected
            else:
                assert lam[q] == 0.0                           # exactly 0 when disconnected
                assert abs(ref) < 1e-9
        np.testing.assert_allclose(algebraic_connectivity(a, count), lam)
        np.testing.assert_allclose(per_swarm(algebraic_connectivity, a), lam, rtol=1e-12)


def test_algebraic_connectivity_known_answers():
    # complete graph K_n: λ2 = n; path P_n: 2(1 - cos(π/n)); single robot and empty graph: 0
    n = 6
    kn = ~np.eye(n, dtype=bool)
    assert algebraic_connectivity(kn) == pytest.approx(n)
    path = np.zeros((n, n), bool)
    path[np.arange(n - 1), np.arange(1, n)] = True
    path |= path.T
    assert algebraic_connectivity(path) == pytest.approx(2 * (1 - np.cos(np.pi / n)))
    assert algebraic_connectivity(np.zeros((1, 1), bool)) == 0.0
    assert algebraic_connectivity(np.zeros((5, 5), bool)) == 0.0


def test_algebraic_connectivity_sparse_path_for_large_swarms():
    """Above DENSE_EIG_MAX_N robots the Lanczos path agrees with the dense eigen-solver."""
    n = G.DENSE_EIG_MAX_N + 30
    ring = np.zeros((n, n), bool)
    i = np.arange(n)
    ring[i, (i + 1) % n] = True
    ring |= ring.T
    assert algebraic_connectivity(ring) == pytest.approx(2 * (1 - np.cos(2 * np.pi / n)),
                                                         rel=1e-6)
    pos = np.random.default_rng(3).uniform(0, 10, (n, 2))
    adj = proximity_adjacency(pairwise_distances(pos), 1.6)
    count, _ = connected_components(adj)
    assert count == 1
    ref = np.sort(np.linalg.eigvalsh(laplacian(adj)))[1]
    assert algebraic_connectivity(adj) == pytest.approx(ref, rel=1e-6)
    two = np.stack([ring, ring & ~np.eye(n, k=1, dtype=bool) & ~np.eye(n, k=-1, dtype=bool)])
    lam = algebraic_connectivity(two)
    assert lam[0] > 0 and lam[1] == 0.0


# ----------------------------------------------------------------------------- LocalGraph


def test_local_graph_is_consistent_with_the_kernels(rng):
    pos = rng.uniform(-3, 3, (3, 9, 2))
    alive = np.ones((3, 9), bool)
    g = LocalGraph(pos, alive, 2.0, 4)
    dist = pairwise_distances(pos)
    adj = proximity_adjacency(dist, 2.0)
    np.testing.assert_array_equal(g.dist, dist)
    np.testing.assert_array_equal(g.adj, adj)
    np.testing.assert_array_equal(g.degree, adj.sum(-1))
    np.testing.assert_array_equal(g.components, connected_components(adj)[0])
    np.testing.assert_allclose(g.lambda2, algebraic_connectivity(adj))
    assert g.nb_idx.shape == (3, 9, 4)


def test_local_graph_lambda2_over_alive_robots():
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [50.0, 0.0]]])
    alive = np.array([[True, True, True, False]])
    g = LocalGraph(pos, alive, 1.5, 3)
    assert g.components[0] == 1
    # alive robots form the path P_3: λ2 = 1
    assert g.lambda2[0] == pytest.approx(1.0)
