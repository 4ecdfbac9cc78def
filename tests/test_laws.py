"""The pure control laws (baselines.laws) against slow double-loop references (docs/theory.md §3.2-§4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import laws
from swarm_marl.core import Interaction, ObstacleSet

EXP = Interaction("exponential", a=1.0, b=20.0, c=0.2)
INV = Interaction("inverse_square", a=1.0, b=0.5)


# ---------------------------------------------------------------------------------------------
# slow references: one robot, one neighbour, one obstacle at a time
# ---------------------------------------------------------------------------------------------
def g_ref(inter: Interaction, y: np.ndarray) -> np.ndarray:
    """g(y) = -y [g_a - g_r] (Eq. 3.1.5), written out per family."""
    rho = math.sqrt(float(y @ y))
    if inter.family == "exponential":
        gr = inter.b * math.exp(-rho * rho / inter.c)
    else:
        rr = max(rho, inter.min_distance)
        gr = inter.b / (rr * rr)
    return -y * (inter.a - gr)


def rep_ref(x, v, b_o, r_o, cutoff):
    d = x - v
    rho = max(math.sqrt(float(d @ d)), laws.RHO_FLOOR)
    if cutoff == "smooth":
        return d * b_o * max(1 / rho**2 - 1 / r_o**2, 0.0)
    return d * b_o / rho**2 if rho <= r_o else 0 * d


def closest_disc_ref(x, centers, radii):
    best, sd_best = None, math.inf
    for c, r in zip(centers, radii, strict=True):
        rel = x - c
        n = math.sqrt(float(rel @ rel))
        sd = n - r
        if sd < sd_best:
            sd_best, best = sd, c + r * rel / n
    return best, sd_best


def law_ref(pos, inter, radius=None, k=None, discs=None, r_o=None, b_o=5.0, cutoff="smooth",
            mode="total", adjacency=None, u_g=None):
    """Slow double loop over robots and neighbours for every law of baselines.laws."""
    b, n, d = pos.shape
    out = np.zeros_like(pos)
    for s in range(b):
        for i in range(n):
            u = np.zeros(d)
            for j in range(n):
                if j == i:
                    continue
                rho = np.linalg.norm(pos[s, i] - pos[s, j])
                nb = (adjacency[s, i, j] if adjacency is not None
                      else (radius is None or rho <= radius))
                if nb:
                    gij = g_ref(inter, pos[s, i] - pos[s, j])
                    if mode == "per_pair":
                        gij = k * gij / (1 + np.linalg.norm(gij))
                    u += gij
            uo = np.zeros(d)
            if discs is not None:
                centers, radii = discs
                if mode == "per_obstacle":
                    for c, r in zip(centers, radii, strict=True):
                        v, sd = closest_disc_ref(pos[s, i], [c], [r])
                        if sd <= r_o:
                            uo += rep_ref(pos[s, i], v, b_o, r_o, cutoff)
                else:
                    v, sd = closest_disc_ref(pos[s, i], centers, radii)
                    if sd <= r_o:
                        uo += rep_ref(pos[s, i], v, b_o, r_o, cutoff)
            if u_g is not None:
                out[s, i] = u + u_g[s] + uo
            elif k is None:
                out[s, i] = u
            elif mode == "per_pair":
                out[s, i] = u + (k * uo / (1 + np.linalg.norm(uo)) if discs is not None else 0)
            else:
                tot = u + uo
                out[s, i] = k * tot / (1 + np.linalg.norm(tot))
    return out


@pytest.fixture
def pos(rng):
    return rng.uniform(-1.5, 1.5, size=(3, 7, 2))


DISCS = (np.array([[0.0, 0.0], [1.2, -0.4]]), np.array([0.3, 0.2]))


def disc_set():
    return ObstacleSet(disc_centers=DISCS[0], disc_radii=DISCS[1])


# ---------------------------------------------------------------------------------------------
# fast == slow
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("inter", [EXP, INV], ids=["exponential", "inverse_square"])
def test_gazi_passino_matches_reference(pos, inter):
    np.testing.assert_allclose(laws.gazi_passino(pos, inter), law_ref(pos, inter), rtol=1e-10,
                               atol=1e-10)


@pytest.mark.parametrize("radius", [0.8, 1.5, 10.0])
def test_local_aggregation_matches_reference(pos, radius):
    np.testing.assert_allclose(laws.local_aggregation(pos, EXP, radius),
                               law_ref(pos, EXP, radius), rtol=1e-10, atol=1e-10)


def test_local_aggregation_fixed_topology_ignores_radius(pos, rng):
    adj = rng.random((3, 7, 7)) < 0.5
    adj = adj | np.swapaxes(adj, 1, 2)
    got = laws.local_aggregation(pos, EXP, 1e-3, adjacency=adj)
    np.testing.assert_allclose(got, law_ref(pos, EXP, adjacency=adj), rtol=1e-10, atol=1e-10)


def test_neighbor_input_is_the_same_sum_as_interaction_forces(pos):
    """The observation-form kernel (relative positions) equals the matrix kernel."""
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # x_j - x_i
    dist = np.linalg.norm(rel, axis=-1)
    mask = (dist <= 1.2) & ~np.eye(7, dtype=bool)
    np.testing.assert_allclose(laws.neighbor_input(EXP, rel, mask),
                               laws.local_aggregation(pos, EXP, 1.2), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("cutoff", ["smooth", "hard"])
@pytest.mark.parametrize("per_obstacle", [True, False])
def test_saturated_aggregation_matches_reference(pos, cutoff, per_obstacle):
    got = laws.saturated_aggregation(pos, EXP, 1.5, 0.5, disc_set(), 0.6, 5.0, cutoff,
                                     per_obstacle=per_obstacle)
    ref = law_ref(pos, EXP, 1.5, 0.5, DISCS, 0.6, 5.0, cutoff,
                  mode="per_obstacle" if per_obstacle else "total")
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("per_pair", [False, True])
@pytest.mark.parametrize("cutoff", ["smooth", "hard"])
def test_virtual_robot_matches_reference(pos, per_pair, cutoff):
    got = laws.virtual_robot(pos, EXP, 1.5, 0.5, disc_set(), 0.6, 5.0, cutoff, per_pair=per_pair)
    ref = law_ref(pos, EXP, 1.5, 0.5, DISCS, 0.6, 5.0, cutoff,
                  mode="per_pair" if per_pair else "total")
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)


def test_swarm_path_following_matches_reference(pos, rng):
    u_g = rng.normal(size=(3, 2))
    np.testing.assert_allclose(laws.swarm_path_following(pos, EXP, 1.5, u_g),
                               law_ref(pos, EXP, 1.5, u_g=u_g), rtol=1e-10, atol=1e-12)
    # with an obstacle: the unsaturated single-virtual-robot repulsion is added
    got = laws.swarm_path_following(pos, EXP, 1.5, u_g, obstacles=disc_set(), obstacle_range=0.6)
    ref = law_ref(pos, EXP, 1.5, u_g=u_g, discs=DISCS, r_o=0.6)
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)


def test_batched_equals_per_swarm(pos):
    obs = disc_set()
    for fn in (lambda p: laws.gazi_passino(p, EXP),
               lambda p: laws.local_aggregation(p, EXP, 1.2),
               lambda p: laws.saturated_aggregation(p, EXP, 1.2, 0.5, obs, 0.6),
               lambda p: laws.virtual_robot(p, EXP, 1.2, 0.5, obs, 0.6, per_pair=True)):
        full = fn(pos)
        for s in range(pos.shape[0]):
            np.testing.assert_array_equal(full[s], fn(pos[s:s + 1])[0])


def test_batched_obstacle_layouts_mixing_kinds(rng):
    """Per-swarm layouts with discs and walls: finite, and the 4.1.4 sum over sensed obstacles
    is the sum over every obstacle of :meth:`ObstacleSet.query`."""
    pos = rng.uniform(-2, 2, size=(2, 5, 2))
    obs = ObstacleSet(disc_centers=rng.uniform(-2, 2, (2, 3, 2)), disc_radii=np.full((2, 3), 0.2),
                      wall_starts=rng.uniform(-2, 2, (2, 1, 2)), wall_ends=rng.uniform(-2, 2, (2, 1, 2)),
                      wall_half_widths=np.full((2, 1), 0.05))
    for per_obstacle in (True, False):
        v = laws.saturated_aggregation(pos, EXP, 1.5, 0.5, obs, 1.0, per_obstacle=per_obstacle)
        assert v.shape == pos.shape and np.all(np.isfinite(v))
    pts, sd = obs.query(pos)
    want = laws.obstacle_repulsion(pts - pos[..., None, :], sd <= 1.0, 5.0, 1.0).sum(axis=-2)
    np.testing.assert_allclose(laws.obstacle_inputs(pos, obs, 1.0, 5.0, per_obstacle=True), want,
                               rtol=1e-12, atol=1e-12)


def test_the_two_obstacle_readings_differ_only_with_two_obstacles_sensed():
    """4.1.4 sums a virtual robot per sensed obstacle, 4.2 keeps the closest: equal with one
    obstacle in range, different with two (known answer at the middle of a gap: the two
    repulsions cancel under 4.1.4, the closest one pushes under 4.2)."""
    two = ObstacleSet(disc_centers=[[0.0, 0.0], [0.0, 2.0]], disc_radii=[0.5, 0.5])
    pos = np.array([[[0.0, 1.0], [-1.2, -0.2], [6.0, 6.0]]])   # mid-gap, one disc, none
    kw = dict(obstacles=two, obstacle_range=1.0, adjacency=np.zeros((3, 3), bool))
    v41 = laws.saturated_aggregation(pos, EXP, 1.5, 0.5, per_obstacle=True, **kw)[0]
    v42 = laws.virtual_robot(pos, EXP, 1.5, 0.5, **kw)[0]
    np.testing.assert_allclose(v41[0], 0.0, atol=1e-12)
    u = 5.0 * (1 / 0.25 - 1.0) * 0.5                 # b_o (1/ρ² - 1/r_o²) ρ at ρ = 0.5, upwards
    np.testing.assert_allclose(v42[0], [0.0, 0.5 * u / (1 + u)], rtol=1e-12)  # tie: disc 0
    np.testing.assert_array_equal(v41[1:], v42[1:])
    assert np.linalg.norm(v41[1]) > 0 and np.all(v41[2] == 0)


# ---------------------------------------------------------------------------------------------
# properties
# ---------------------------------------------------------------------------------------------
def test_symmetric_laws_have_zero_mean_velocity(pos):
    """Σ_i ẋ_i = 0 (g is odd and the graph symmetric): Lemma 3.2.1 at every instant."""
    for v in (laws.gazi_passino(pos, EXP), laws.local_aggregation(pos, EXP, 1.0),
              laws.gazi_passino(pos, INV),
              laws.virtual_robot(pos, EXP, 1.0, 0.5, per_pair=True)):
        np.testing.assert_allclose(v.sum(axis=1), 0.0, atol=1e-12)
    # the total-input saturation does not preserve it (theory §10.2)
    sat = laws.saturated_aggregation(pos, EXP, 1.0, 0.5)
    assert np.abs(sat.sum(axis=1)).max() > 1e-3


def test_saturation_speed_strictly_below_k(rng):
    pos = rng.uniform(-50, 50, size=(4, 9, 2))
    obs = ObstacleSet(disc_centers=[[0.0, 0.0]], disc_radii=[1.0])
    for v in (laws.saturated_aggregation(pos, EXP, 200.0, 0.7, obs, 5.0, 1e6),
              laws.virtual_robot(pos, EXP, 200.0, 0.7, obs, 5.0, 1e6)):
        speed = np.linalg.norm(v, axis=-1)
        assert speed.max() < 0.7
        assert speed.max() > 0.69  # far from equilibrium the law runs near k


def test_direction_of_saturated_law_is_that_of_u(pos):
    u = laws.local_aggregation(pos, EXP, 1.3)
    v = laws.saturated_aggregation(pos, EXP, 1.3, 0.4)
    cos = np.einsum("...k,...k->...", u, v) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)


def test_alive_mask(pos):
    alive = np.ones(pos.shape[:2], bool)
    alive[:, 2] = False
    for fn in (lambda p, a: laws.gazi_passino(p, EXP, alive=a),
               lambda p, a: laws.local_aggregation(p, EXP, 1.5, alive=a),
               lambda p, a: laws.saturated_aggregation(p, EXP, 1.5, 0.5, alive=a),
               lambda p, a: laws.virtual_robot(p, EXP, 1.5, 0.5, alive=a)):
        v = fn(pos, alive)
        np.testing.assert_array_equal(v[:, 2], 0.0)
        # the dead robot does not influence the others: same as removing it
        keep = [i for i in range(pos.shape[1]) if i != 2]
        np.testing.assert_allclose(v[:, keep], fn(pos[:, keep], None), rtol=1e-12, atol=1e-14)


def test_coincident_robots_give_finite_velocities():
    pos = np.zeros((1, 3, 2))
    pos[0, 2] = [0.5, 0.0]
    for inter in (EXP, INV):
        assert np.all(np.isfinite(laws.gazi_passino(pos, inter)))
    obs = ObstacleSet(disc_centers=[[0.0, 0.0]], disc_radii=[0.5])  # robot 2 on the boundary
    assert np.all(np.isfinite(laws.virtual_robot(pos, EXP, 1.0, 0.5, obs, 0.6)))


# ---------------------------------------------------------------------------------------------
# obstacle repulsion (theory §4.1.4, §11.4)
# ---------------------------------------------------------------------------------------------
def test_smooth_cutoff_vanishes_continuously_at_range():
    r_o, b_o = 0.6, 5.0
    rho = np.array([0.1, 0.3, 0.6 - 1e-9, 0.6, 0.6 + 1e-9, 1.0])
    rel = np.stack([rho, np.zeros_like(rho)], axis=-1)  # v - x along +x
    rep = laws.obstacle_repulsion(rel, np.ones(6, bool), b_o, r_o, "smooth")
    # magnitude ρ b_o (1/ρ² - 1/r_o²), pointing away from the obstacle (-x)
    np.testing.assert_allclose(rep[:, 0], -rho * b_o * np.maximum(1 / rho**2 - 1 / r_o**2, 0))
    assert np.all(rep[:, 1] == 0)
    assert abs(rep[2, 0]) < 1e-6 and rep[3, 0] == 0 and rep[4, 0] == 0 and rep[5, 0] == 0


def test_hard_cutoff_jumps_at_range():
    r_o, b_o = 0.6, 5.0
    rel = np.array([[0.6, 0.0], [0.6 + 1e-9, 0.0]])
    rep = laws.obstacle_repulsion(rel, np.ones(2, bool), b_o, r_o, "hard")
    np.testing.assert_allclose(rep[0], [-b_o / 0.6, 0.0])  # jump of b_o/r_o (theory §4.1.4)
    np.testing.assert_array_equal(rep[1], [0.0, 0.0])


def test_inactive_virtual_robots_contribute_nothing():
    rel = np.array([[0.1, 0.0]])
    np.testing.assert_array_equal(laws.obstacle_repulsion(rel, np.zeros(1, bool), 5.0, 0.6), 0)


@pytest.mark.parametrize("cutoff", ["smooth", "hard"])
def test_obstacle_potential_is_the_repulsion_potential(cutoff):
    """-∇_x U_o(||x - v||) equals the repulsion (finite differences), away from the cut-off."""
    v = np.array([0.0, 0.0])
    x = np.array([0.21, 0.17])
    h = 1e-6
    grad = np.zeros(2)
    for m in range(2):
        e = np.zeros(2)
        e[m] = h
        up = laws.obstacle_potential(np.linalg.norm(x + e - v), 5.0, 0.6, cutoff)
        dn = laws.obstacle_potential(np.linalg.norm(x - e - v), 5.0, 0.6, cutoff)
        grad[m] = (up - dn) / (2 * h)
    rep = laws.obstacle_repulsion(v - x, True, 5.0, 0.6, cutoff)
    np.testing.assert_allclose(-grad, rep, rtol=1e-6)
    assert laws.obstacle_potential(0.7, 5.0, 0.6, cutoff) == 0.0
    np.testing.assert_allclose(laws.obstacle_potential(0.6 - 1e-12, 5.0, 0.6, cutoff), 0.0,
                               atol=1e-9)


def test_goal_input():
    d = np.array([[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(laws.goal_input(d, 2.0), 2 * d)
    np.testing.assert_allclose(laws.goal_input(d, 2.0, np.array([[0.25], [3.0]])),
                               [[0.5, 0.0], [0.0, 2.0]])


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("call, match", [
    (lambda p: laws.saturated_aggregation(p, EXP, 1.0, 0.0), "k must"),
    (lambda p: laws.saturated_aggregation(p, EXP, 1.0, -1.0), "k must"),
    (lambda p: laws.virtual_robot(p, EXP, 1.0, 0.5, cutoff="soft"), "cutoff"),
    (lambda p: laws.virtual_robot(p, EXP, 1.0, 0.5, obstacles="disc"), "obstacles"),
    (lambda p: laws.virtual_robot(p, EXP, 1.0, 0.5, obstacle_range=0.0), "obstacle_range"),
    (lambda p: laws.virtual_robot(p, EXP, 1.0, 0.5, obstacle_gain=-1.0), "obstacle_gain"),
    (lambda p: laws.local_aggregation(p, EXP, 0.0), "radius"),
    (lambda p: laws.local_aggregation(p, EXP, 1.0, adjacency=np.ones((3, 3), bool)), "adjacency"),
    (lambda p: laws.swarm_path_following(p, EXP, 1.0, np.zeros(3)), "u_g"),
    (lambda p: laws.swarm_path_following(p, EXP, 1.0, np.zeros(2), cutoff="soft"), "cutoff"),
    (lambda p: laws.swarm_path_following(p, EXP, 1.0, np.zeros(2), obstacles=ObstacleSet(),
                                         obstacle_gain=-1.0), "obstacle_gain"),
    (lambda p: laws.gazi_passino(p, EXP, alive=np.ones(3, bool)), "alive"),
    (lambda p: laws.gazi_passino(np.full_like(p, np.nan), EXP), "finite"),
    (lambda p: laws.gazi_passino(p[0, 0], EXP), "shape"),
])
def test_bad_input_raises(pos, call, match):
    with pytest.raises(ValueError, match=match):
        call(pos)
