"""Theorem bounds (baselines.bounds): known values, the inequalities behind them, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import bounds, laws
from swarm_marl.core import Interaction, laplacian, pairwise_distances, proximity_adjacency
from swarm_marl.core.graphs import algebraic_connectivity

EXP = Interaction("exponential", a=1.0, b=20.0, c=0.2)  # docs/theory.md §8 S1: δ = 0.774, β = 3.836
PLOT = Interaction("exponential", a=0.5, b=2.0, c=1.0)  # Figs 3.2/3.3: δ = 1.177, β = 0.858


def test_interaction_constants_of_the_spec():
    assert EXP.delta == pytest.approx(0.774, abs=5e-4)
    assert EXP.beta == pytest.approx(3.836, abs=5e-4)
    assert PLOT.delta == pytest.approx(1.177, abs=5e-4)
    assert PLOT.beta == pytest.approx(0.858, abs=5e-4)
    rho = np.linspace(1e-3, 5, 20001)
    assert np.max(rho * EXP.g_r(rho)) <= EXP.beta + 1e-12  # A3, reached at sqrt(c/2)
    assert np.max(rho * EXP.g_r(rho)) == pytest.approx(EXP.beta, rel=1e-7)


def test_gazi_passino_radius():
    # ε = β/a = (b/a) sqrt(c/2) e^{-1/2} (Gazi-Passino 2003) and the sharper (n-1)β/(na)
    assert bounds.gazi_passino_radius(EXP.beta, 1.0) == pytest.approx(
        20 * math.sqrt(0.1) * math.exp(-0.5))
    assert bounds.gazi_passino_radius(EXP.beta, 1.0, n=10) == pytest.approx(0.9 * EXP.beta)


def test_gazi_passino_entry_time_hand_example():
    pos = np.array([[[-5.0, 0.0], [5.0, 0.0]]])
    # V_i(0) = 25/2, ε = 1: t̄ = -(1/2) ln(1/25) = ln 5
    assert bounds.gazi_passino_entry_time(pos, 1.0, 1.0) == pytest.approx(math.log(5.0))
    assert bounds.gazi_passino_entry_time(pos * 0.1, 1.0, 1.0) < 0  # already inside


def test_gazi_passino_inequality_behind_thm_3_2_2(rng):
    """V̇_i = e_iᵀė_i <= -a n ||e_i||² + (n-1) β ||e_i|| for the complete law (theory §3.2)."""
    n = 8
    for _ in range(20):
        pos = rng.uniform(-3, 3, size=(1, n, 2))
        v = laws.gazi_passino(pos, EXP)[0]
        e = pos[0] - pos[0].mean(0)
        ne = np.linalg.norm(e, axis=1)
        lhs = np.einsum("ik,ik->i", e, v - v.mean(0))
        assert np.all(lhs <= -EXP.a * n * ne**2 + (n - 1) * EXP.beta * ne + 1e-9)


def test_unbounded_rms_bound():
    assert bounds.unbounded_rms_bound(1.0, 0.5) == pytest.approx(0.5)
    assert bounds.unbounded_rms_bound(1.0, 0.5, 10) == pytest.approx(0.4743416490)


def test_local_bound_complete_graph_value():
    # theory §4.1.2: β Δ sqrt(n)/(a λ2) = 10.9 on the complete graph of 10 robots
    assert bounds.local_bound_linear(EXP.beta, 1.0, 9, 10, 10.0) == pytest.approx(10.9176, abs=1e-4)
    assert bounds.local_bound(EXP.beta, 9, 10, 10.0) == bounds.local_bound_linear(EXP.beta, 1.0, 9,
                                                                                 10, 10.0)


def test_remark_3_3_2_corrected_and_printed():
    # |E| = n(n-1)/2 and λ2 = n on the complete graph: sqrt(β(n-1)/(2α))
    full = bounds.unbounded_local_bound(0.5, 1.0, 45, 10.0)
    assert full == pytest.approx(1.5)
    assert bounds.complete_graph_unbounded_bound(0.5, 1.0, 10) == pytest.approx(1.5)
    assert bounds.printed_remark_3_3_2(10) == pytest.approx(math.sqrt(5.0))
    assert bounds.unbounded_local_bound(0.5, 1.0, 45, 10.0, printed=True) == pytest.approx(
        math.sqrt(4.5))


def test_graph_quantities_complete_graph():
    n = 10
    q = bounds.GraphQuantities(~np.eye(n, dtype=bool)[None])
    assert q.delta_max[0] == n - 1 and q.num_edges[0] == n * (n - 1) // 2
    assert q.lambda2[0] == pytest.approx(n) and q.connected[0]


def test_deviation_norm(rng):
    pos = rng.normal(size=(3, 6, 2))
    e = pos - pos.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(bounds.deviation_norm(pos), np.sqrt((e**2).sum(axis=(1, 2))))


def test_finite_time_entry_formula():
    lam, rho, th, e0 = 2.0, 1.0, 0.5, 6.0
    want = (1 + th) / (2 * lam * th) * math.log(e0**2 / ((1 + th) * rho) ** 2)
    assert bounds.finite_time_entry(e0, rho, lam, th) == pytest.approx(want)
    assert bounds.finite_time_entry(1.0, rho, lam, th) == 0.0  # already inside
    assert bounds.finite_time_radius(EXP.beta, 9, 10, 10.0) == pytest.approx(10.9176, abs=1e-4)


def test_attraction_laplacian_and_mu(rng):
    pos = rng.uniform(-1.5, 1.5, size=(4, 8, 2))
    adj = proximity_adjacency(pairwise_distances(pos), 2.0)
    u0 = np.zeros_like(pos)
    lh = bounds.attraction_laplacian(EXP, pos, adj, u0, 0.5)
    # converged state (u = 0): L_{h_a} = k a L_G, symmetric, μ = k a λ2
    np.testing.assert_allclose(lh, 0.5 * EXP.a * laplacian(adj))
    np.testing.assert_allclose(bounds.symmetric_part_mu(lh),
                               0.5 * EXP.a * algebraic_connectivity(adj), rtol=1e-9, atol=1e-12)
    u = laws.local_aggregation(pos, EXP, 2.0)
    lh = bounds.attraction_laplacian(EXP, pos, adj, u, 0.5)
    np.testing.assert_allclose(lh.sum(axis=-1), 0.0, atol=1e-12)  # rows sum to zero
    s = 1 / (1 + np.linalg.norm(u, axis=-1))
    np.testing.assert_allclose(lh, 0.5 * EXP.a * s[..., :, None] * laplacian(adj))


def test_mu_can_be_negative_for_the_non_symmetric_laplacian():
    """Theory §10.5: 3-node path, row scalings 100x apart: the quadratic form is indefinite."""
    lap = laplacian(np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool))
    assert bounds.symmetric_part_mu(lap) == pytest.approx(1.0)
    assert bounds.symmetric_part_mu(np.diag([1.0, 1e-2, 1e-4]) @ lap) < 0
    with pytest.raises(ValueError, match="mu"):
        bounds.saturated_reconstructed_bound(EXP.beta, 3, 0.5, -0.1)


def test_mu_lower_bounds_the_quadratic_form(rng):
    lap = np.diag(rng.uniform(0.05, 1.0, 6)) @ laplacian(~np.eye(6, dtype=bool))
    mu = bounds.symmetric_part_mu(lap)
    for _ in range(200):
        e = rng.normal(size=6)
        e -= e.mean()
        assert e @ lap @ e >= mu * (e @ e) - 1e-12


def test_saturated_bounds():
    # printed Thm 4.1.2 at a converged state: L_{h_a} = k a L_G (complete graph: λ2 = n)
    k = 0.5
    assert bounds.saturated_printed_bound(EXP.beta, 10, k * EXP.a * 10) == pytest.approx(
        EXP.beta * 9 / (k * 10))
    assert bounds.saturated_reconstructed_bound(EXP.beta, 10, k, k * 10) == pytest.approx(
        EXP.beta * 9 * math.sqrt(10) / 10)
    assert bounds.saturated_finite_time_radius(EXP.beta, 10, k, 2.0, delta=4) == pytest.approx(
        k * EXP.beta * 4 * math.sqrt(10) / 2.0)


def test_saturated_lambda_min_estimate():
    assert bounds.saturated_lambda_min_estimate(0.5, 1.0, 10.0, 4.0) == pytest.approx(1.25)
    with pytest.raises(ValueError, match="sbar"):
        bounds.saturated_lambda_min_estimate(0.5, 1.0, 10.0, 0.0)


def test_saturation_factor_bound_holds(rng):
    """||u_i|| <= D_i (a r + β) under local interaction (theory §4.1.3), so 1 + ||u_i|| <= s̄."""
    r = 1.5
    for _ in range(20):
        pos = rng.uniform(-2, 2, size=(1, 10, 2))
        adj = proximity_adjacency(pairwise_distances(pos), r)
        u = laws.local_aggregation(pos, EXP, r)
        sbar = bounds.saturation_factor_bound(EXP.a, r, EXP.beta, adj.sum(-1).max())
        assert np.all(1 + np.linalg.norm(u, axis=-1) <= sbar + 1e-12)
    assert bounds.virtual_robot_saturation_factor_bound(1.0, 1.5, 2.0, 3) == pytest.approx(
        1 + 4 * 3.5)


def test_virtual_robot_bounds():
    n, a, lam, dmax = 10, 1.0, 10.0, 9
    # β_o = β (virtual repulsion under A3): β(Δ+1) sqrt(n)/(a λ2)
    assert bounds.virtual_robot_equilibrium_bound(EXP.beta, EXP.beta, a, dmax, n, lam) == \
        pytest.approx(EXP.beta * (dmax + 1) * math.sqrt(n) / (a * lam))
    assert bounds.virtual_robot_equilibrium_bound(EXP.beta, 0.0, a, dmax, n, lam) == \
        pytest.approx(bounds.local_bound_linear(EXP.beta, a, dmax, n, lam))
    assert bounds.virtual_robot_printed_bound(EXP.beta, n, 5.0) == pytest.approx(EXP.beta * n / 5)


def test_bounds_broadcast_over_batches():
    lam = np.array([1.0, 2.0, 4.0])
    out = bounds.local_bound_linear(EXP.beta, 1.0, np.array([3, 3, 3]), 5, lam)
    assert out.shape == (3,)
    np.testing.assert_allclose(out * lam, out[0] * lam[0])


@pytest.mark.parametrize("call, match", [
    (lambda: bounds.local_bound(EXP.beta, 3, 5, 0.0), "lambda2"),
    (lambda: bounds.local_bound_linear(EXP.beta, 1.0, 3, 5, np.array([1.0, 0.0])), "lambda2"),
    (lambda: bounds.unbounded_local_bound(0.5, 1.0, 10, -1.0), "lambda2"),
    (lambda: bounds.gazi_passino_radius(-1.0, 1.0), "beta"),
    (lambda: bounds.gazi_passino_radius(1.0, 0.0), "a must"),
    (lambda: bounds.unbounded_rms_bound(1.0, 0.5, n=1), "n must"),
    (lambda: bounds.finite_time_entry(3.0, 1.0, 1.0, theta=0.0), "theta"),
    (lambda: bounds.finite_time_entry(3.0, 1.0, 0.0), "lambda_min"),
    (lambda: bounds.virtual_robot_equilibrium_bound(1.0, -1.0, 1.0, 3, 5, 1.0), "beta_o"),
    (lambda: bounds.graph_quantities(np.zeros((3, 2))), "radius or adjacency"),
])
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()
