"""Static obstacles: closest boundary points and signed distances (thesis Secs. 4.1.4, 4.2).

Three shapes, each stored as arrays with an optional leading batch axis (one layout per swarm)
so every query broadcasts over ``(B, N, d)`` robot positions:

* **disc** (circle in 2-D, sphere in 3-D): ``centers (M, d)``, ``radii (M,)``;
* **box** (axis-aligned): ``lows (M, d)``, ``highs (M, d)``;
* **wall**: a segment with a half-thickness (a capsule), ``starts (M, d)``, ``ends (M, d)``,
  ``half_widths (M,)``.

Signed distance is positive outside, zero on the boundary, negative inside. The closest
boundary point is the "virtual robot" of docs/theory.md §4.2 / §11.4. Degenerate queries (a robot exactly
at a disc's centre) pick the ``+x`` direction instead of producing NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_marl.core._validate import check_array

__all__ = [
    "ObstacleSet",
    "box_query",
    "closest_boundary",
    "closest_obstacle",
    "disc_query",
    "sense_obstacle_points",
    "sense_obstacles",
    "wall_query",
]


def _norm(v):
    return np.sqrt(np.einsum("...k,...k->...", v, v))


def _unit(rel, dist):
    """``rel / dist``, the ``+x`` direction where ``dist == 0`` (never NaN)."""
    unit = np.zeros_like(rel)
    unit[..., 0] = 1.0
    safe = dist > 0
    return np.where(safe[..., None], rel / np.where(safe, dist, 1.0)[..., None], unit)


def disc_query(pos: np.ndarray, centers: np.ndarray, radii: np.ndarray):
    """Closest boundary points ``(..., N, M, d)`` and signed distances ``(..., N, M)`` to discs."""
    rel = pos[..., :, None, :] - centers[..., None, :, :]
    dist_c = _norm(rel)
    unit = _unit(rel, dist_c)
    r = radii[..., None, :]
    closest = centers[..., None, :, :] + unit * r[..., None]
    return closest, dist_c - r


def box_query(pos: np.ndarray, lows: np.ndarray, highs: np.ndarray):
    """Closest boundary points and signed distances to axis-aligned boxes."""
    p = pos[..., :, None, :]
    lo = lows[..., None, :, :]
    hi = highs[..., None, :, :]
    clamped = np.clip(p, lo, hi)
    outside_vec = p - clamped
    out_dist = _norm(outside_vec)
    inside = out_dist == 0
    # inside: push to the nearest face
    to_lo = p - lo
    to_hi = hi - p
    face_d = np.minimum(to_lo, to_hi)
    axis = np.argmin(face_d, axis=-1)
    depth = np.take_along_axis(face_d, axis[..., None], axis=-1)[..., 0]
    use_lo = np.take_along_axis(to_lo <= to_hi, axis[..., None], axis=-1)[..., 0]
    full = np.broadcast_shapes(p.shape, lo.shape)
    ax = axis[..., None]
    lo_face = np.take_along_axis(np.broadcast_to(lo, full), ax, axis=-1)[..., 0]
    hi_face = np.take_along_axis(np.broadcast_to(hi, full), ax, axis=-1)[..., 0]
    inner = np.array(np.broadcast_to(p, full))
    np.put_along_axis(inner, ax, np.where(use_lo, lo_face, hi_face)[..., None], axis=-1)
    closest = np.where(inside[..., None], inner, clamped)
    signed = np.where(inside, -depth, out_dist)
    return closest, signed


def wall_query(pos: np.ndarray, starts: np.ndarray, ends: np.ndarray, half_widths: np.ndarray):
    """Closest boundary points and signed distances to walls (segments with half-thickness)."""
    p = pos[..., :, None, :]
    a = starts[..., None, :, :]
    ab = (ends - starts)[..., None, :, :]
    len2 = np.einsum("...k,...k->...", ab, ab)
    t = np.einsum("...k,...k->...", p - a, ab) / np.where(len2 > 0, len2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    on_seg = a + t[..., None] * ab
    rel = p - on_seg
    d = _norm(rel)
    unit = _unit(rel, d)
    hw = half_widths[..., None, :]
    return on_seg + unit * hw[..., None], d - hw


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """A field of static obstacles (discs, boxes, walls), optionally one layout per swarm.

    Arrays may carry a leading batch axis ``B`` (one layout per swarm) or none (shared).
    Equality is identity (the fields are arrays).

    Args:
        disc_centers, disc_radii: discs, ``(M, d)`` and ``(M,)`` (radii > 0).
        box_lows, box_highs: boxes, ``(M, d)`` each with ``lows < highs``.
        wall_starts, wall_ends, wall_half_widths: walls, ``(M, d)``, ``(M, d)``, ``(M,)`` (>= 0).
    """

    dim: int = 2
    disc_centers: np.ndarray = field(default=None)
    disc_radii: np.ndarray = field(default=None)
    box_lows: np.ndarray = field(default=None)
    box_highs: np.ndarray = field(default=None)
    wall_starts: np.ndarray = field(default=None)
    wall_ends: np.ndarray = field(default=None)
    wall_half_widths: np.ndarray = field(default=None)

    def __post_init__(self) -> None:
        d = self.dim
        def arr(name, value, tail):
            if value is None:
                return np.zeros((0,) + tail)
            a = check_array(name, value)
            if a.ndim not in (len(tail) + 1, len(tail) + 2) or a.shape[a.ndim - len(tail):] != tail:
                raise ValueError(f"obstacles.{name} must have shape (M,{','.join(map(str, tail))}) "
                                 f"or (B, M,{','.join(map(str, tail))}), got {a.shape}")
            return a
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("disc_centers", arr("disc_centers", self.disc_centers, (d,)))
        set_("disc_radii", arr("disc_radii", self.disc_radii, ()))
        set_("box_lows", arr("box_lows", self.box_lows, (d,)))
        set_("box_highs", arr("box_highs", self.box_highs, (d,)))
        set_("wall_starts", arr("wall_starts", self.wall_starts, (d,)))
        set_("wall_ends", arr("wall_ends", self.wall_ends, (d,)))
        set_("wall_half_widths", arr("wall_half_widths", self.wall_half_widths, ()))
        if self.disc_centers.shape[:-1] != self.disc_radii.shape:
            raise ValueError("obstacles.disc_centers and disc_radii disagree on the number of discs")
        if np.any(self.disc_radii <= 0):
            raise ValueError("obstacles.disc_radii must be > 0")
        if self.box_lows.shape != self.box_highs.shape or np.any(self.box_lows >= self.box_highs):
            raise ValueError("obstacles.box_lows must be < box_highs elementwise, same shapes")
        if (self.wall_starts.shape != self.wall_ends.shape
                or self.wall_starts.shape[:-1] != self.wall_half_widths.shape):
            raise ValueError("obstacles.wall_starts, wall_ends, wall_half_widths disagree in shape")
        if np.any(self.wall_half_widths < 0):
            raise ValueError("obstacles.wall_half_widths must be >= 0")

    @property
    def count(self) -> int:
        """Number of obstacles per swarm."""
        return (self.disc_radii.shape[-1] + self.box_lows.shape[-2] + self.wall_half_widths.shape[-1])

    def query_kinds(self, pos: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per-kind queries: ``[(points (..., N, M_k, d), signed distances (..., N, M_k))]``.

        One entry per non-empty kind, in the order discs, boxes, walls. Kinds may carry
        different counts and different batch axes (one batched, another shared): each entry
        broadcasts on its own, so this works for any mix of kinds.
        """
        out = []
        if self.disc_radii.shape[-1]:
            out.append(disc_query(pos, self.disc_centers, self.disc_radii))
        if self.box_lows.shape[-2]:
            out.append(box_query(pos, self.box_lows, self.box_highs))
        if self.wall_half_widths.shape[-1]:
            out.append(wall_query(pos, self.wall_starts, self.wall_ends, self.wall_half_widths))
        return out

    def query(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest boundary point ``(..., N, M, d)`` and signed distance ``(..., N, M)`` to each obstacle.

        The ``M = count`` obstacles are in the order discs, boxes, walls; kinds with different
        batch axes are broadcast to a common one before they are concatenated.
        """
        parts = self.query_kinds(pos)
        if not parts:
            shape = pos.shape[:-1] + (0,)
            return np.zeros(shape + (pos.shape[-1],)), np.zeros(shape)
        lead = np.broadcast_shapes(*[sd.shape[:-1] for _, sd in parts])
        return (np.concatenate([np.broadcast_to(p, lead + p.shape[-2:]) for p, _ in parts], axis=-2),
                np.concatenate([np.broadcast_to(d, lead + d.shape[-1:]) for _, d in parts], axis=-1))


def closest_obstacle(obstacles: ObstacleSet, pos: np.ndarray):
    """The single closest obstacle boundary point per robot (the 4.2 "virtual robot").

    The one implementation of the closest-point kernel: every scenario observation, thesis
    law and policy goes through it. It reduces each kind on its own (never materialising the
    ``(..., N, M, d)`` array of all obstacles) and works for any mix of discs, boxes and
    walls. Ties go to the lowest index (discs, then boxes, then walls), as
    ``argmin`` over :meth:`ObstacleSet.query` would.

    Args:
        obstacles: the obstacle field (shared, or with leading batch axes matching ``pos``).
        pos: robot positions ``(..., N, d)``.

    Returns:
        ``(point, signed_distance, index)`` with shapes ``(..., N, d)``, ``(..., N)``, ``(..., N)``;
        ``index`` counts in the order of :meth:`ObstacleSet.query`. With no obstacles the point
        is 0, the distance ``+inf`` and the index ``-1``.
    """
    best_pt = best_sd = best_idx = None
    offset = 0
    for pts, sd in obstacles.query_kinds(pos):
        idx = np.argmin(sd, axis=-1)
        sdk = np.take_along_axis(sd, idx[..., None], axis=-1)[..., 0]
        ptk = np.take_along_axis(pts, idx[..., None, None], axis=-2)[..., 0, :]
        idx = idx + offset
        offset += sd.shape[-1]
        if best_sd is None:
            best_pt, best_sd, best_idx = ptk, sdk, idx
        else:
            better = sdk < best_sd
            best_sd = np.where(better, sdk, best_sd)
            best_pt = np.where(better[..., None], ptk, best_pt)
            best_idx = np.where(better, idx, best_idx)
    if best_sd is None:
        shape = np.shape(pos)
        return np.zeros(shape), np.full(shape[:-1], np.inf), np.full(shape[:-1], -1)
    return best_pt, best_sd, best_idx


def closest_boundary(obstacles: ObstacleSet, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest boundary point ``(..., N, d)`` and its signed distance ``(..., N)`` per robot.

    :func:`closest_obstacle` without the index (``+inf`` distance and a zero point with no
    obstacle).
    """
    point, sd, _ = closest_obstacle(obstacles, pos)
    return point, sd


def sense_obstacles(obstacles: ObstacleSet, pos: np.ndarray, obstacle_range: float):
    """The single virtual robot of each robot within the sensing range (thesis Sec. 4.2).

    Args:
        obstacles: the obstacle field (shared or with leading batch axes matching ``pos``).
        pos: robot positions ``(..., N, d)``.
        obstacle_range: sensing range r_o.

    Returns:
        ``(rel, sensed, signed_distance)``: ``v_i - x_i`` ``(..., N, d)`` for the closest
        boundary point v_i when its signed distance is <= r_o (else 0; clipped to
        ``[-r_o, r_o]``, which only matters deep inside an obstacle), the boolean
        ``(..., N)`` "sensed" mask, and the signed distance to the closest obstacle
        ``(..., N)`` (``+inf`` with no obstacle).
    """
    point, sd = closest_boundary(obstacles, pos)
    sensed = sd <= obstacle_range
    rel = np.where(sensed[..., None], point - pos, 0.0)
    return np.clip(rel, -obstacle_range, obstacle_range), sensed, sd


def sense_obstacle_points(obstacles: ObstacleSet, pos: np.ndarray, obstacle_range: float,
                          max_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``K = max_points`` sensed obstacle points per robot, one per obstacle, nearest first.

    The virtual robots of theory §4.1.4 (one per sensed obstacle): for every obstacle whose
    signed distance to robot i is ``<= r_o`` its closest boundary point p, as ``p - x_i``. Slots
    are sorted by signed distance (ties: the lower obstacle index, discs, boxes, walls, as
    :func:`closest_obstacle`), so slot 0 is the single virtual robot
    of theory §4.2, exactly the point of
    :func:`sense_obstacles`. Unused slots (fewer than K obstacles
    sensed) are 0 and masked; with more than K sensed the farthest ones are dropped.

    Args:
        obstacles: the obstacle field (shared or with leading batch axes matching ``pos``).
        pos: robot positions ``(..., N, d)``.
        obstacle_range: sensing range r_o.
        max_points: K >= 1.

    Returns:
        ``(rel, sensed, signed_distance)``: ``p - x_i`` ``(..., N, K, d)`` (0 in unused slots,
        clipped to ``[-r_o, r_o]`` as in ``sense_obstacles``), the boolean ``(..., N, K)`` mask,
        and the signed distance to the closest obstacle ``(..., N)`` (``+inf`` with none).
    """
    pos = np.asarray(pos, dtype=float)
    pts, sd = obstacles.query(pos)
    m = sd.shape[-1]
    k = int(max_points)
    lead = sd.shape[:-1]
    rel = np.zeros(lead + (k, pos.shape[-1]))
    sensed = np.zeros(lead + (k,), bool)
    if m == 0:
        return rel, sensed, np.full(lead, np.inf)
    kk = min(k, m)
    order = np.argsort(sd, axis=-1, kind="stable")[..., :kk]
    sd_k = np.take_along_axis(sd, order, axis=-1)
    pts_k = np.take_along_axis(pts, order[..., None], axis=-2)
    near = sd_k <= obstacle_range
    sensed[..., :kk] = near
    rel[..., :kk, :] = np.where(near[..., None], pts_k - pos[..., None, :], 0.0)
    return np.clip(rel, -obstacle_range, obstacle_range), sensed, sd_k[..., 0]
