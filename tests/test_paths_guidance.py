"""Paths by arc length and the virtual-target guidance law (docs/theory.md §3.4.1-§3.4.2, §9 item 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from swarm_marl.core.guidance import GuidanceGains, frenet_errors, guidance_step
from swarm_marl.core.paths import (
    Circle,
    Lemniscate,
    Path,
    StraightLine,
    Waypoints,
    make_path,
    wrap_angle,
)

SQUARE = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]

PATHS = {
    "line": StraightLine(start=(1.0, -2.0), heading=0.7),
    "circle_ccw": Circle(center=(3.0, 1.0), radius=7.0),
    "circle_cw": Circle(center=(-1.0, 0.0), radius=4.0, ccw=False),
    "gerono": Lemniscate(center=(2.0, -1.0), scale=10.0),
    "bernoulli": Lemniscate(scale=6.0, form="bernoulli"),
    "waypoints_open": Waypoints(points=[[0, 0], [10, 0], [14, 9], [3, 12], [-2, 5]],
                                corner_radius=2.0),
    "waypoints_closed": Waypoints(points=SQUARE, closed=True, corner_radius=4.0),
}


def _abscissae(path: Path, rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Random abscissae, away (> 1e-3) from curvature jumps of piecewise paths."""
    hi = path.length if math.isfinite(path.length) else 60.0
    lo = -5.0 if not path.closed else 0.0
    s = rng.uniform(lo, hi, n)
    if isinstance(path, Waypoints):
        bp = path.breakpoints
        if not path.closed:
            bp = np.append(bp, path.length)
        far = np.min(np.abs(s[:, None] - bp[None, :]), axis=1) > 1e-3
        s = s[far]
    return s


@pytest.mark.parametrize("name", sorted(PATHS))
def test_tangent_and_curvature_match_finite_differences(name, rng):
    path = PATHS[name]
    s = _abscissae(path, rng)
    h = 1e-5
    dp = (path.point(s + h) - path.point(s - h)) / (2 * h)
    # unit speed and dP/ds = [cos ψ_p, sin ψ_p]
    np.testing.assert_allclose(np.linalg.norm(dp, axis=-1), 1.0, atol=1e-7)
    np.testing.assert_allclose(dp, path.tangent(s), atol=1e-7)
    # dψ_p/ds = c_c
    dpsi = wrap_angle(path.tangent_angle(s + h) - path.tangent_angle(s - h)) / (2 * h)
    np.testing.assert_allclose(dpsi, path.curvature(s), atol=1e-5)
    # frame() agrees with the separate methods
    pt, psi, cc = path.frame(s)
    np.testing.assert_allclose(pt, path.point(s), atol=1e-12)
    np.testing.assert_allclose(wrap_angle(psi - path.tangent_angle(s)), 0.0, atol=1e-12)
    np.testing.assert_allclose(cc, path.curvature(s), atol=1e-12)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_vectorized_over_any_shape(name):
    path = PATHS[name]
    s = np.linspace(0.0, 5.0, 12).reshape(3, 4)
    assert path.point(s).shape == (3, 4, 2)
    assert path.tangent_angle(s).shape == (3, 4)
    assert path.curvature(s).shape == (3, 4)
    assert path.point(1.5).shape == (2,)
    np.testing.assert_allclose(path.point(s)[1, 2], path.point(s[1, 2]), atol=1e-12)
    assert path.project(path.point(s)).shape == (3, 4)
    assert np.all(np.abs(path.tangent_angle(s)) <= math.pi)


@pytest.mark.parametrize("name", [n for n in sorted(PATHS) if PATHS[n].closed])
def test_closed_paths_are_periodic(name):
    path = PATHS[name]
    s = np.linspace(0.0, path.length, 37)
    np.testing.assert_allclose(path.point(s + path.length), path.point(s), atol=1e-9)
    np.testing.assert_allclose(path.point(path.length), path.point(0.0), atol=1e-9)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_project_inverts_point(name, rng):
    path = PATHS[name]
    s = _abscissae(path, rng, 200)
    if isinstance(path, Lemniscate):
        # the figure-eight crosses itself at s = L/4 and 3L/4: the closest point is ambiguous
        L = path.length
        s = s[(np.abs(s - L / 4) > 1.0) & (np.abs(s - 3 * L / 4) > 1.0)]
    if isinstance(path, Waypoints) and not path.closed:
        s = s[s >= 0.0]     # projection searches [0, length] plus a short extension
    got = path.project(path.point(s))
    want = np.mod(s, path.length) if path.closed else s
    np.testing.assert_allclose(got, want, atol=1e-7)
    # points slightly off the path along the normal project to the same abscissa
    off = path.point(s) + 0.05 * path.normal(s)
    got = path.project(off)
    err = np.abs(got - want)
    if path.closed:
        err = np.minimum(err, path.length - err)
    assert err.max() < 1e-6


def test_known_lengths_and_curvatures():
    assert math.isinf(PATHS["line"].length)
    np.testing.assert_allclose(PATHS["line"].curvature(np.arange(3.0)), 0.0)
    c = Circle(radius=7.0)
    assert c.length == pytest.approx(2 * math.pi * 7.0)
    np.testing.assert_allclose(c.curvature(np.arange(3.0)), 1 / 7.0)
    np.testing.assert_allclose(Circle(radius=4.0, ccw=False).curvature(0.0), -0.25)
    # CCW circle from (R, 0) heads +y; CW heads -y
    assert float(c.tangent_angle(0.0)) == pytest.approx(math.pi / 2)
    assert float(Circle(radius=4.0, ccw=False).tangent_angle(0.0)) == pytest.approx(-math.pi / 2)
    # lemniscate of Bernoulli: perimeter = 2ϖa, ϖ the lemniscate constant
    varpi = 2.62205755429211981046
    assert Lemniscate(scale=6.0, form="bernoulli").length == pytest.approx(2 * varpi * 6.0,
                                                                          rel=1e-12)
    # Gerono: independent adaptive quadrature of the speed
    g = Lemniscate(scale=10.0)
    ref, _ = quad(lambda t: 10.0 * math.hypot(math.sin(t), math.cos(2 * t)), 0, 2 * math.pi,
                  limit=200, epsabs=1e-13, epsrel=1e-13)
    assert g.length == pytest.approx(ref, rel=1e-11)
    # filleted square: 4 straight pieces of 20 - 2ρ and a full circle of radius ρ
    sq = PATHS["waypoints_closed"]
    assert sq.length == pytest.approx(4 * (20 - 8) + 2 * math.pi * 4, rel=1e-12)


def test_waypoints_are_c1_with_finite_curvature():
    for path in (PATHS["waypoints_open"], PATHS["waypoints_closed"]):
        bp = path.breakpoints[1:]
        e = 1e-9
        np.testing.assert_allclose(path.point(bp - e), path.point(bp + e), atol=1e-7)
        np.testing.assert_allclose(wrap_angle(path.tangent_angle(bp - e)
                                              - path.tangent_angle(bp + e)), 0.0, atol=1e-7)
        s = np.linspace(-3.0, path.length + 3.0, 5001)
        assert np.all(np.abs(path.curvature(s)) <= 1.0 / 1e-3)
        assert np.all(np.isfinite(path.curvature(s)))
    # open path: the ends are the first and last waypoints, extended along the end tangents
    op = PATHS["waypoints_open"]
    np.testing.assert_allclose(op.point(0.0), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(op.point(op.length), [-2.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(op.point(-2.0), [-2.0, 0.0], atol=1e-12)
    # the largest curvature is 1/corner_radius where segments are long enough
    assert np.abs(op.curvature(np.linspace(0, op.length, 5000))).max() <= 1 / 2.0 + 1e-12


def test_make_path_specs_and_errors():
    assert isinstance(make_path("line"), StraightLine)
    assert make_path("circle") == Circle()
    assert isinstance(make_path("lemniscate"), Lemniscate)
    c = Circle(radius=3.0)
    assert make_path(c) is c
    w = make_path({"kind": "waypoints", "points": SQUARE, "closed": True})
    assert isinstance(w, Waypoints) and w.closed
    assert make_path({"kind": "circle", "radius": 2.0, "ccw": False}) == Circle(radius=2.0,
                                                                                ccw=False)
    with pytest.raises(ValueError, match="path"):
        make_path("spiral")
    with pytest.raises(ValueError, match="points"):
        make_path("waypoints")
    with pytest.raises(ValueError, match="kind"):
        make_path({"radius": 3.0})
    with pytest.raises(ValueError, match="radiu"):
        make_path({"kind": "circle", "radiu": 3.0})
    with pytest.raises(ValueError, match="path.radius"):
        make_path({"kind": "circle", "radius": 0.0})
    with pytest.raises(ValueError, match="path.points"):
        make_path({"kind": "waypoints", "points": []})
    with pytest.raises(ValueError, match="path.points"):
        Waypoints(points=[[0, 0]])
    with pytest.raises(ValueError, match="path.points"):
        Waypoints(points=[[0, 0], [1, 0]], closed=True)
    with pytest.raises(ValueError, match="equal waypoints"):
        Waypoints(points=[[0, 0], [1, 0], [1, 0], [2, 3]])
    with pytest.raises(ValueError, match="reverses direction"):
        Waypoints(points=[[0, 0], [5, 0], [1, 0]])
    with pytest.raises(ValueError, match="path.form"):
        Lemniscate(form="hippopede")
    with pytest.raises(ValueError, match="path.start"):
        StraightLine(start=(0.0, np.nan))
    with pytest.raises(ValueError, match="path must be"):
        make_path(3.0)
    # frozen, hashable, picklable
    import pickle

    g = Lemniscate(scale=4.0)
    g2 = pickle.loads(pickle.dumps(g))
    assert g2 == g and hash(g2) == hash(g)
    np.testing.assert_allclose(g2.point(1.3), g.point(1.3))


# ---------------------------------------------------------------------------------------------
# guidance
# ---------------------------------------------------------------------------------------------
def test_gains_validation():
    GuidanceGains(speed=1.0, k1=1.0, k2=1.0, k_phi=0.1, psi_a=math.pi / 4)
    for kw, name in [({"psi_a": math.pi / 2}, "psi_a"), ({"psi_a": 0.0}, "psi_a"),
                     ({"psi_a": 2.0}, "psi_a"), ({"speed": 0.0}, "speed"), ({"k1": -1.0}, "k1"),
                     ({"k2": 0.0}, "k2"), ({"k_phi": 0.0}, "k_phi"), ({"k1": np.nan}, "k1")]:
        with pytest.raises(ValueError, match=name):
            GuidanceGains(**kw)


def test_frenet_errors_known_answer():
    path = Circle(radius=60.0)
    # 40 m outside the CCW circle, at the target: s1 = 0, y1 = -40 (right of the path)
    s1, y1, pt = frenet_errors(path, np.array([0.0]), np.array([[100.0, 0.0]]), np.array([0.0]))
    np.testing.assert_allclose([s1[0], y1[0], pt[0]], [0.0, -40.0, -math.pi / 2], atol=1e-12)
    line = StraightLine(heading=math.pi / 2)
    s1, y1, pt = frenet_errors(line, np.array([1.0]), np.array([[-2.0, 4.0]]),
                               np.array([math.pi]))
    np.testing.assert_allclose([s1[0], y1[0], pt[0]], [3.0, 2.0, math.pi / 2], atol=1e-12)


def _reference_step(path, g, s, psi_hat, xb, dt):
    """The theory §3.4.2 "Discrete form" pseudo-code, transcribed line by line, one vehicle."""
    p = path.point(s)
    psi_p = float(path.tangent_angle(s))
    t = np.array([math.cos(psi_p), math.sin(psi_p)])
    n = np.array([-math.sin(psi_p), math.cos(psi_p)])
    s1, y1 = float((xb - p) @ t), float((xb - p) @ n)
    psit = (psi_hat - psi_p + math.pi) % (2 * math.pi) - math.pi
    cc = float(path.curvature(s))
    sdot = g.speed * math.cos(psit) + g.k2 * s1
    y1dot = -cc * sdot * s1 + g.speed * math.sin(psit)
    phi = -g.psi_a * math.tanh(g.k_phi * y1)
    phidot = -g.psi_a * g.k_phi * (1 - math.tanh(g.k_phi * y1) ** 2) * y1dot
    rr = phidot - g.k1 * (psit - phi) + cc * sdot
    ug = g.speed * np.array([math.cos(psi_hat), math.sin(psi_hat)])
    return ug, s + dt * sdot, psi_hat + dt * rr


@pytest.mark.parametrize("name", ["circle_ccw", "circle_cw", "gerono", "waypoints_open", "line"])
def test_guidance_step_follows_the_discrete_form(name, rng):
    path, g = PATHS[name], GuidanceGains(speed=0.7, k1=1.3, k2=0.8, k_phi=0.3, psi_a=1.0)
    B = 6
    s = rng.uniform(0.0, 20.0, B)
    psi = rng.uniform(-math.pi, math.pi, B)
    xb = path.point(s) + rng.normal(scale=3.0, size=(B, 2))
    ug, s_next, psi_next, info = guidance_step(path, g, s, psi, xb, 0.05)
    assert ug.shape == (B, 2) and s_next.shape == (B,) and psi_next.shape == (B,)
    for b in range(B):
        ref_u, ref_s, ref_psi = _reference_step(path, g, s[b], psi[b], xb[b], 0.05)
        np.testing.assert_allclose(ug[b], ref_u, atol=1e-12)
        assert s_next[b] == pytest.approx(ref_s, abs=1e-10)
        assert float(wrap_angle(psi_next[b] - ref_psi)) == pytest.approx(0.0, abs=1e-10)
    assert np.all((psi_next >= -math.pi) & (psi_next < math.pi))
    np.testing.assert_allclose(np.linalg.norm(ug, axis=-1), 0.7)
    assert set(info) >= {"s1", "y1", "psi_tilde", "r", "sdot"}
    with pytest.raises(ValueError, match="dt"):
        guidance_step(path, g, s, psi, xb, 0.0)
    with pytest.raises(ValueError, match="xb"):
        guidance_step(path, g, s, psi, xb[:, :1], 0.05)


def test_spec_closed_loop_unicycle_converges():
    """Theory §3.4.2 proposed test, guidance alone: x̄ moves exactly with u_g (dx̄/dt = u_g).

    R = 60 m CCW circle, start 40 m outside, U = 1, k1 = k2 = 1, k_φ = 0.1, ψ_a = π/4,
    dt = 0.05, T = 600 s; theory §9 item 14 bounds |y1|, |s1| < 0.05 m, |ψ̃| < 1e-2 rad.
    """
    path = Circle(radius=60.0)
    g = GuidanceGains(speed=1.0, k1=1.0, k2=1.0, k_phi=0.1, psi_a=math.pi / 4)
    dt = 0.05
    xb = np.array([[100.0, 0.0], [100.0, 0.0], [0.0, -100.0], [30.0, 0.0]])
    s = path.project(xb)
    psi = np.array([math.pi / 2, -2.0, 0.5, math.pi])      # several initial headings
    entry = np.full(4, np.inf)                              # first time with |y1| < 0.5 m
    for k in range(int(600 / dt)):
        ug, s, psi, info = guidance_step(path, g, s, psi, xb, dt)
        xb = xb + dt * ug
        entry = np.where(np.isinf(entry) & (np.abs(info["y1"]) < 0.5), k * dt, entry)
    s1, y1, pt = frenet_errors(path, s, xb, psi)
    # theory §3.4.2 (swarm run): |y1| < 0.5 m after 83 s; the bare unicycle enters within 100 s
    assert np.all(entry < 100.0), entry
    assert np.all(np.abs(y1) < 0.05) and np.all(np.abs(s1) < 0.05)
    assert np.all(np.abs(pt) < 1e-2)
    # the target moves at the vehicle speed once converged
    assert np.all(np.abs(info["sdot"] - 1.0) < 1e-2)


@pytest.mark.parametrize("name", ["gerono", "waypoints_closed", "line"])
def test_closed_loop_other_paths(name):
    path = PATHS[name]
    g = GuidanceGains(speed=0.4, k_phi=0.4)
    dt = 0.05
    s0 = np.array([1.0, 7.0])
    xb = path.point(s0) + np.array([[0.0, -3.0], [2.0, 2.0]])
    s = path.project(xb)
    psi = path.tangent_angle(s)
    for _ in range(3000):
        ug, s, psi, info = guidance_step(path, g, s, psi, xb, dt)
        xb = xb + dt * ug
    s1, y1, pt = frenet_errors(path, s, xb, psi)
    assert np.all(np.abs(y1) < 0.05) and np.all(np.abs(s1) < 0.05)
    assert np.all(np.abs(pt) < 2e-2)
