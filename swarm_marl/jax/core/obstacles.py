"""Static obstacles of one swarm: closest boundary points, signed distances, sensing and the
seeded layouts (thesis Secs. 4.1.4, 4.2; :mod:`swarm_marl.core.obstacles` and the layout
generators of :mod:`swarm_marl.scenarios.obstacles`).

A layout is a dict of arrays without a batch axis, under :class:`~swarm_marl.core.ObstacleSet`'s
field names (``disc_centers (M_d, d)``, ``disc_radii (M_d,)``, ``box_lows``/``box_highs (M_b,
d)``, ``wall_starts``/``wall_ends (M_w, d)``, ``wall_half_widths (M_w,)``); the counts are static.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from swarm_marl.jax.core.geometry import norm

__all__ = ["box_query", "clustered_field", "disc_query", "query", "random_field",
           "sense_closest", "sense_points", "wall_query"]


def _unit(rel, dist):
    """``rel / dist``, ``+x`` where ``dist == 0`` (never NaN)."""
    e1 = jnp.zeros(rel.shape[-1]).at[0].set(1.0)
    safe = dist > 0
    return jnp.where(safe[..., None], rel / jnp.where(safe, dist, 1.0)[..., None], e1)


def disc_query(pos, centers, radii):
    """Closest boundary points ``(N, M, d)`` and signed distances ``(N, M)`` to discs."""
    rel = pos[:, None, :] - centers[None]
    dc = norm(rel)
    return centers[None] + _unit(rel, dc) * radii[None, :, None], dc - radii[None]


def box_query(pos, lows, highs):
    """Closest boundary points and signed distances to axis-aligned boxes (inside: pushed to
    the nearest face, ties to the lower axis and the low face)."""
    p = pos[:, None, :]
    lo, hi = lows[None], highs[None]
    clamped = jnp.clip(p, lo, hi)
    out_dist = norm(p - clamped)
    inside = out_dist == 0
    to_lo, to_hi = p - lo, hi - p
    face = jnp.minimum(to_lo, to_hi)
    axis = jnp.argmin(face, axis=-1)
    onehot = jax.nn.one_hot(axis, p.shape[-1], dtype=bool)
    depth = jnp.sum(jnp.where(onehot, face, 0.0), axis=-1)
    use_lo = jnp.any(onehot & (to_lo <= to_hi), axis=-1)
    target = jnp.where(use_lo[..., None], lo, hi)
    inner = jnp.where(onehot, target, jnp.broadcast_to(p, target.shape))
    closest = jnp.where(inside[..., None], inner, clamped)
    return closest, jnp.where(inside, -depth, out_dist)


def wall_query(pos, starts, ends, half_widths):
    """Closest boundary points and signed distances to walls (capsules)."""
    p = pos[:, None, :]
    a = starts[None]
    ab = (ends - starts)[None]
    len2 = jnp.sum(ab * ab, axis=-1)
    t = jnp.sum((p - a) * ab, axis=-1) / jnp.where(len2 > 0, len2, 1.0)
    on_seg = a + jnp.clip(t, 0.0, 1.0)[..., None] * ab
    rel = p - on_seg
    dd = norm(rel)
    hw = half_widths[None]
    return on_seg + _unit(rel, dd) * hw[..., None], dd - hw


def query(layout: dict, pos):
    """Points ``(N, M, d)`` and signed distances ``(N, M)`` to every obstacle, in the order
    discs, boxes, walls (``M = 0`` gives empty arrays)."""
    parts = []
    if layout["disc_radii"].shape[-1]:
        parts.append(disc_query(pos, layout["disc_centers"], layout["disc_radii"]))
    if layout["box_lows"].shape[-2]:
        parts.append(box_query(pos, layout["box_lows"], layout["box_highs"]))
    if layout["wall_half_widths"].shape[-1]:
        parts.append(wall_query(pos, layout["wall_starts"], layout["wall_ends"],
                                layout["wall_half_widths"]))
    if not parts:
        n, d = pos.shape
        return jnp.zeros((n, 0, d)), jnp.zeros((n, 0))
    return (jnp.concatenate([q for q, _ in parts], axis=-2),
            jnp.concatenate([s for _, s in parts], axis=-1))


def sense_closest(layout: dict, pos, obstacle_range: float):
    """The virtual robot of thesis Sec. 4.2: ``(rel (N, d), sensed (N,), sd (N,))`` for the
    closest boundary point (ties: the lowest obstacle index), as
    :func:`swarm_marl.core.obstacles.sense_obstacles` (``sd = +inf`` with no obstacle)."""
    pts, sd = query(layout, pos)
    if sd.shape[-1] == 0:
        return jnp.zeros(pos.shape), jnp.zeros(pos.shape[:1], bool), jnp.full(pos.shape[:1], jnp.inf)
    idx = jnp.argmin(sd, axis=-1)
    best = jnp.take_along_axis(sd, idx[:, None], axis=-1)[:, 0]
    point = jnp.take_along_axis(pts, idx[:, None, None], axis=-2)[:, 0]
    sensed = best <= obstacle_range
    rel = jnp.where(sensed[:, None], point - pos, 0.0)
    return jnp.clip(rel, -obstacle_range, obstacle_range), sensed, best


def sense_points(layout: dict, pos, obstacle_range: float, k: int):
    """Up to ``k`` sensed points per robot, one per obstacle, nearest first (theory §4.1.4):
    ``(rel (N, k, d), sensed (N, k), sd of the closest (N,))``, as
    :func:`swarm_marl.core.obstacles.sense_obstacle_points`."""
    pts, sd = query(layout, pos)
    n, d = pos.shape
    m = sd.shape[-1]
    if m == 0:
        return jnp.zeros((n, k, d)), jnp.zeros((n, k), bool), jnp.full((n,), jnp.inf)
    kk = min(k, m)
    order = jnp.argsort(sd, axis=-1, stable=True)[:, :kk]
    sd_k = jnp.take_along_axis(sd, order, axis=-1)
    pts_k = jnp.take_along_axis(pts, order[..., None], axis=-2)
    near = sd_k <= obstacle_range
    rel = jnp.where(near[..., None], pts_k - pos[:, None, :], 0.0)
    pad = k - kk
    rel = jnp.pad(rel, ((0, 0), (0, pad), (0, 0)))
    near = jnp.pad(near, ((0, 0), (0, pad)))
    return jnp.clip(rel, -obstacle_range, obstacle_range), near, sd_k[:, 0]


def clearance_term(sd, safety_margin: float, contact_penalty: float):
    """``-contact_penalty`` on contact, ``-((m - σ)/m)²`` inside the margin m, else 0."""
    out = jnp.zeros(sd.shape)
    if safety_margin > 0:
        inside = (sd > 0) & (sd < safety_margin)
        frac = (safety_margin - jnp.where(inside, sd, safety_margin)) / safety_margin
        out = jnp.where(inside, -frac * frac, out)
    return jnp.where(sd <= 0, -float(contact_penalty), out)


# ---------------------------------------------------------------------------------------------
# seeded layouts
# ---------------------------------------------------------------------------------------------
def _route(start_center, goal):
    """``(start, goal, length, e, perp)`` of the start→goal route (numpy constants)."""
    start = np.asarray(start_center, float)
    goal = np.asarray(goal, float)
    axis = goal - start
    length = float(np.linalg.norm(axis))
    e = axis / length
    perp = np.array([[-e[1], e[0]]]) if e.size == 2 else np.linalg.svd(e[None, :])[2][1:]
    return start, goal, length, e, perp


def _clear(c, margin, start, start_half, goal, goal_radius):
    """Points ``c (M, d)`` farther than ``margin (M,)`` from the start box and the goal ball."""
    _, d_box = box_query(c, jnp.asarray(start - start_half)[None],
                         jnp.asarray(start + start_half)[None])
    d_goal = norm(c - goal) - goal_radius
    return (d_box[:, 0] > margin) & (d_goal > margin)


def _resample(key, sample, bad_of, count: int, max_tries: int):
    """Draw ``count`` points with ``sample(key, count)`` and redraw the bad ones (``bad_of``)
    up to ``max_tries`` times (the last draw is kept after them)."""
    k0, key = jax.random.split(key)
    c = sample(k0, count)

    def cond(s):
        return jnp.any(s[2]) & (s[3] < max_tries)

    def body(s):
        k, sub = jax.random.split(s[0])
        c = jnp.where(s[2][:, None], sample(sub, count), s[1])
        return k, c, bad_of(c), s[3] + 1

    return jax.lax.while_loop(cond, body, (key, c, bad_of(c), 0))[1]


def random_field(key, *, dim: int, n_discs: int, n_walls: int, start_center, start_half: float,
                 goal, goal_radius: float, field_half_width: float, disc_radius_range,
                 wall_length_range, wall_half_width: float, gap: float, max_tries: int) -> dict:
    """One seeded random layout (the distribution of
    :func:`swarm_marl.scenarios.obstacles.random_obstacle_field`): centres uniform in the
    corridor, each obstacle's bounding ball clear of the start box and the goal ball."""
    start, goal_, length, e, perp = _route(start_center, goal)
    kr, kd, kl, ku, kw = jax.random.split(key, 5)

    def centres(k, count):
        k1, k2 = jax.random.split(k)
        lam = jax.random.uniform(k1, (count,), minval=0.0, maxval=length)
        lat = jax.random.uniform(k2, (count, dim - 1), minval=-field_half_width,
                                 maxval=field_half_width)
        return start + lam[:, None] * e + lat @ perp

    def place(k, rb):
        def bad_of(c):
            return ~_clear(c, rb + gap, start, start_half, goal_, goal_radius)
        return _resample(k, centres, bad_of, rb.shape[0], max_tries)

    radii = jax.random.uniform(kr, (n_discs,), minval=disc_radius_range[0],
                               maxval=disc_radius_range[1])
    discs = place(kd, radii) if n_discs else jnp.zeros((0, dim))
    lengths = jax.random.uniform(kl, (n_walls,), minval=wall_length_range[0],
                                 maxval=wall_length_range[1])
    if dim == 2:
        th = jax.random.uniform(ku, (n_walls,), minval=0.0, maxval=math.pi)
        u = jnp.stack([jnp.cos(th), jnp.sin(th)], axis=-1)
    else:
        u = jax.random.normal(ku, (n_walls, dim))
        nrm = norm(u)[:, None]
        u = jnp.where(nrm > 1e-12, u / jnp.maximum(nrm, 1e-12), jnp.eye(dim)[0])
    mids = place(kw, 0.5 * lengths + wall_half_width) if n_walls else jnp.zeros((0, dim))
    half = 0.5 * lengths[:, None] * u
    return {"disc_centers": discs, "disc_radii": radii,
            "box_lows": jnp.zeros((0, dim)), "box_highs": jnp.zeros((0, dim)),
            "wall_starts": mids - half, "wall_ends": mids + half,
            "wall_half_widths": jnp.full((n_walls,), float(wall_half_width))}


def clustered_field(key, *, dim: int, n_discs: int, start_center, start_half: float, goal,
                    goal_radius: float, cluster_radius: float, disc_radius_range, gap: float,
                    max_tries: int) -> dict:
    """One seeded cluster of discs across the route (the distribution of
    :func:`swarm_marl.scenarios.obstacles.clustered_obstacle_field`): discs placed one after
    another, each resampled until clear of the others, the start box and the goal ball; a
    cluster that jams starts again (up to ``max_tries`` rounds)."""
    start, goal_, length, e, perp = _route(start_center, goal)
    near = start_half * float(np.abs(e).sum())
    mid = 0.5 * (near + length - goal_radius)
    k_lat, k_rad, k_r, key = jax.random.split(key, 4)
    lat = jax.random.normal(k_lat, (dim - 1,))
    lat = lat / jnp.maximum(norm(lat), 1e-12)
    lat = lat * cluster_radius * jax.random.uniform(k_rad, ()) ** (1.0 / (dim - 1))
    centre = start + mid * e + lat @ perp
    radii = jax.random.uniform(k_r, (n_discs,), minval=disc_radius_range[0],
                               maxval=disc_radius_range[1])

    def sample(k):
        k1, k2 = jax.random.split(k)
        u = jax.random.normal(k1, (dim,))
        u = u / jnp.maximum(norm(u), 1e-12)
        return centre + cluster_radius * jax.random.uniform(k2, ()) ** (1.0 / dim) * u

    def bad(c, j, discs):
        b = ~_clear(c[None], radii[j:j + 1] + gap, start, start_half, goal_, goal_radius)[0]
        if j:
            sep = norm(c[None] - discs[:j])
            b = b | jnp.any(sep < radii[j] + radii[:j] + gap)
        return b

    def one_round(k):
        discs = jnp.zeros((n_discs, dim))
        jammed = jnp.bool_(False)
        for j in range(n_discs):
            k, kj = jax.random.split(k)
            c0 = sample(kj)

            def cond(s):
                return s[2] & (s[3] < max_tries)

            def body(s, j=j, discs=discs):
                kk, sub = jax.random.split(s[0])
                c = sample(sub)
                return kk, c, bad(c, j, discs), s[3] + 1

            _, c, still_bad, _ = jax.lax.while_loop(cond, body, (k, c0, bad(c0, j, discs), 1))
            discs = discs.at[j].set(c)
            jammed = jammed | still_bad
        return discs, jammed

    def cond_round(s):
        return s[2] & (s[3] < max_tries)

    def body_round(s):
        k, sub = jax.random.split(s[0])
        discs, jammed = one_round(sub)
        return k, discs, jammed, s[3] + 1

    init = (key, jnp.zeros((n_discs, dim)), jnp.bool_(n_discs > 0), 0)
    discs = jax.lax.while_loop(cond_round, body_round, init)[1]
    empty = jnp.zeros((0, dim))
    return {"disc_centers": discs, "disc_radii": radii, "box_lows": empty, "box_highs": empty,
            "wall_starts": empty, "wall_ends": empty, "wall_half_widths": jnp.zeros((0,))}
