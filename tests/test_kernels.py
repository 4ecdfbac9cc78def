"""Core kernels against slow double-loop references, and batched against per-swarm calls.

Covers geometry, interactions (docs/theory.md §3.1, §11.1-§11.2), saturation (Eq. 4.1.1), neighbour
selection, reward terms and metrics. Graph kernels are in ``test_graphs.py``, obstacle
kernels in ``test_obstacles_kernels.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_marl.core import (
    Interaction,
    barycenter,
    deviations,
    gather_relative,
    integrate,
    interaction_forces,
    make_interaction,
    pairwise_displacements,
    pairwise_distances,
    proximity_adjacency,
    saturate,
    select_neighbors,
    smooth_saturation,
    velocity_to_action,
)
from swarm_marl.core import metrics as M
from swarm_marl.core import rewards as R

FAST = settings(max_examples=40, deadline=None, derandomize=True, database=None)

coords = st.floats(-10, 10, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def swarms(draw, min_n: int = 1, max_n: int = 7, max_b: int = 3, grid: bool = False):
    """Batched positions ``(B, N, d)``; ``grid`` draws integer coordinates (many exact ties)."""
    b = draw(st.integers(1, max_b))
    n = draw(st.integers(min_n, max_n))
    d = draw(st.sampled_from([2, 3]))
    elements = st.integers(-3, 3).map(float) if grid else coords
    return draw(arrays(np.float64, (b, n, d), elements=elements))


@st.composite
def random_swarms(draw, min_n: int = 1, max_n: int = 7, max_b: int = 3):
    """Batched positions from a seeded uniform draw: no exact ties or coincidences."""
    b = draw(st.integers(1, max_b))
    n = draw(st.integers(min_n, max_n))
    d = draw(st.sampled_from([2, 3]))
    half = draw(st.sampled_from([0.5, 3.0, 10.0]))
    seed = draw(st.integers(0, 2**32 - 1))
    return np.random.default_rng(seed).uniform(-half, half, (b, n, d))


@st.composite
def interactions(draw):
    family = draw(st.sampled_from(["exponential", "inverse_square"]))
    a = draw(st.floats(0.1, 2.0))
    if family == "exponential":
        b = a * draw(st.floats(1.2, 10.0))
    else:
        b = draw(st.floats(0.1, 3.0))
    c = draw(st.floats(0.2, 3.0))
    return Interaction(family=family, a=a, b=b, c=c)


def per_swarm(fn, *batched):
    """Call ``fn`` on each swarm ``[b:b+1]`` separately and stack the results on axis 0."""
    outs = [fn(*(x[i:i + 1] for x in batched)) for i in range(batched[0].shape[0])]
    if isinstance(outs[0], tuple):
        return tuple(np.concatenate([o[k] for o in outs]) for k in range(len(outs[0])))
    return np.concatenate(outs)


# ------------------------------------------------------------------------------- geometry


def _disp_ref(pos):
    n, d = pos.shape
    out = np.zeros((n, n, d))
    for i in range(n):
        for j in range(n):
            out[i, j] = pos[i] - pos[j]
    return out


def _dist_ref(pos):
    n = pos.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            out[i, j] = math.sqrt(sum((pos[i, m] - pos[j, m]) ** 2 for m in range(pos.shape[1])))
    return out


@FAST
@given(swarms())
def test_pairwise_displacements_and_distances_match_double_loop(pos):
    disp = pairwise_displacements(pos)
    dist = pairwise_distances(pos)
    for b in range(pos.shape[0]):
        np.testing.assert_array_equal(disp[b], _disp_ref(pos[b]))
        np.testing.assert_allclose(dist[b], _dist_ref(pos[b]), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(np.diagonal(dist, axis1=-2, axis2=-1), 0.0)
    np.testing.assert_array_equal(dist, np.swapaxes(dist, -1, -2))
    np.testing.assert_allclose(pairwise_distances(pos, disp), dist)
    np.testing.assert_array_equal(per_swarm(pairwise_distances, pos), dist)


@FAST
@given(swarms(), st.integers(0, 2**32 - 1))
def test_barycenter_and_deviations(pos, seed):
    alive = np.random.default_rng(seed).random(pos.shape[:-1]) < 0.7
    np.testing.assert_allclose(barycenter(pos), pos.mean(axis=1))
    np.testing.assert_allclose(deviations(pos).sum(axis=1), 0.0, atol=1e-9)
    bc = barycenter(pos, alive)
    for b in range(pos.shape[0]):
        want = pos[b][alive[b]].mean(axis=0) if alive[b].any() else np.zeros(pos.shape[-1])
        np.testing.assert_allclose(bc[b], want, atol=1e-12)


# ---------------------------------------------------------------------------- interactions


def test_default_interaction_constants_match_spec():
    """Theory §3.1/§11.3: a=0.5, b=2, c=1 gives δ ≈ 1.177 and β ≈ 0.858."""
    it = make_interaction(None)
    assert (it.family, it.a, it.b, it.c) == ("exponential", 0.5, 2.0, 1.0)
    assert it.delta == pytest.approx(math.sqrt(math.log(4.0)))
    assert round(it.delta, 3) == 1.177
    assert round(it.beta, 3) == 0.858
    assert it.bounded_repulsion
    inv = make_interaction("inverse_square")
    assert inv.family == "inverse_square" and inv.delta == pytest.approx(math.sqrt(inv.b / inv.a))
    assert not inv.bounded_repulsion


@FAST
@given(interactions(), arrays(np.float64, 20, elements=st.floats(1e-3, 20)))
def test_profiles_match_their_definitions(it, rho):
    np.testing.assert_array_equal(it.g_a(rho), np.full_like(rho, it.a))
    if it.family == "exponential":
        want = it.b * np.exp(-rho**2 / it.c)
        jwant = it.a * rho**2 / 2 + it.b * it.c / 2 * np.exp(-rho**2 / it.c)
    else:
        want = it.b / rho**2
        jwant = it.a * rho**2 / 2 - it.b * np.log(rho)
    np.testing.assert_allclose(it.g_r(rho), want, rtol=1e-12)
    np.testing.assert_allclose(it.coefficient(rho), it.a - want, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(it.potential(rho), jwant, rtol=1e-10, atol=1e-12)


@FAST
@given(interactions(), arrays(np.float64, (5, 3), elements=st.floats(-5, 5)))
def test_g_is_minus_y_times_coefficient_and_odd(it, y):
    g = it.g(y)
    for m in range(y.shape[0]):
        rho = math.sqrt(float(y[m] @ y[m]))
        np.testing.assert_allclose(g[m], -y[m] * float(it.coefficient(rho)), rtol=1e-12,
                                   atol=1e-12)
    np.testing.assert_allclose(it.g(-y), -g, atol=1e-12)


@FAST
@given(interactions())
def test_delta_is_the_unique_equilibrium(it):
    """A1: g_a(δ) = g_r(δ), attraction beyond δ, repulsion inside."""
    d = it.delta
    assert float(it.g_a(d)) == pytest.approx(float(it.g_r(d)), rel=1e-10)
    inside = np.linspace(0.02, 0.98, 40) * d
    outside = np.linspace(1.02, 5.0, 40) * d
    assert np.all(it.coefficient(inside) < 0)
    assert np.all(it.coefficient(outside) > 0)
    # J has its minimum at δ (A2)
    grid = np.linspace(0.05, 5.0, 400) * d
    assert np.all(it.potential(grid) >= float(it.potential(d)) - 1e-12)


@FAST
@given(interactions())
def test_beta_bounds_the_repulsion(it):
    rho = np.linspace(1e-4, 10 * max(it.delta, math.sqrt(it.c)), 200_001)
    if it.family == "exponential":
        prod = rho * it.g_r(rho)  # A3: ρ g_r(ρ) <= β, with equality at sqrt(c/2)
        assert prod.max() <= it.beta * (1 + 1e-12)
        assert prod.max() == pytest.approx(it.beta, rel=1e-6)
        assert rho[np.argmax(prod)] == pytest.approx(math.sqrt(it.c / 2), rel=1e-3, abs=1e-3)
        assert float(math.sqrt(it.c / 2) * it.g_r(math.sqrt(it.c / 2))) == pytest.approx(it.beta)
    else:
        rho = rho[rho >= it.min_distance]  # A3b: g_r(ρ) <= β/ρ² (equality for b/ρ²)
        np.testing.assert_allclose(rho**2 * it.g_r(rho), it.beta, rtol=1e-10)


@FAST
@given(interactions(), random_swarms(min_n=2, max_n=5, max_b=1))
def test_forces_are_minus_potential_gradient(it, pos):
    """A2: -∇_{x_i} Σ_j J(||x_i - x_j||) = Σ_j g(x_i - x_j), checked by central differences."""
    pos = pos[0]
    n, d = pos.shape
    dist = _dist_ref(pos)
    assume(np.all(dist[~np.eye(n, dtype=bool)] > 0.05))

    def energy_i(i, xi):
        return sum(float(it.potential(np.linalg.norm(xi - pos[j]))) for j in range(n) if j != i)

    h = 1e-6
    weights = ~np.eye(n, dtype=bool)
    u = interaction_forces(it, pos[None], dist[None], weights[None])[0]
    for i in range(n):
        grad = np.zeros(d)
        for m in range(d):
            e = np.zeros(d)
            e[m] = h
            grad[m] = (energy_i(i, pos[i] + e) - energy_i(i, pos[i] - e)) / (2 * h)
        direct = sum(it.g(pos[i] - pos[j]) for j in range(n) if j != i)
        np.testing.assert_allclose(direct, u[i], rtol=1e-8, atol=1e-8)
        scale = 1.0 + np.abs(direct).max()
        np.testing.assert_allclose(-grad, direct, atol=1e-4 * scale)


@pytest.mark.parametrize("family", ["exponential", "inverse_square"])
def test_coincident_robots_give_no_nan(family):
    it = make_interaction(family)
    assert np.all(it.g(np.zeros((4, 2))) == 0.0)
    for f in (it.g_r, it.coefficient, it.potential):
        assert np.isfinite(f(np.array([0.0, 1e-300, 1e-9]))).all()
    pos = np.array([[[0.0, 0.0], [0.0, 0.0], [1.0, 0.5], [1.0, 0.5], [0.3, -0.2]]])
    dist = pairwise_distances(pos)
    w = proximity_adjacency(dist, 3.0)
    u = interaction_forces(it, pos, dist, w)
    assert np.isfinite(u).all()
    if family == "exponential":
        # the coincident partner contributes g(0) = 0: the forces equal those without it
        keep = np.array([0, 2, 4])
        sub = pos[:, keep]
        u_sub = interaction_forces(it, sub, pairwise_distances(sub),
                                   proximity_adjacency(pairwise_distances(sub), 3.0))
        twice = interaction_forces(it, pos, dist, w)[:, keep]
        # robot 0 sees robots 2, 3 (coincident, same contribution) and 4; sub sees 2 and 4
        extra = it.g(pos[0, 0] - pos[0, 3])
        np.testing.assert_allclose(twice[0, 0], u_sub[0, 0] + extra, atol=1e-12)


@pytest.mark.parametrize("offset", [10.0, 100.0])
def test_coincident_partner_contributes_nothing_inverse_square(offset):
    it = make_interaction("inverse_square")
    pos = np.array([[[0.0, 0.0], [0.0, 0.0], [1.3, 0.7], [2.1, -0.4]]]) + offset
    dist = pairwise_distances(pos)
    u = interaction_forces(it, pos, dist, proximity_adjacency(dist, 3.0))
    want = it.g(pos[0, 0] - pos[0, 2]) + it.g(pos[0, 0] - pos[0, 3])
    np.testing.assert_allclose(u[0, 0], want, rtol=1e-9)
    np.testing.assert_allclose(u[0, 1], want, rtol=1e-9)


def test_make_interaction_forms_and_validation():
    it = Interaction(family="exponential", a=1.0, b=3.0, c=2.0)
    assert make_interaction(it) is it
    assert make_interaction({"family": "exponential", "a": 1.0, "b": 3.0, "c": 2.0}) == it
    with pytest.raises(ValueError, match="unknown keys"):
        make_interaction({"family": "exponential", "gain": 1.0})
    with pytest.raises(ValueError, match="interaction.family"):
        Interaction(family="lennard_jones")
    with pytest.raises(ValueError, match="interaction.a"):
        Interaction(a=0.0)
    with pytest.raises(ValueError, match="interaction.b"):
        Interaction(family="exponential", a=1.0, b=1.0)
    with pytest.raises(ValueError, match="interaction.c"):
        Interaction(c=-1.0)
    with pytest.raises(ValueError, match="interaction.a"):
        Interaction(a=float("nan"))
    with pytest.raises(ValueError, match="interaction"):
        make_interaction(3.0)


def _forces_ref(it, pos, w):
    n = pos.shape[0]
    u = np.zeros_like(pos)
    for i in range(n):
        for j in range(n):
            if i != j:
                u[i] += w[i, j] * it.g(pos[i] - pos[j])
    return u


@FAST
@given(interactions(), random_swarms(min_n=1, max_n=7), st.integers(0, 2**32 - 1),
       st.booleans())
def test_interaction_forces_match_double_loop(it, pos, seed, symmetric):
    gen = np.random.default_rng(seed)
    b, n, _ = pos.shape
    dist = pairwise_distances(pos)
    w = gen.random((b, n, n)) * (gen.random((b, n, n)) < 0.7)
    if symmetric:
        w = (w + np.swapaxes(w, -1, -2)) / 2
    w[:, np.arange(n), np.arange(n)] = 0.0
    u = interaction_forces(it, pos, dist, w)
    for k in range(b):
        want = _forces_ref(it, pos[k], w[k])
        scale = 1.0 + np.abs(want).max()
        np.testing.assert_allclose(u[k], want, atol=1e-9 * scale, rtol=1e-9)
    np.testing.assert_allclose(per_swarm(lambda p, dd, ww: interaction_forces(it, p, dd, ww),
                                         pos, dist, w), u, rtol=1e-12, atol=1e-12)
    if symmetric:
        # g is odd and w symmetric: the pair forces cancel, Σ_i u_i = 0 (barycenter fixed, P1)
        total = np.abs(u).sum(axis=1).max() + 1.0
        np.testing.assert_allclose(u.sum(axis=1), 0.0, atol=1e-9 * total)


# ------------------------------------------------------------------------------ saturation

actions_strategy = arrays(np.float64, st.tuples(st.integers(1, 3), st.integers(1, 5),
                                                st.sampled_from([2, 3])),
                          elements=st.floats(-3, 3, allow_nan=False))
speeds = st.floats(0.1, 5.0)


@FAST
@given(actions_strategy, speeds)
def test_norm_saturation(a, k):
    v, active = saturate(a, "norm", k)
    na = np.linalg.norm(a, axis=-1)
    assert np.all(np.linalg.norm(v, axis=-1) <= k * (1 + 1e-12))
    inside = na <= 1.0
    np.testing.assert_allclose(v[inside], k * a[inside], rtol=1e-12, atol=0)
    np.testing.assert_allclose(v[~inside], k * a[~inside] / na[~inside][:, None], rtol=1e-12)
    np.testing.assert_array_equal(active, na > 1.0)


@FAST
@given(actions_strategy, speeds)
def test_box_saturation(a, k):
    v, active = saturate(a, "box", k)
    np.testing.assert_array_equal(v, k * np.clip(a, -1, 1))
    assert np.all(np.abs(v) <= k)
    np.testing.assert_array_equal(active, np.any(np.abs(a) > 1.0, axis=-1))


@FAST
@given(actions_strategy, speeds)
def test_smooth_saturation_is_eq_4_1_1(a, k):
    v, active = saturate(a, "smooth", k)
    na = np.linalg.norm(a, axis=-1)
    np.testing.assert_allclose(v, k * a / (1 + na)[..., None], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(smooth_saturation(a, k), v, rtol=1e-12, atol=1e-15)
    assert np.all(np.linalg.norm(v, axis=-1) < k)
    np.testing.assert_array_equal(active, na > 0)


def test_saturation_of_zero_and_unknown_model():
    for model in ("norm", "box", "smooth"):
        v, active = saturate(np.zeros((1, 3, 2)), model, 2.0)
        assert np.all(v == 0) and not active.any()
        assert np.all(velocity_to_action(np.zeros((1, 3, 2)), model, 2.0) == 0)
    with pytest.raises(ValueError, match="saturation"):
        saturate(np.zeros((1, 2)), "tanh", 1.0)
    with pytest.raises(ValueError, match="saturation"):
        velocity_to_action(np.zeros((1, 2)), "tanh", 1.0)


def _max_reachable_speed(direction, model, k):
    """Largest applied speed along a unit ``direction`` from actions in [-1, 1]^d."""
    s_box = 1.0 / np.abs(direction).max()  # largest ||a|| along the direction inside the box
    if model == "norm":
        return k
    if model == "box":
        return k * s_box
    return k * s_box / (1 + s_box)


@FAST
@given(arrays(np.float64, st.tuples(st.integers(1, 30), st.sampled_from([2, 3])),
              elements=st.floats(-4, 4).map(lambda x: round(x, 6))),
       speeds, st.sampled_from(["norm", "box", "smooth"]))
def test_velocity_to_action_inverts_saturation(vel, k, model):
    """Reachable velocities are reproduced exactly; others keep their heading at max speed."""
    vel = vel * k
    act = velocity_to_action(vel, model, k)
    assert np.isfinite(act).all()
    assert np.all(np.abs(act) <= 1.0 + 1e-12)
    out, _ = saturate(act, model, k)
    for m in range(vel.shape[0]):
        speed = np.linalg.norm(vel[m])
        if speed == 0:
            np.testing.assert_array_equal(out[m], 0.0)
            continue
        unit = vel[m] / speed
        vmax = _max_reachable_speed(unit, model, k)
        if speed < vmax * (1 - 1e-6):
            np.testing.assert_allclose(out[m], vel[m], rtol=1e-8, atol=1e-9 * k)
        elif speed > vmax * (1 + 1e-6):
            np.testing.assert_allclose(out[m], unit * vmax, rtol=1e-6, atol=1e-9 * k)


def test_integrate_is_euler_step():
    pos = np.arange(12.0).reshape(1, 3, 4)[..., :2]
    vel = np.ones_like(pos) * np.array([1.0, -2.0])
    np.testing.assert_allclose(integrate(pos, vel, 0.1), pos + 0.1 * vel)


# ------------------------------------------------------------------------------- neighbors


def _neighbors_ref(dist, adj, k):
    n = dist.shape[0]
    idx = np.zeros((n, k), np.int64)
    mask = np.zeros((n, k), bool)
    nd = np.zeros((n, k))
    for i in range(n):
        cand = sorted((dist[i, j], j) for j in range(n) if adj[i, j])
        for s in range(k):
            if s < len(cand):
                nd[i, s], idx[i, s], mask[i, s] = cand[s][0], cand[s][1], True
            else:
                idx[i, s] = i
    return idx, mask, nd


def _check_neighbors(pos, r, k, alive=None):
    dist = pairwise_distances(pos)
    adj = proximity_adjacency(dist, r, alive)
    idx, mask, nd = select_neighbors(dist, adj, k)
    b, n = pos.shape[:2]
    assert idx.shape == mask.shape == nd.shape == (b, n, k)
    for q in range(b):
        ri, rm, rd = _neighbors_ref(dist[q], adj[q], k)
        np.testing.assert_array_equal(idx[q], ri)
        np.testing.assert_array_equal(mask[q], rm)
        np.testing.assert_array_equal(nd[q], rd)
    return dist, adj, idx, mask, nd


@FAST
@given(random_swarms(min_n=1, max_n=12), st.floats(0.5, 15), st.data())
def test_select_neighbors_matches_reference_without_ties(pos, r, data):
    n = pos.shape[1]
    k = data.draw(st.integers(0, n - 1))
    dist, adj, idx, mask, nd = _check_neighbors(pos, r, k)
    # each robot fills min(k, degree) slots, nearest first
    np.testing.assert_array_equal(mask.sum(-1), np.minimum(adj.sum(-1), k))
    assert np.all(np.diff(np.where(mask, nd, 1e300), axis=-1)[mask[..., 1:]] >= 0)
    # batched == per swarm
    per = per_swarm(lambda d_, a_: select_neighbors(d_, a_, k), dist, adj)
    for got, want in zip(per, (idx, mask, nd), strict=True):
        np.testing.assert_array_equal(got, want)


@FAST
@given(swarms(min_n=2, max_n=12, grid=True), st.sampled_from([1.0, 2.0, 3.0]),
       st.integers(0, 2**32 - 1))
def test_select_neighbors_full_sort_path_breaks_ties_by_index(pos, r, seed):
    """K = n - 1 (full sort): exact ties on the integer grid are broken by the lower index."""
    alive = np.random.default_rng(seed).random(pos.shape[:2]) < 0.8
    _check_neighbors(pos, r, pos.shape[1] - 1, alive)


@FAST
@given(random_swarms(min_n=3, max_n=40, max_b=2), st.floats(1.0, 15), st.data())
def test_argpartition_path_equals_full_sort_path(pos, r, data):
    """K < n - 1 (argpartition + sort of the candidates) == the first K slots of K = n - 1."""
    n = pos.shape[1]
    k = data.draw(st.integers(1, n - 2))
    dist = pairwise_distances(pos)
    adj = proximity_adjacency(dist, r)
    part = select_neighbors(dist, adj, k)
    full = select_neighbors(dist, adj, n - 1)
    for got, want in zip(part, full, strict=True):
        np.testing.assert_array_equal(got, want[..., :k])


def test_argpartition_path_breaks_ties_by_index():
    """Robot 0 at the origin, all others coincident at distance 1: slots must be 1..K."""
    for n in range(4, 20):
        pos = np.zeros((1, n, 2))
        pos[0, 1:, 0] = 1.0
        dist = pairwise_distances(pos)
        adj = proximity_adjacency(dist, 3.0)
        for k in range(1, n - 1):
            idx, mask, _ = select_neighbors(dist, adj, k)
            np.testing.assert_array_equal(idx[0, 0], np.arange(1, k + 1), err_msg=f"n={n} k={k}")
            _check_neighbors(pos, 3.0, k)


def test_select_neighbors_k_zero_and_isolated_robots():
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]])
    dist = pairwise_distances(pos)
    adj = proximity_adjacency(dist, 2.0)
    idx, mask, nd = select_neighbors(dist, adj, 0)
    assert idx.shape == mask.shape == nd.shape == (1, 3, 0)
    idx, mask, nd = select_neighbors(dist, adj, 2)
    np.testing.assert_array_equal(idx[0], [[1, 0], [0, 1], [2, 2]])  # empty slots: own index
    np.testing.assert_array_equal(mask[0], [[True, False], [True, False], [False, False]])
    np.testing.assert_array_equal(nd[0], [[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])


@FAST
@given(swarms(min_n=1, max_n=8), st.floats(0.5, 15), st.data())
def test_gather_relative_matches_loop(pos, r, data):
    n = pos.shape[1]
    k = data.draw(st.integers(0, n - 1))
    vel = data.draw(arrays(np.float64, pos.shape, elements=st.floats(-2, 2)))
    dist = pairwise_distances(pos)
    idx, mask, _ = select_neighbors(dist, proximity_adjacency(dist, r), k)
    for values in (pos, vel):
        rel = gather_relative(values, idx, mask)
        assert rel.shape == pos.shape[:2] + (k, pos.shape[2])
        for b in range(pos.shape[0]):
            for i in range(n):
                for s in range(k):
                    want = values[b, idx[b, i, s]] - values[b, i] if mask[b, i, s] else 0.0
                    np.testing.assert_array_equal(rel[b, i, s], want)


# --------------------------------------------------------------------------------- rewards


@pytest.mark.parametrize("family", ["exponential", "inverse_square"])
def test_cohesion_term_known_values(family):
    it = make_interaction(family)
    d, r = it.delta, 3.0
    nd = np.array([[[d, d], [d, r], [r, 0.0], [0.0, 0.0], [0.5 * d, 0.0], [1e-9, 0.0]]])
    nm = np.array([[[True, True], [True, True], [True, False], [False, False], [True, False],
                    [True, False]]])
    c = R.cohesion_term(nd, nm, it, r)[0]
    assert c[0] == pytest.approx(0.0, abs=1e-12)    # all pairs at δ: the optimum
    assert c[1] == pytest.approx(-0.5, rel=1e-9)    # mean of 0 and -1
    assert c[2] == pytest.approx(-1.0, rel=1e-9)    # at r the normalised excess is 1
    assert c[3] == 0.0                              # sees nobody: 0 (isolation has its term)
    assert -R.COHESION_CLIP <= c[4] < 0
    j = it.potential
    near = min((float(j(1e-9)) - float(j(d))) / (float(j(r)) - float(j(d))), R.COHESION_CLIP)
    assert c[5] == pytest.approx(-near)  # clipped at COHESION_CLIP near coincidence
    if family == "inverse_square":
        assert c[5] == pytest.approx(-R.COHESION_CLIP)
    rho = np.linspace(0.05, 4.0, 200)
    rho = rho[np.abs(rho - d) > 1e-3]
    vals = R.cohesion_term(rho[None, :, None], np.ones((1, rho.size, 1), bool), it, r)
    assert np.all(vals < 0) and np.all(vals >= -R.COHESION_CLIP) and np.isfinite(vals).all()


def test_collision_isolation_components_effort_terms():
    nd = np.array([[[0.1, 0.2, 0.3], [0.25, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    nm = np.array([[[True, True, False], [True, False, False], [False, False, False]]])
    np.testing.assert_array_equal(R.collision_term(nd, nm, 0.25)[0], [-2.0, 0.0, 0.0])  # strict <
    np.testing.assert_array_equal(R.isolation_term(nm)[0], [0.0, 0.0, -1.0])
    comp = R.components_term(np.array([1, 3]), np.array([5, 5]), 5)
    np.testing.assert_allclose(comp, [[0.0] * 5, [-0.5] * 5])
    vel = np.array([[[3.0, 4.0], [0.0, 0.0]]])
    np.testing.assert_allclose(R.effort_term(vel, 5.0), [[-1.0, 0.0]])


# --------------------------------------------------------------------------------- metrics


@FAST
@given(swarms(min_n=1, max_n=7), st.integers(0, 2**32 - 1), st.floats(0.1, 5))
def test_metrics_match_references(pos, seed, cd):
    alive = np.random.default_rng(seed).random(pos.shape[:2]) < 0.75
    dist = pairwise_distances(pos)
    cm = M.cohesion_metrics(pos, alive)
    mind = M.min_pairwise_distance(dist, alive)
    pairs = M.collision_pairs(dist, alive, cd)
    for b in range(pos.shape[0]):
        live = np.nonzero(alive[b])[0]
        if live.size:
            e = pos[b, live] - pos[b, live].mean(axis=0)
            rad = np.sqrt((e**2).sum(-1))
            assert cm["radius_max"][b] == pytest.approx(rad.max(), rel=1e-9, abs=1e-9)
            assert cm["radius_rms"][b] == pytest.approx(np.sqrt((rad**2).mean()), rel=1e-9,
                                                        abs=1e-9)
        else:
            assert cm["radius_max"][b] == 0.0 and cm["radius_rms"][b] == 0.0
        ds = [dist[b, i, j] for i in live for j in live if i < j]
        assert mind[b] == (min(ds) if ds else -1.0)  # metrics.NO_PAIR
        assert pairs[b] == sum(x < cd for x in ds)
