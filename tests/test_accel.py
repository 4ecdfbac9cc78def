"""The compiled perception kernels equal the dense numpy reference path exactly."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm_marl
from swarm_marl.core import accel
from swarm_marl.core.context import LocalGraph
from swarm_marl.core.faults import FieldOfView, field_of_view_mask
from swarm_marl.core.metrics import collision_pairs, min_pairwise_distance
from swarm_marl.scenarios import make_scenario

pytestmark = pytest.mark.skipif(not accel.AVAILABLE, reason="numba (the 'fast' extra) not installed")


def reference(pos, alive, r, k, cd, visible=None):
    g = LocalGraph(pos, alive, r, k, visible, collision_distance=cd, backend="numpy")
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


def large_swarm(seed, n, half, twin, of):
    """One swarm of ``n`` robots uniform in ``[-half, half]^2``, robot ``twin`` on robot ``of``
    (coincident robots), about 2% dead; returns ``(rng, pos, alive)``."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-half, half, (1, n, 2))
    pos[0, twin] = pos[0, of]
    alive = rng.random((1, n)) > 0.02
    return rng, pos, alive


def test_cell_list_on_a_large_swarm_equals_reference():
    _, pos, alive = large_swarm(1, 2500, 40, twin=7, of=3)
    out = accel.perceive(pos, alive, 3.0, 16, 0.3, cells=True)
    assert_same(out, reference(pos, alive, 3.0, 16, 0.3))


def test_sparse_lambda2_on_large_swarm_matches_dense():
    from swarm_marl.core.graphs import algebraic_connectivity, connected_components

    rng = np.random.default_rng(2)
    n = 600
    pos = rng.uniform(-12, 12, (1, n, 2))
    alive = np.ones((1, n), bool)
    g = LocalGraph(pos, alive, 3.0, 8, backend="numba")
    ref = LocalGraph(pos, alive, 3.0, 8, backend="numpy")
    assert g.compiled and not ref.compiled
    if int(ref.components[0]) == 1:
        dense = np.linalg.eigvalsh(np.diag(ref.adj[0].sum(1)) - ref.adj[0].astype(float))[1]
        np.testing.assert_allclose(g.lambda2, dense, rtol=1e-7, atol=1e-9)
    else:
        assert g.lambda2[0] == 0.0
    comps, _ = connected_components(ref.adj)
    np.testing.assert_array_equal(algebraic_connectivity(ref.adj, comps) > 0, comps == 1)


#: every fault option, alone and together (the rollouts compared on both backends)
FAULT_OPTIONS = {
    "none": None,
    "stop": {"failure_rate": 0.05},
    "drift": {"failure_rate": 0.05, "failure_mode": "drift"},
    "position_noise": {"position_noise": 0.1},
    "range_noise": {"range_noise_db": 6.0},
    "field_of_view": {"field_of_view": 1.0},
    "actuation_noise": {"actuation_noise": 0.3},
    "dead_band": {"min_speed": 0.4},
    "all": {"failure_rate": 0.03, "failure_mode": "drift", "position_noise": 0.05,
            "range_noise_db": 3.0, "field_of_view": 2.0, "actuation_noise": 0.2, "min_speed": 0.1},
}


@pytest.mark.parametrize("faults", ["none", "all"])
@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_env_trajectories_identical_on_both_backends(name, faults):
    def run(backend):
        env = swarm_marl.parallel_env(name, n_agents=12, max_cycles=80, backend=backend,
                                      faults=FAULT_OPTIONS[faults])
        assert env.scenario.backend == backend
        obs, _ = env.reset(seed=5)
        space = env.action_space("agent_0")
        space.seed(5)
        out = [obs]
        while env.agents:
            step = env.step({a: space.sample() for a in env.agents})
            out.append(step)
        return out, env.positions

    fast, pos_fast = run("numba")
    slow, pos_slow = run("numpy")
    np.testing.assert_array_equal(pos_fast, pos_slow)
    from gymnasium.utils.env_checker import data_equivalence

    assert data_equivalence(fast, slow)


@pytest.mark.parametrize("faults", sorted(FAULT_OPTIONS))
@pytest.mark.parametrize("name", swarm_marl.scenario_names())
def test_batched_steps_identical_on_both_backends(name, faults):
    """``Scenario.step`` on 3 swarms: states, packed observations, rewards, terms, metrics and
    graphs bit for bit, for each fault option."""
    dims = (2,) if name == "path_following" else (2, 3)
    for d in dims:
        runs = []
        for backend in ("numba", "numpy"):
            sc = make_scenario(name, n_agents=8, dim=d, max_cycles=100, backend=backend,
                               faults=FAULT_OPTIONS[faults])
            rng, act_rng = np.random.default_rng(0), np.random.default_rng(1)
            state, graph, obs = sc.reset(rng, 3)
            assert graph.compiled == (backend == "numba")
            out = [obs.flat]
            lo, hi = sc.action_bounds()
            for _ in range(25):
                res = sc.step(state, act_rng.uniform(lo, hi, (3, 8, sc.action_size)), rng)
                state = res.state
                assert type(res.obs).__name__ == "ObsFields" and res.obs.flat.dtype == np.float32
                out += [state.pos, state.vel, state.alive, res.obs.flat, res.reward,
                        res.terminated, res.saturated, res.graph.nb_idx, res.graph.degree,
                        *res.terms.values(), *res.metrics.values(), *state.extras.values()]
            runs.append(out)
        assert len(runs[0]) == len(runs[1])
        for a, b in zip(*runs, strict=True):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype


def fov_reference(pos, alive, r, k, cd, heading, width):
    """The dense path with an explicit cone mask, the same one the compiled kernel tests."""
    return reference(pos, alive, r, k, cd, field_of_view_mask(pos, heading, width))


def random_headings(rng, b, n, d):
    h = rng.normal(size=(b, n, d))
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


@settings(max_examples=50, deadline=None, derandomize=True, database=None)
@given(b=st.integers(1, 3), n=st.integers(1, 40), d=st.sampled_from([2, 3]),
       k_frac=st.floats(0, 1), grid=st.booleans(), dead=st.floats(0, 0.5),
       width=st.sampled_from([1e-6, 0.5, 1.0, math.pi / 2, math.pi, 4.0, 2 * math.pi - 1e-9]),
       axis_headings=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_field_of_view_in_the_compiled_kernel_equals_reference(b, n, d, k_frac, grid, dead, width,
                                                               axis_headings, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-5, 5, (b, n, d))
    if grid:  # lattice: robots exactly on a cone's edge (width π/2, π) and distance ties
        pos = np.round(pos)
    alive = rng.random((b, n)) >= dead
    if axis_headings:  # e_1 (the heading at reset) and other axis directions
        heading = np.eye(d)[rng.integers(0, d, (b, n))] * rng.choice([-1.0, 1.0], (b, n, 1))
    else:
        heading = random_headings(rng, b, n, d)
    k = int(round(k_frac * (n - 1)))
    fov = FieldOfView(heading, width)
    ref = fov_reference(pos, alive, 2.0, k, 0.5, heading, width)
    for cells in (False, True):
        out = accel.perceive(pos, alive, 2.0, k, 0.5, cells=cells, heading=heading,
                             cos_min=fov.cos_min)
        assert_same(out, ref)
    # through LocalGraph: the compiled path is kept, and its lazy `sensed` is the reference's
    g = LocalGraph(pos, alive, 2.0, k, fov, collision_distance=0.5, backend="numba")
    slow = LocalGraph(pos, alive, 2.0, k, fov, collision_distance=0.5, backend="numpy")
    assert g.compiled and not slow.compiled
    assert_same({"nb_idx": g.nb_idx, "nb_mask": g.nb_mask, "nb_dist": g.nb_dist,
                 "degree": g.degree, "components": g.components, "labels": g.component_labels,
                 "min_distance": g.min_distance, "collisions": g.collisions}, ref)
    np.testing.assert_array_equal(g.sensed, slow.sensed)
    np.testing.assert_array_equal(g.adj, slow.adj)  # the true, symmetric graph
    np.testing.assert_array_equal(g.degree, g.sensed.sum(-1))


def test_field_of_view_on_a_large_swarm_cell_list_equals_reference():
    rng, pos, alive = large_swarm(4, 1500, 30, twin=9, of=4)
    heading = random_headings(rng, 1, 1500, 2)
    fov = FieldOfView(heading, 1.5)
    out = accel.perceive(pos, alive, 3.0, 16, 0.3, cells=True, heading=heading,
                         cos_min=fov.cos_min)
    assert_same(out, fov_reference(pos, alive, 3.0, 16, 0.3, heading, 1.5))
    assert not np.array_equal(out["degree"], accel.perceive(pos, alive, 3.0, 16, 0.3)["degree"])


def test_full_cone_changes_nothing():
    rng = np.random.default_rng(5)
    pos = rng.uniform(-4, 4, (2, 30, 3))
    alive = np.ones((2, 30), bool)
    heading = random_headings(rng, 2, 30, 3)
    assert_same(accel.perceive(pos, alive, 2.0, 6, 0.5, heading=heading,
                               cos_min=FieldOfView(heading, 2 * math.pi).cos_min),
                accel.perceive(pos, alive, 2.0, 6, 0.5))


def test_a_dense_visible_mask_takes_the_numpy_path():
    rng = np.random.default_rng(6)
    pos = rng.uniform(-3, 3, (1, 10, 2))
    alive = np.ones((1, 10), bool)
    mask = rng.random((1, 10, 10)) < 0.5
    g = LocalGraph(pos, alive, 2.0, 4, mask, backend="numba")
    assert not g.compiled
    np.testing.assert_array_equal(g.degree, (g.adj & mask).sum(-1))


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


def test_parallel_and_serial_kernels_are_bit_identical(monkeypatch):
    """The thresholds only pick a kernel: forcing every call parallel changes no value."""
    rng = np.random.default_rng(5)
    sc = make_scenario("aggregation", n_agents=12)
    state, _, _ = sc.reset(rng, 6)
    act = rng.uniform(-1, 1, (6, 12, 2))
    serial = sc.step(state, act)
    monkeypatch.setattr(accel, "PARALLEL_MIN_PAIRS", 0)
    parallel = sc.step(state, act)
    np.testing.assert_array_equal(serial.obs.flat, parallel.obs.flat)
    np.testing.assert_array_equal(serial.reward, parallel.reward)
    for key in ("nb_idx", "nb_mask", "nb_dist", "degree"):
        np.testing.assert_array_equal(getattr(serial.graph, key), getattr(parallel.graph, key))
    for key, value in serial.metrics.items():
        np.testing.assert_array_equal(value, parallel.metrics[key])


@pytest.mark.parametrize("family", ["exponential", "inverse_square"])
@pytest.mark.parametrize("k", [0, 1, 5, 7, 8, 9, 15, 16, 17, 33, 128])
def test_common_terms_equal_the_numpy_terms_bit_for_bit(family, k):
    """The fused cohesion/collision/isolation kernel gives the numpy terms' bytes (numpy's
    pairwise summation included), with empty slots, clipped pairs and collisions."""
    from swarm_marl.core import rewards as R
    from swarm_marl.core.interactions import make_interaction

    rng = np.random.default_rng(k)
    inter = make_interaction({"family": family})
    nd = rng.uniform(0.0, 3.0, (4, 6, k))
    nd[..., ::3] = rng.uniform(0.0, 0.3, nd[..., ::3].shape)  # collisions and clipped pairs
    nm = rng.uniform(size=(4, 6, k)) < 0.7
    nm[0, 0] = False  # a robot that sees nobody
    nd[~nm] = 0.0
    scale = R.cohesion_scale(inter, 3.0)
    got = accel.common_terms(inter.potential(nd), nd, nm, scale, R.COHESION_CLIP, 0.25)
    want = (R.cohesion_term(nd, nm, inter, 3.0, scale), R.collision_term(nd, nm, 0.25),
            R.isolation_term(nm))
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype and g.shape == w.shape
        assert g.tobytes() == w.tobytes()
    assert (got[2][0, 0], got[0][0, 0]) == (-1.0, 0.0)


def test_common_terms_refuse_more_slots_than_the_replicated_summation():
    k = accel.COMMON_TERMS_MAX_K + 1
    z = np.zeros((1, 1, k))
    with pytest.raises(ValueError, match="at most"):
        accel.common_terms(z, z, z.astype(bool), (0.0, 1.0), 2.0, 0.25)


@pytest.mark.parametrize("n", [50, 64, 80])
@pytest.mark.parametrize("k_frac", [0.1, 0.5, 1.0])
def test_ranked_and_inserted_neighbour_slots_equal_reference(n, k_frac):
    """A robot sees up to RANK_MAX candidates ranked directly, more are inserted into the top-K
    list: dense swarms with exact ties (a lattice) and some dead robots straddle the switch."""
    rng = np.random.default_rng(n)
    pos = np.round(rng.uniform(-2.5, 2.5, (3, n, 2)) * 2) / 2  # dense, with exact ties
    alive = rng.random((3, n)) > 0.05
    k = max(1, int(round(k_frac * (n - 1))))
    degree = reference(pos, alive, 2.5, k, 0.3)["degree"]
    assert degree.max() > accel.RANK_MAX >= degree[alive].min()
    assert_same(accel.perceive(pos, alive, 2.5, k, 0.3, cells=False),
                reference(pos, alive, 2.5, k, 0.3))
    fov = FieldOfView(random_headings(rng, 3, n, 2), math.pi / 2)
    assert_same(accel.perceive(pos, alive, 2.5, k, 0.3, cells=False, heading=fov.heading,
                               cos_min=fov.cos_min),
                fov_reference(pos, alive, 2.5, k, 0.3, fov.heading, math.pi / 2))
