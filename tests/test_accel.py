"""The compiled perception kernels equal the dense numpy reference path exactly."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm_marl
from swarm_marl.core import accel
from swarm_marl.core.context import LocalGraph
from swarm_marl.core.metrics import collision_pairs, min_pairwise_distance

pytestmark = pytest.mark.skipif(not accel.AVAILABLE, reason="numba (the 'fast' extra) not installed")


def reference(pos, alive, r, k, cd):
    with accel.use_backend("numpy"):
        g = LocalGraph(pos, alive, r, k, collision_distance=cd)
    assert not g.compiled
    return {"nb_idx": g.nb_idx, "nb_mask": g.nb_mask, "nb_dist": g.nb_dist, "degree": g.degree,
            "components": g.components, "labels": g.component_labels,
            "min_distance": min_pairwise_distance(g.dist, alive),
            "collisions": collision_pairs(g.dist, alive, cd)}


def assert_same(out, ref):
    for key, val in ref.items():
        np.testing.assert_array_equal(out[key], val, err_msg=key)


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(b=st.integers(1, 3), n=st.integers(1, 40), d=st.sampled_from([2, 3]),
       k_frac=st.floats(0, 1), grid=st.booleans(), dead=st.floats(0, 0.5),
       seed=st.integers(0, 2**31 - 1))
def test_perceive_equals_reference(b, n, d, k_frac, grid, dead, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-5, 5, (b, n, d))
    if grid:  # integer lattice: exact distance ties and distances exactly equal to r
        pos = np.round(pos)
    alive = rng.random((b, n)) >= dead
    k = int(round(k_frac * (n - 1)))
    ref = reference(pos, alive, 2.0, k, 0.5)
    for cells in (False, True):
        assert_same(accel.perceive(pos, alive, 2.0, k, 0.5, cells=cells), ref)


def test_cell_list_on_a_large_swarm_equals_reference():
    rng = np.random.default_rng(1)
    n = 2500
    pos = rng.uniform(-40, 40, (1, n, 2))
    pos[0, 7] = pos[0, 3]  # coincident robots
    alive = rng.random((1, n)) > 0.02
    out = accel.perceive(pos, alive, 3.0, 16, 0.3, cells=True)
    assert_same(out, reference(pos, alive, 3.0, 16, 0.3))


def test_sparse_lambda2_on_large_swarm_matches_dense():
    from swarm_marl.core.graphs import algebraic_connectivity, connected_components

    rng = np.random.default_rng(2)
    n = 600
    pos = rng.uniform(-12, 12, (1, n, 2))
    alive = np.ones((1, n), bool)
    g = LocalGraph(pos, alive, 3.0, 8)
    with accel.use_backend("numpy"):
        ref = LocalGraph(pos, alive, 3.0, 8)
    assert g.compiled and not ref.compiled
    if int(ref.components[0]) == 1:
        dense = np.linalg.eigvalsh(np.diag(ref.adj[0].sum(1)) - ref.adj[0].astype(float))[1]
        np.testing.assert_allclose(g.lambda2, dense, rtol=1e-7, atol=1e-9)
    else:
        assert g.lambda2[0] == 0.0
    comps, _ = connected_components(ref.adj)
    np.testing.assert_array_equal(algebraic_connectivity(ref.adj, comps) > 0, comps == 1)


@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_env_trajectories_identical_on_both_backends(name):
    def run():
        env = swarm_marl.parallel_env(name, n_agents=12, max_cycles=80)
        obs, _ = env.reset(seed=5)
        space = env.action_space("agent_0")
        space.seed(5)
        out = [obs]
        while env.agents:
            step = env.step({a: space.sample() for a in env.agents})
            out.append(step)
        return out, env.positions

    fast, pos_fast = run()
    with accel.use_backend("numpy"):
        slow, pos_slow = run()
    np.testing.assert_array_equal(pos_fast, pos_slow)
    from gymnasium.utils.env_checker import data_equivalence

    assert data_equivalence(fast, slow)


def test_min_distance_beyond_the_radius_on_the_cell_list():
    # the closest pair (1.1 apart) lies in cells two apart; the pair in one cell is 1.338 apart
    pos = np.array([[[0.5, 1.4], [1.49, 0.5], [2.59, 0.5]]])
    alive = np.ones((1, 3), bool)
    for cells in (False, True):
        out = accel.perceive(pos, alive, 1.0, 2, 0.25, cells=cells)
        np.testing.assert_allclose(out["min_distance"], [1.1], rtol=1e-12)
    assert_same(accel.perceive(pos, alive, 1.0, 2, 0.25, cells=True), reference(pos, alive, 1.0, 2, 0.25))


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(b=st.integers(1, 3), n=st.integers(1, 30), d=st.sampled_from([1, 2, 3]),
       spacing=st.floats(1, 2), dead=st.floats(0, 0.5), seed=st.integers(0, 2**31 - 1))
def test_cell_list_equals_all_pairs_on_fragmented_swarms(b, n, d, spacing, dead, seed):
    # robots on random sites of a lattice 1 to 2 r apart, jittered by up to r / 2: swarms with
    # few or no edges, whose closest pair is often farther than r and in cells that are not
    # neighbours
    rng = np.random.default_rng(seed)
    side = int(np.ceil((2 * n) ** (1 / d)))
    pos = np.empty((b, n, d))
    for s in range(b):
        sites = np.unravel_index(rng.permutation(side**d)[:n], (side,) * d)
        pos[s] = np.stack(sites, -1) * spacing + rng.uniform(0, 0.5, (n, d))
    alive = rng.random((b, n)) >= dead
    k = min(3, n - 1)
    cell = accel.perceive(pos, alive, 1.0, k, 0.5, cells=True)
    assert_same(cell, accel.perceive(pos, alive, 1.0, k, 0.5, cells=False))
    assert_same(cell, reference(pos, alive, 1.0, k, 0.5))
