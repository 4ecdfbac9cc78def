"""The thesis' theorems as tests (docs/theory.md §9 items 1-10 and 14), on the scenarios S1-S5 of theory §8.

Every run uses the small dt of theory §8, seeded starts, and a batch of swarms integrated
together. The precondition of the connected-graph theorems is checked on every such run
(``Trajectory.require_connected`` raises ``ConnectivityLost``), never assumed; a run that loses
connectivity is shown to fail loudly.
"""

from __future__ import annotations

import json
import math
from functools import partial

import numpy as np
import pytest

from baselines import bounds, laws
from baselines.simulate import ConnectivityLost, connected_start, simulate, simulate_path_following
from swarm_marl.core import Interaction, ObstacleSet, interaction_forces, pairwise_distances

EXP = Interaction("exponential", a=1.0, b=20.0, c=0.2)  # S1/S3/S4: δ = 0.774, β = 3.836
PLOT = Interaction("exponential", a=0.5, b=2.0, c=1.0)  # thesis Figs 3.2/3.3
INV = Interaction("inverse_square", a=1.0, b=0.5)  # S2
SMALL_BETA = Interaction("exponential", a=1.0, b=2.0, c=0.01)  # β = 0.086: non-vacuous theory §3.3.3
DISC = ObstacleSet(disc_centers=[[0.0, 0.0]], disc_radii=[0.5])  # S4
THETA = 0.5


def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def connected_run(seed, n, half, radius, law, inter, dt, steps, **law_kwargs):
    """3 swarms of ``n`` from a seeded connected start in ``[-half, half]^2``, run under ``law``
    with ``inter`` and ``radius``; the connectivity precondition is checked, never assumed."""
    pos0 = connected_start(rng(seed), 3, n, half, radius)
    tr = simulate(partial(law, interaction=inter, radius=radius, **law_kwargs), pos0, dt, steps,
                  interaction=inter, radius=radius)
    tr.require_connected()
    return tr


# ---------------------------------------------------------------------------------------------
# runs shared by several tests (module scope: each is integrated once)
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def s1():
    """S1: (E) a=1, b=20, c=0.2, n=10, r=3, U([-1,1]^2), dt=1e-3, T=20."""
    return connected_run(1, 10, 1.0, 3.0, laws.local_aggregation, EXP, 1e-3, 20000)


@pytest.fixture(scope="module")
def sparse():
    """Thesis plot set, n=12, r=1.6 (< 2δ): the final graph is far from complete."""
    return connected_run(2, 12, 1.5, 1.6, laws.local_aggregation, PLOT, 2e-3, 20000)


@pytest.fixture(scope="module")
def s2():
    """S2: (U) a=1, b=0.5, n=10, r=3, U([-1.5,1.5]^2), dt=2e-4."""
    return connected_run(3, 10, 1.5, 3.0, laws.local_aggregation, INV, 2e-4, 20000)


@pytest.fixture(scope="module")
def s3():
    """S3: S1 with k=0.5, r=1.5, U([-1.5,1.5]^2), dt=5e-3, T=60."""
    return connected_run(4, 10, 1.5, 1.5, laws.saturated_aggregation, EXP, 5e-3, 12000, k=0.5)


@pytest.fixture(scope="module")
def s4_start():
    return connected_start(rng(5), 3, 10, 1.5, 1.5, obstacles=DISC, min_clearance=0.1)


def s4_law(cutoff, adjacency=None, obstacles=DISC):
    return partial(laws.virtual_robot, interaction=EXP, radius=1.5, k=0.5, obstacles=obstacles,
                   obstacle_range=0.6, obstacle_gain=5.0, cutoff=cutoff, adjacency=adjacency)


@pytest.fixture(scope="module")
def s4_smooth(s4_start):
    """S4 with the smooth cut-off (theory §11.4 default), T=60."""
    return simulate(s4_law("smooth"), s4_start, 5e-3, 12000, interaction=EXP, radius=1.5,
                    obstacles=DISC, obstacle_potential=(5.0, 0.6, "smooth"))


@pytest.fixture(scope="module")
def s5():
    """S5: n=5, a=0.01, b=0.2, c=25, r=50, U=1, k1=k2=1, kφ=0.1, ψa=π/4, CCW circle R=60."""
    from swarm_marl.core.guidance import GuidanceGains
    from swarm_marl.core.paths import Circle

    gains = GuidanceGains(speed=1.0, k1=1.0, k2=1.0, k_phi=0.1, psi_a=math.pi / 4)
    inter = Interaction("exponential", a=0.01, b=0.2, c=25.0)
    pos0 = connected_start(rng(6), 2, 5, 10.0, 50.0, center=np.array([100.0, 0.0]))  # 40 m out
    tr = simulate_path_following(pos0, inter, 50.0, Circle(radius=60.0), gains, 0.05, 12000,
                                 psi0=np.zeros(2))
    tr.require_connected()
    return tr, inter, gains


def final_graph(tr):
    return bounds.GraphQuantities(tr.adjacency[-1])


# ---------------------------------------------------------------------------------------------
# item 1: Lemma 3.2.1 / P1, and its negation under saturation
# ---------------------------------------------------------------------------------------------
def test_p1_barycenter_is_stationary_for_the_symmetric_laws(s1, s2, sparse):
    for tr in (s1, s2, sparse):
        assert tr.barycenter_drift.max() < 1e-9


def test_p1_is_lost_under_saturation(s3):
    """Theory §4.1 / §10.2: the per-robot gain k/(1+||u_i||) moves the barycenter."""
    assert s3.barycenter_drift.min() > 1e-3


def test_p1_is_lost_under_saturation_with_a_fixed_complete_graph():
    """Theory §10.2: saturation alone (no switching, no limited visibility) breaks P1."""
    pos0 = rng(7).uniform(-1.5, 1.5, (2, 10, 2))
    tr = simulate(partial(laws.saturated_aggregation, interaction=EXP, radius=1e3, k=0.5), pos0,
                  5e-3, 2000)
    assert tr.barycenter_drift.min() > 1e-3


# ---------------------------------------------------------------------------------------------
# items 2, 3: fully connected swarm (Thms 3.2.2, 3.2.3)
# ---------------------------------------------------------------------------------------------
def test_thm_3_2_2_radius_and_entry_time():
    """||e_i(t)|| <= ε = β/a for all t >= t̄ (Eq. 3.2.3); measured entry <= t̄."""
    pos0 = rng(8).uniform(-10, 10, (3, 10, 2))
    tr = simulate(partial(laws.gazi_passino, interaction=EXP), pos0, 1e-3, 3000, interaction=EXP)
    eps = bounds.gazi_passino_radius(EXP.beta, EXP.a)
    tbar = bounds.gazi_passino_entry_time(pos0, EXP.beta, EXP.a)
    assert np.all(tbar > 0.5)  # the start is far outside: a real test of the entry time
    k_bar = np.ceil(tbar / tr.dt).astype(int)
    for b in range(3):
        assert np.all(tr.radius_max[k_bar[b]:, b] <= eps)
    entry = tr.entry_step(eps, tr.radius_max) * tr.dt
    assert np.all(entry <= tbar)
    # theory §3.2 check: entry ≈ 0.10-0.13 s against a bound ≈ 1.0-1.3 s
    assert np.all(entry < 0.2)
    # the sharper radius (n-1)β/(na) [L] holds at the end, with margin (got 0.67)
    assert np.all(tr.radius_max[-1] <= bounds.gazi_passino_radius(EXP.beta, EXP.a, 10))


def test_thm_3_2_3_rms_bound_and_equality():
    """e_rms <= sqrt(b/(2a)); = sqrt((n-1)b/(2na)) to 1e-3 for g_a ≡ a, g_r = b/ρ² (complete)."""
    pos0 = rng(9).uniform(-1.5, 1.5, (3, 10, 2))
    tr = simulate(partial(laws.gazi_passino, interaction=INV), pos0, 2e-4, 10000, interaction=INV)
    assert np.all(tr.e_rms[-1] <= bounds.unbounded_rms_bound(INV.a, INV.b))
    sharp = bounds.unbounded_rms_bound(INV.a, INV.b, 10)
    assert sharp == pytest.approx(0.4743, abs=1e-4)
    np.testing.assert_allclose(tr.e_rms[-1], sharp, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# item 4: Lyapunov function non-increasing with a fixed topology
# ---------------------------------------------------------------------------------------------
def test_thm_3_3_1_lyapunov_non_increasing_fixed_topology(sparse):
    adj0 = sparse.adjacency[0]
    tr = simulate(partial(laws.local_aggregation, interaction=PLOT, radius=1.6, adjacency=adj0),
                  sparse.pos[0], 2e-3, 5000, interaction=PLOT, adjacency=adj0)
    dv = np.diff(tr.V, axis=0)
    assert dv.max() <= 1e-12
    assert tr.V[-1].max() < tr.V[0].min() or np.all(tr.V[-1] < tr.V[0])  # it actually decreased


def test_thm_4_1_1_lyapunov_non_increasing_fixed_topology(s3):
    adj0 = s3.adjacency[0]
    tr = simulate(partial(laws.saturated_aggregation, interaction=EXP, radius=1.5, k=0.5,
                          adjacency=adj0), s3.pos[0], 5e-3, 4000, interaction=EXP, adjacency=adj0)
    assert np.diff(tr.V, axis=0).max() <= 1e-12
    assert np.all(tr.V[-1] < tr.V[0])


def test_lyapunov_with_virtual_robot_smooth_cutoff_fixed_topology(s4_start):
    """Theory §4.2.1: V = Σ_E J + Σ_i U_o(d_i) is non-increasing (convex obstacle)."""
    adj0 = bounds.graph_quantities(s4_start, 1.5).adj
    tr = simulate(s4_law("smooth", adjacency=adj0), s4_start, 5e-3, 2000, interaction=EXP,
                  adjacency=adj0, obstacles=DISC, obstacle_potential=(5.0, 0.6, "smooth"))
    assert np.diff(tr.V, axis=0).max() <= 1e-12


def test_switching_topology_lyapunov_only_jumps_at_switches(s2):
    """Theory §10.3: with switching, V = Σ_E J jumps by ±J(r) when links change, else decreases."""
    same = np.all(s2.adjacency[1:] == s2.adjacency[:-1], axis=(-2, -1))
    dv = np.diff(s2.V, axis=0)
    assert np.all(dv[same] <= 1e-12)
    assert (~same).any()  # the run did switch (links appeared while the swarm gathered)


# ---------------------------------------------------------------------------------------------
# items 5, 6: cohesion bounds at convergence (Thms 3.3.2/3.3.4, 3.3.3/3.3.5)
# ---------------------------------------------------------------------------------------------
def check_thm_3_3_2(tr, inter, n):
    q = final_graph(tr)
    assert np.all(q.connected)
    e = tr.e_norm[-1]
    bnd = bounds.local_bound_linear(inter.beta, inter.a, q.delta_max, n, q.lambda2)
    assert np.all(e <= bnd)
    # rigorous form at equilibrium: -a λ2 ||e||² + β Δ sqrt(n) ||e|| >= 0
    assert np.all(-inter.a * q.lambda2 * e**2 + inter.beta * q.delta_max * math.sqrt(n) * e >= 0)
    return e, bnd, q


def test_thm_3_3_2_s1(s1):
    assert s1.residual.max() < 1e-4  # converged (a slow mode remains at ~1e-5)
    e, bnd, q = check_thm_3_3_2(s1, EXP, 10)
    np.testing.assert_allclose(bnd, 10.9176, atol=1e-4)  # complete final graph (theory §8 S1: 1.80 <= 10.9)
    np.testing.assert_allclose(e, 1.80, atol=0.02)


def test_thm_3_3_2_sparse_graph(sparse):
    assert sparse.residual.max() < 1e-3
    e, bnd, q = check_thm_3_3_2(sparse, PLOT, 12)
    assert np.all(q.num_edges < 66)  # genuinely local: not the complete graph


def test_thm_3_3_3_s2_tight_on_the_complete_graph(s2):
    q = final_graph(s2)
    assert np.all(q.connected) and np.all(q.num_edges == 45)
    bnd = bounds.unbounded_local_bound(INV.b, INV.a, q.num_edges, q.lambda2)
    assert np.all(s2.e_norm[-1] <= bnd * (1 + 1e-3))
    # Remark 3.3.2 corrected: sqrt(β(n-1)/(2α)) = 1.5000, with equality (the printed sqrt(n/2) fails)
    np.testing.assert_allclose(s2.e_norm[-1], 1.5, atol=1e-3)
    assert bounds.printed_remark_3_3_2(10) > 1.5 + 0.5


def test_thm_3_3_5_sparse_unbounded():
    """(U) on a sparse switching graph: ||e|| <= sqrt(b|E|/(aλ2)), not tight."""
    inter = Interaction("inverse_square", a=1.0, b=0.05)  # δ = 0.224, r = 1.57 δ
    tr = connected_run(11, 12, 0.4, 0.35, laws.local_aggregation, inter, 2.5e-4, 16000)
    q = final_graph(tr)
    assert np.all(q.num_edges < 66)
    bnd = bounds.unbounded_local_bound(inter.b, inter.a, q.num_edges, q.lambda2)
    assert np.all(tr.e_norm[-1] <= bnd * (1 + 1e-3))


# ---------------------------------------------------------------------------------------------
# item 7: finite time (theory §3.3.3, §4.1.3)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("inter, radius, half, dt, steps", [
    (EXP, 30.0, 10.0, 1e-3, 1000),  # complete graph (theory §3.3.3: entry 0.03-0.05 s vs 0.10-0.15 s)
    (SMALL_BETA, 6.0, 5.0, 2e-3, 2500),  # a local, switching graph
], ids=["complete", "local"])
def test_finite_time_entry_local_law(inter, radius, half, dt, steps):
    tr = connected_run(11, 10, half, radius, laws.local_aggregation, inter, dt, steps)
    lam = inter.a * tr.lambda2.min(axis=0)  # the run's own λ_min and Δ
    rho = bounds.finite_time_radius(inter.beta, tr.delta_max.max(axis=0), 10, lam)
    tstar = bounds.finite_time_entry(tr.e_norm[0], rho, lam, THETA)
    assert np.all(tr.e_norm[0] > (1 + THETA) * rho)  # not vacuous: every swarm starts outside
    assert np.all(tstar <= tr.t[-1])
    entry = tr.entry_step((1 + THETA) * rho) * dt
    assert np.all(entry <= tstar)


def test_finite_time_entry_saturated_law():
    """Theory §4.1.3: entry into (1+θ)ρ, ρ = kβΔ sqrt(n)/λ_min with λ_min = min_t μ(t) (the
    symmetric-part surrogate of λ2(L_{h_a}), theory §10.5); s̄ bounds 1 + ||u_i||."""
    inter = Interaction("exponential", a=1.0, b=2.0, c=0.001)  # β = 0.027
    k, r = 1.0, 30.0
    pos0 = rng(12).uniform(-2.0, 2.0, (3, 10, 2))
    tr = simulate(partial(laws.saturated_aggregation, interaction=inter, radius=r, k=k), pos0,
                  2e-3, 3000, interaction=inter, radius=r)
    tr.require_connected()
    u = interaction_forces(inter, tr.pos, pairwise_distances(tr.pos), tr.adjacency)
    mu = bounds.symmetric_part_mu(bounds.attraction_laplacian(inter, tr.pos, tr.adjacency, u, k))
    lam = mu.min(axis=0)
    assert np.all(lam > 0)
    rho = bounds.saturated_finite_time_radius(inter.beta, 10, k, lam, tr.delta_max.max(axis=0))
    tstar = bounds.finite_time_entry(tr.e_norm[0], rho, lam, THETA)
    assert np.all(tr.e_norm[0] > (1 + THETA) * rho)
    assert np.all(tstar <= tr.t[-1])
    assert np.all(tr.entry_step((1 + THETA) * rho) * tr.dt <= tstar)
    sbar = bounds.saturation_factor_bound(inter.a, r, inter.beta, tr.delta_max.max())
    assert (1 + np.linalg.norm(u, axis=-1)).max() <= sbar


# ---------------------------------------------------------------------------------------------
# items 8, 9: saturation and Thm 4.1.2
# ---------------------------------------------------------------------------------------------
def test_saturation_never_exceeded(s3, s4_smooth):
    assert s3.speed_max.max() < 0.5
    assert s4_smooth.speed_max.max() < 0.5
    assert s3.speed_max.max() > 0.3  # the runs did move fast (theory §4.1.2: max speed 0.44)


def test_thm_4_1_2_printed_and_equilibrium_bounds(s3):
    """Asserted: ||e|| <= the theory §4.1.2 equilibrium bound (Thm 3.3.2 on the final graph), and hence
    ||e|| <= max(printed β(n-1)/λ2(L_{h_a}), equilibrium bound); the printed value is reported."""
    assert s3.residual.max() < 1e-3
    q = final_graph(s3)
    assert np.all(q.connected)
    e = s3.e_norm[-1]
    eq_bnd = bounds.local_bound_linear(EXP.beta, EXP.a, q.delta_max, 10, q.lambda2)
    u = interaction_forces(EXP, s3.pos[-1], pairwise_distances(s3.pos[-1]), s3.adjacency[-1])
    mu = bounds.symmetric_part_mu(bounds.attraction_laplacian(EXP, s3.pos[-1], s3.adjacency[-1],
                                                              u, 0.5))
    np.testing.assert_allclose(mu, 0.5 * EXP.a * q.lambda2, rtol=1e-3)  # s_i -> 1 at rest
    printed = bounds.saturated_printed_bound(EXP.beta, 10, mu)
    assert np.all(e <= eq_bnd)
    assert np.all(e <= np.maximum(printed, eq_bnd))
    # the equilibria are those of the unsaturated law (theory §4.1.2: 1.80 <= 10.9, printed-style 3.45)
    style = bounds.saturated_printed_bound(EXP.beta, 10, EXP.a * q.lambda2)
    np.testing.assert_allclose(style[q.num_edges == 45], 3.452, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# item 10: obstacles
# ---------------------------------------------------------------------------------------------
def test_obstacle_clearance_positive_smooth_cutoff(s4_smooth):
    assert s4_smooth.clearance.min() > 0  # theory §4.1.4: >= 0.107
    s4_smooth.require_connected()
    assert s4_smooth.residual.max() < 1e-4  # converges with the smooth cut-off (theory §4.1.4: 7.6e-6)
    q = final_graph(s4_smooth)
    uo = laws.obstacle_inputs(s4_smooth.pos[-1], DISC, 0.6, 5.0, "smooth")
    beta_o = np.linalg.norm(uo, axis=-1).max(axis=-1)  # unbounded repulsion: measured β_o
    bnd = bounds.virtual_robot_equilibrium_bound(EXP.beta, beta_o, EXP.a, q.delta_max, 10,
                                                 q.lambda2)
    assert np.all(s4_smooth.e_norm[-1] <= bnd)


def test_obstacle_clearance_positive_hard_cutoff(s4_start):
    tr = simulate(s4_law("hard"), s4_start, 5e-3, 4000, obstacles=DISC)
    assert tr.clearance.min() > 0
    assert tr.speed_max.max() < 0.5


def test_obstacle_beyond_range_has_no_effect(s4_start):
    """Theory §9 item 10 / §10.6: a far obstacle reproduces the obstacle-free run bit for bit."""
    far = ObstacleSet(disc_centers=[[100.0, 100.0]], disc_radii=[0.5])
    for cutoff in ("smooth", "hard"):
        free = simulate(partial(laws.virtual_robot, interaction=EXP, radius=1.5, k=0.5),
                        s4_start, 5e-3, 600)
        obst = simulate(s4_law(cutoff, obstacles=far), s4_start, 5e-3, 600)
        np.testing.assert_array_equal(obst.pos, free.pos)
        per = simulate(partial(laws.saturated_aggregation, interaction=EXP, radius=1.5, k=0.5,
                               obstacles=far, obstacle_range=0.6, cutoff=cutoff), s4_start, 5e-3,
                       600)
        np.testing.assert_array_equal(per.pos, free.pos)


def test_bounded_gazi_obstacle_repulsion_can_fail():
    """Theory §4.1.4 warning, as a contrast: a repulsion that vanishes at contact lets the swarm
    push a robot into the obstacle, while the smooth 1/ρ² cut-off keeps it out."""
    pos0 = np.array([[[0.9, 0.0], [1.7, 0.0], [1.7, 0.7], [1.7, -0.7], [2.4, 0.0]]])
    pos0 = pos0 - np.array([0.35, 0.0])  # robot 0 starts 0.05 from the disc, the swarm behind it

    def gazi_obstacle(p):
        u = laws.local_aggregation(p, EXP, 1.5)
        pts, sd = laws.closest_virtual_robot(DISC, p)
        d = p - pts
        rho2 = np.einsum("...k,...k->...", d, d)
        u_o = np.where((sd <= 0.6)[..., None], d * 5.0 * np.exp(-rho2 / 0.2)[..., None], 0.0)
        return laws.saturated_law(u + 6.0 * np.array([-1.0, 0.0]), 0.5, u_o)

    bad = simulate(gazi_obstacle, pos0, 5e-3, 600, obstacles=DISC)

    def smooth_obstacle(p):
        return laws.virtual_robot(p, EXP, 1.5, 0.5, DISC, 0.6, 5.0,
                                  extra_input=np.broadcast_to([-6.0, 0.0], p.shape))

    good = simulate(smooth_obstacle, pos0, 5e-3, 600, obstacles=DISC)
    assert bad.clearance.min() < 0
    assert good.clearance.min() > 0


# ---------------------------------------------------------------------------------------------
# preconditions are checked
# ---------------------------------------------------------------------------------------------
def test_a_run_that_loses_connectivity_fails_loudly():
    """Two robots on either side of a disc, within r of each other: the one-way obstacle
    repulsion pushes them out of range. The connected-graph theorems must not be applied."""
    pos0 = np.array([[[-0.7, 0.0], [0.7, 0.0]]])
    tr = simulate(s4_law("smooth"), pos0, 5e-3, 400, interaction=EXP, radius=1.5, obstacles=DISC)
    assert tr.connected[0, 0] and not tr.connected[-1, 0]
    with pytest.raises(ConnectivityLost, match="swarm 0 at step"):
        tr.require_connected()
    with pytest.raises(ValueError, match="lambda2"):
        q = final_graph(tr)
        bounds.local_bound_linear(EXP.beta, EXP.a, q.delta_max, 2, q.lambda2)


# ---------------------------------------------------------------------------------------------
# item 14: swarm path following (S5)
# ---------------------------------------------------------------------------------------------
def test_path_following_errors_vanish_and_swarm_stays_cohesive(s5):
    tr, inter, gains = s5
    ex = tr.extras
    assert np.all(np.abs(ex["y1"][-1]) < 0.05)
    assert np.all(np.abs(ex["s1"][-1]) < 0.05)
    assert np.all(np.abs(ex["psi_tilde"][-1]) < 1e-2)
    # theory §3.4.2: |y1| < 0.5 m after ~83 s
    first = np.argmax(np.abs(ex["y1"]) < 0.5, axis=0) * tr.dt
    assert np.all(first < 150)
    # cohesion: the theory §3.3 bound on the final graph (u_g cancels in ė_i), connected throughout
    check_thm_3_3_2(tr, inter, 5)
    assert tr.radius_max.max() < 20.0


def test_path_following_barycenter_moves_exactly_with_u_g(s5):
    """dx̄/dt = u_g for the symmetric unsaturated law (theory §3.4.2, §10.7)."""
    tr, _, gains = s5
    psi = tr.extras["psi_hat"][:-1]
    u_g = gains.speed * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    np.testing.assert_allclose(np.diff(tr.barycenter, axis=0) / tr.dt, u_g, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# the reproduction script
# ---------------------------------------------------------------------------------------------
def test_reproduce_thesis_quick(tmp_path):
    from train import reproduce_thesis

    out = tmp_path / "thesis"
    code = reproduce_thesis.main(["--out", str(out), "--quick", "--seed", "0"])
    assert code == 0
    for name in ("fig_6_13_local_aggregation.png", "fig_local_radius_vs_bound.png",
                 "fig_local_finite_time.png", "fig_6_14_usv_path_following.png",
                 "fig_6_15_usv_speeds_errors.png", "fig_6_16_usv_obstacle.png",
                 "fig_6_17_saturated_obstacles.png", "fig_saturated_speeds.png",
                 "fig_saturated_clearance.png", "fig_saturated_radius_vs_bound.png"):
        path = out / name
        assert path.exists() and path.stat().st_size > 5000, name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = json.loads((out / "thesis_metrics.json").read_text())["rows"]
    assert len(rows) >= 25
    assert all(r["holds"] for r in rows), [r for r in rows if not r["holds"]]
    theorems = " ".join(r["theorem"] for r in rows)
    for key in ("Lemma 3.2.1", "Thm 3.2.2", "Thm 3.2.3", "Thm 3.3.1", "Thm 3.3.4", "Thm 3.3.5",
                "Remark 3.3.2", "Thm 4.1.1", "Thm 4.1.2", "§3.3.3 finite time", "§4.1.3", "§4.2",
                "§3.4 path following"):
        assert key in theorems, key
    table = (out / "thesis_table.md").read_text()
    assert "| NO |" not in table and table.count("| yes |") == len(rows)


@pytest.mark.slow
def test_reproduce_thesis_full(tmp_path):
    """The full Chapter 6 reproduction (4 swarms per run, the horizons of theory §8)."""
    from train import reproduce_thesis

    out = tmp_path / "thesis_full"
    assert reproduce_thesis.main(["--out", str(out), "--seed", "1"]) == 0
    rows = json.loads((out / "thesis_metrics.json").read_text())["rows"]
    assert all(r["holds"] for r in rows), [r for r in rows if not r["holds"]]
