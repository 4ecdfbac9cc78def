"""Obstacle kernels (thesis Secs. 4.1.4, 4.2; docs/theory.md §4.2, §11.4): closest boundary points.

The closest point ("virtual robot") must lie on the obstacle boundary and minimise the
distance to the robot, checked against dense boundary sampling; the signed distance is
negative inside, positive outside, and nothing is NaN at degenerate positions.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_marl.core import ObstacleSet, closest_obstacle
from swarm_marl.core.obstacles import closest_boundary, sense_obstacles

FAST = settings(max_examples=30, deadline=None, derandomize=True, database=None)
SAMPLES = 4000


def _seg_dist(p, a, b):
    """Distance from point(s) ``p`` (..., 2) to the segment [a, b]."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _disc_boundary(c, r):
    th = np.linspace(0, 2 * np.pi, SAMPLES, endpoint=False)
    return c + r * np.stack([np.cos(th), np.sin(th)], -1), 2 * np.pi * r / SAMPLES


def _box_boundary(lo, hi):
    t = np.linspace(0, 1, SAMPLES // 4)[:, None]
    x0, y0 = lo
    x1, y1 = hi
    edges = [np.array([x0, y0]) + t * np.array([x1 - x0, 0]),
             np.array([x0, y1]) + t * np.array([x1 - x0, 0]),
             np.array([x0, y0]) + t * np.array([0, y1 - y0]),
             np.array([x1, y0]) + t * np.array([0, y1 - y0])]
    return np.concatenate(edges), float(max(hi - lo)) / (SAMPLES // 4 - 1)


def _wall_boundary(a, b, hw):
    t = np.linspace(0, 1, SAMPLES)[:, None]
    seg = a + t * (b - a)
    length = float(np.linalg.norm(b - a))
    if hw == 0:
        return seg, length / (SAMPLES - 1)
    ab = b - a
    normal = np.array([-ab[1], ab[0]]) / max(length, 1e-300)
    th = np.linspace(0, 2 * np.pi, SAMPLES, endpoint=False)
    circ = hw * np.stack([np.cos(th), np.sin(th)], -1)
    caps = np.concatenate([a + circ, b + circ])
    caps = caps[_seg_dist(caps, a, b) >= hw * (1 - 1e-9)]
    pts = np.concatenate([seg + hw * normal, seg - hw * normal, caps])
    return pts, max(length / (SAMPLES - 1), 2 * np.pi * hw / SAMPLES)


def _random_set(gen, m_disc, m_box, m_wall, dim=2):
    lo = gen.uniform(-4, 3, (m_box, dim))
    ws = gen.uniform(-4, 4, (m_wall, dim))
    return ObstacleSet(
        dim=dim,
        disc_centers=gen.uniform(-4, 4, (m_disc, dim)),
        disc_radii=gen.uniform(0.2, 2.0, m_disc),
        box_lows=lo,
        box_highs=lo + gen.uniform(0.3, 3.0, (m_box, dim)),
        wall_starts=ws,
        wall_ends=ws + gen.uniform(-3, 3, (m_wall, dim)),
        wall_half_widths=gen.choice([0.0, 0.1, 0.5], m_wall),
    )


@st.composite
def obstacle_fields_2d(draw):
    """Random 2-D discs, boxes or walls and robot positions around (and inside) them."""
    gen = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    counts = [0, 0, 0]
    counts[draw(st.integers(0, 2))] = draw(st.integers(1, 4))
    obs = _random_set(gen, *counts)
    pos = gen.uniform(-6, 6, (draw(st.integers(1, 8)), 2))
    return obs, pos


def _boundaries(obs):
    out = []
    for c, r in zip(obs.disc_centers, obs.disc_radii, strict=True):
        out.append(("disc", _disc_boundary(c, r), lambda p, c=c, r=r: np.linalg.norm(p - c) < r,
                    lambda q, c=c, r=r: abs(np.linalg.norm(q - c) - r)))
    for lo, hi in zip(obs.box_lows, obs.box_highs, strict=True):
        out.append(("box", _box_boundary(lo, hi),
                    lambda p, lo=lo, hi=hi: bool(np.all(p > lo) and np.all(p < hi)),
                    lambda q, lo=lo, hi=hi: (np.abs(np.clip(q, lo, hi) - q).max()
                                             + min(np.abs(q - lo).min(), np.abs(q - hi).min()))))
    for a, b, hw in zip(obs.wall_starts, obs.wall_ends, obs.wall_half_widths,
                        strict=True):
        out.append(("wall", _wall_boundary(a, b, hw),
                    lambda p, a=a, b=b, hw=hw: _seg_dist(p, a, b) < hw,
                    lambda q, a=a, b=b, hw=hw: abs(_seg_dist(q, a, b) - hw)))
    return out


@FAST
@given(obstacle_fields_2d())
def test_closest_point_is_on_the_boundary_and_minimises_distance(field):
    obs, pos = field
    pts, sd = obs.query(pos[None])
    m = obs.count
    assert pts.shape == (1, len(pos), m, 2) and sd.shape == (1, len(pos), m)
    assert np.isfinite(pts).all() and np.isfinite(sd).all()
    for k, (_kind, (samples, spacing), inside, off_boundary) in enumerate(_boundaries(obs)):
        for i, p in enumerate(pos):
            q = pts[0, i, k]
            assert off_boundary(q) < 1e-9                        # on the boundary
            assert np.linalg.norm(p - q) == pytest.approx(abs(sd[0, i, k]), abs=1e-9)
            dense = np.linalg.norm(samples - p, axis=-1).min()
            assert abs(sd[0, i, k]) <= dense + 1e-9              # no sample is closer
            assert dense <= abs(sd[0, i, k]) + spacing           # and it is the minimum
            if inside(p):
                assert sd[0, i, k] <= 0
            elif abs(sd[0, i, k]) > 1e-9:
                assert sd[0, i, k] > 0


@pytest.mark.parametrize("counts", [(1, 1, 1), (2, 2, 2), (1, 3, 1), (1, 2, 3), (3, 2, 0)])
def test_mixed_kinds_concatenate_discs_boxes_walls(counts, rng):
    """A set of several kinds answers as the per-kind sets, in the order discs, boxes, walls."""
    obs = _random_set(rng, *counts)
    pos = rng.uniform(-6, 6, (2, 5, 2))
    pts, sd = obs.query(pos)
    parts = [ObstacleSet(dim=2, disc_centers=obs.disc_centers, disc_radii=obs.disc_radii),
             ObstacleSet(dim=2, box_lows=obs.box_lows, box_highs=obs.box_highs),
             ObstacleSet(dim=2, wall_starts=obs.wall_starts, wall_ends=obs.wall_ends,
                         wall_half_widths=obs.wall_half_widths)]
    want = [o.query(pos) for o in parts if o.count]
    assert obs.count == sum(counts)
    np.testing.assert_allclose(pts, np.concatenate([w[0] for w in want], axis=-2))
    np.testing.assert_allclose(sd, np.concatenate([w[1] for w in want], axis=-1))


@FAST
@given(st.integers(0, 2**32 - 1))
def test_three_d_spheres_and_boxes_closed_form(seed):
    gen = np.random.default_rng(seed)
    c = gen.uniform(-3, 3, (2, 3))
    r = gen.uniform(0.3, 2.0, 2)
    lo = gen.uniform(-3, 2, (2, 3))
    hi = lo + gen.uniform(0.5, 2.0, (2, 3))
    obs = ObstacleSet(dim=3, disc_centers=c, disc_radii=r, box_lows=lo, box_highs=hi)
    pos = gen.uniform(-5, 5, (1, 10, 3))
    pts, sd = obs.query(pos)
    for i, p in enumerate(pos[0]):
        for k in range(2):
            assert sd[0, i, k] == pytest.approx(np.linalg.norm(p - c[k]) - r[k])
            assert np.linalg.norm(pts[0, i, k] - c[k]) == pytest.approx(r[k])
            inside = np.all(p > lo[k]) and np.all(p < hi[k])
            want = -min((p - lo[k]).min(), (hi[k] - p).min()) if inside else np.linalg.norm(
                p - np.clip(p, lo[k], hi[k]))
            assert sd[0, i, 2 + k] == pytest.approx(want)
            assert np.linalg.norm(p - pts[0, i, 2 + k]) == pytest.approx(abs(want))


def test_degenerate_positions_give_no_nan():
    obs = ObstacleSet(dim=2, disc_centers=[[1.0, 2.0]], disc_radii=[0.5],
                      box_lows=[[-1.0, -1.0]], box_highs=[[1.0, 1.0]],
                      wall_starts=[[0.0, 5.0], [3.0, 3.0]], wall_ends=[[4.0, 5.0], [3.0, 3.0]],
                      wall_half_widths=[0.2, 0.3])
    pos = np.array([[[1.0, 2.0], [0.0, 0.0], [2.0, 5.0], [3.0, 3.0]]])
    pts, sd = obs.query(pos)
    assert np.isfinite(pts).all() and np.isfinite(sd).all()
    np.testing.assert_allclose(pts[0, 0, 0], [1.5, 2.0])          # disc centre: +x direction
    assert sd[0, 0, 0] == pytest.approx(-0.5)
    assert sd[0, 1, 1] == pytest.approx(-1.0)                     # box centre: depth 1
    assert np.abs(pts[0, 1, 1]).max() == pytest.approx(1.0)
    assert sd[0, 2, 2] == pytest.approx(-0.2)                     # on the wall's axis
    assert sd[0, 3, 3] == pytest.approx(-0.3)                     # zero-length wall = disc
    far = np.array([[[3.0, 4.0]]])
    assert obs.query(far)[1][0, 0, 3] == pytest.approx(1.0 - 0.3)


def test_batched_layouts_equal_per_swarm_layouts(rng):
    b, m = 3, 2
    kw = dict(disc_centers=rng.uniform(-3, 3, (b, m, 2)), disc_radii=rng.uniform(0.2, 1, (b, m)),
              box_lows=(lo := rng.uniform(-3, 2, (b, m, 2))), box_highs=lo + 0.7,
              wall_starts=rng.uniform(-3, 3, (b, m, 2)), wall_ends=rng.uniform(-3, 3, (b, m, 2)),
              wall_half_widths=rng.uniform(0, 0.3, (b, m)))
    obs = ObstacleSet(dim=2, **kw)
    pos = rng.uniform(-4, 4, (b, 5, 2))
    pts, sd = obs.query(pos)
    point, dist, idx = closest_obstacle(obs, pos)
    for q in range(b):
        one = ObstacleSet(dim=2, **{k: v[q] for k, v in kw.items()})
        p1, s1 = one.query(pos[q:q + 1])
        np.testing.assert_allclose(pts[q:q + 1], p1)
        np.testing.assert_allclose(sd[q:q + 1], s1)
    np.testing.assert_array_equal(idx, sd.argmin(-1))
    np.testing.assert_allclose(dist, sd.min(-1))
    np.testing.assert_allclose(point, np.take_along_axis(pts, idx[..., None, None], -2)[..., 0, :])
    # a shared layout broadcasts over the batch
    shared = ObstacleSet(dim=2, **{k: v[0] for k, v in kw.items()})
    np.testing.assert_allclose(shared.query(pos)[1][0], sd[0])


def test_empty_obstacle_set():
    obs = ObstacleSet(dim=2)
    assert obs.count == 0
    pos = np.zeros((2, 3, 2))
    pts, sd = obs.query(pos)
    assert pts.shape == (2, 3, 0, 2) and sd.shape == (2, 3, 0)
    point, dist, idx = closest_obstacle(obs, pos)
    assert np.all(np.isinf(dist)) and np.all(idx == -1) and point.shape == pos.shape


@pytest.mark.parametrize("kwargs, match", [
    (dict(disc_centers=[[0.0, 0.0]], disc_radii=[0.0]), "disc_radii"),
    (dict(disc_centers=[[0.0, 0.0]], disc_radii=[1.0, 2.0]), "disc"),
    (dict(disc_centers=[[0.0, 0.0, 0.0]], disc_radii=[1.0]), "disc_centers"),
    (dict(disc_centers=[[np.nan, 0.0]], disc_radii=[1.0]), "disc_centers"),
    (dict(box_lows=[[0.0, 0.0]], box_highs=[[1.0, 0.0]]), "box_lows"),
    (dict(wall_starts=[[0.0, 0.0]], wall_ends=[[1.0, 0.0]], wall_half_widths=[-0.1]),
     "wall_half_widths"),
    (dict(wall_starts=[[0.0, 0.0]], wall_ends=[[1.0, 0.0], [2.0, 0.0]],
          wall_half_widths=[0.1]), "wall"),
])
def test_invalid_obstacles_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ObstacleSet(dim=2, **kwargs)


# ---------------------------------------------------------------------------------------------
# the one closest-point kernel on mixed kinds, against a scalar double-loop reference
# ---------------------------------------------------------------------------------------------
def _ref_disc(p, c, r):
    v = p - c
    n = np.linalg.norm(v)
    u = v / n if n > 0 else np.eye(len(p))[0]
    return c + r * u, n - r


def _ref_box(p, lo, hi):
    q = np.minimum(np.maximum(p, lo), hi)
    if np.linalg.norm(p - q) > 0:
        return q, np.linalg.norm(p - q)
    faces = [(p[k] - lo[k], k, lo[k]) for k in range(len(p))] + \
            [(hi[k] - p[k], k, hi[k]) for k in range(len(p))]
    depth, k, val = min(faces, key=lambda f: f[0])
    q = p.copy()
    q[k] = val
    return q, -depth


def _ref_wall(p, a, b, hw):
    ab = b - a
    t = 0.0 if ab @ ab == 0 else min(max((p - a) @ ab / (ab @ ab), 0.0), 1.0)
    foot = a + t * ab
    q, sd = _ref_disc(p, foot, 1.0)
    return foot + hw * (q - foot), sd + 1.0 - hw


def _ref_closest(obs_per_swarm, pos):
    """Loop over swarms, robots and obstacles (discs, boxes, walls): point, distance, index."""
    B, N, d = pos.shape
    point, dist, index = np.zeros((B, N, d)), np.zeros((B, N)), np.zeros((B, N), int)
    for s in range(B):
        dc, dr, bl, bh, ws, we, wh = obs_per_swarm(s)
        for i in range(N):
            p = pos[s, i]
            cands = ([_ref_disc(p, c, r) for c, r in zip(dc, dr, strict=True)]
                     + [_ref_box(p, lo, hi) for lo, hi in zip(bl, bh, strict=True)]
                     + [_ref_wall(p, a, b, h) for a, b, h in zip(ws, we, wh, strict=True)])
            k = min(range(len(cands)), key=lambda j: cands[j][1])   # first of ties
            point[s, i], dist[s, i], index[s, i] = cands[k][0], cands[k][1], k
    return point, dist, index


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("counts", [(3, 1, 2), (1, 2, 0), (0, 2, 3), (2, 0, 1), (1, 1, 1)])
def test_mixed_kinds_closest_obstacle_matches_bruteforce(dim, counts, rng):
    """Discs per swarm, boxes shared, walls per swarm (different counts and batch axes): the
    core kernel, its two-output form and the sensing helper agree with the double loop."""
    B, N = 3, 7
    md, mb, mw = counts
    lo = rng.uniform(-3, 1, (mb, dim))
    ws = rng.uniform(-3, 3, (B, mw, dim))
    kw = dict(disc_centers=rng.uniform(-3, 3, (B, md, dim)),
              disc_radii=rng.uniform(0.2, 1.2, (B, md)),
              box_lows=lo, box_highs=lo + rng.uniform(0.4, 2.0, (mb, dim)),
              wall_starts=ws, wall_ends=ws + rng.uniform(-2, 2, (B, mw, dim)),
              wall_half_widths=rng.choice([0.0, 0.1, 0.4], (B, mw)))
    obs = ObstacleSet(dim=dim, **kw)
    pos = rng.uniform(-4, 4, (B, N, dim))
    pos[0, 0] = kw["disc_centers"][0, 0] if md else pos[0, 0]        # a disc centre
    pos[1, 1] = 0.5 * (lo[0] + kw["box_highs"][0]) if mb else pos[1, 1]  # a box centre
    pos[2, 2] = ws[2, 0] if mw else pos[2, 2]                        # a wall end

    want_pt, want_sd, want_idx = _ref_closest(
        lambda s: (kw["disc_centers"][s], kw["disc_radii"][s], lo, kw["box_highs"],
                   ws[s], kw["wall_ends"][s], kw["wall_half_widths"][s]), pos)
    point, sd, idx = closest_obstacle(obs, pos)
    assert point.shape == pos.shape and sd.shape == idx.shape == pos.shape[:-1]
    np.testing.assert_array_equal(idx, want_idx)
    np.testing.assert_allclose(sd, want_sd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(point, want_pt, rtol=0, atol=1e-12)
    # the concatenated per-obstacle query says the same (argmin over it is the index)
    pts_all, sd_all = obs.query(pos)
    assert sd_all.shape == (B, N, sum(counts))
    np.testing.assert_array_equal(sd_all.argmin(-1), idx)
    np.testing.assert_array_equal(sd_all.min(-1), sd)
    np.testing.assert_array_equal(np.take_along_axis(pts_all, idx[..., None, None], -2)[..., 0, :],
                                  point)
    p2, s2 = closest_boundary(obs, pos)
    np.testing.assert_array_equal(p2, point)
    np.testing.assert_array_equal(s2, sd)
    r_o = 0.8
    rel, sensed, s3 = sense_obstacles(obs, pos, r_o)
    np.testing.assert_array_equal(s3, sd)
    np.testing.assert_array_equal(sensed, sd <= r_o)
    np.testing.assert_array_equal(rel, np.clip(np.where(sensed[..., None], point - pos, 0.0),
                                               -r_o, r_o))
    # one swarm at a time (unbatched positions with that swarm's layout) gives the same rows
    for s in range(B):
        one = ObstacleSet(dim=dim, **{k: v if k.startswith("box") else v[s]
                                      for k, v in kw.items()})
        ps, ss, ix = closest_obstacle(one, pos[s])
        np.testing.assert_array_equal(ss, sd[s])
        np.testing.assert_array_equal(ix, idx[s])
        np.testing.assert_array_equal(ps, point[s])


def test_closest_boundary_without_obstacles():
    pos = np.ones((2, 4, 3))
    point, sd = closest_boundary(ObstacleSet(dim=3), pos)
    assert point.shape == pos.shape and not point.any() and np.all(np.isinf(sd))
