"""Aggregation and migration to a goal through an obstacle field (thesis Secs. 4.1.4, 4.2).

Theory (docs/theory.md): §4.1.4, §4.2, §8 (S4), §10.6, §11.4.

Description
-----------
``n_agents`` kinematic robots (ẋ_i = u_i) start in a box around ``start_center`` and must
migrate as a cohesive swarm to a goal region (a ball of radius ``goal_radius`` around
``goal``) through a field of static disc and wall obstacles. Each robot senses the obstacle
boundary only within its obstacle-sensing range r_o = ``obstacle_range`` (<= r): it observes
the closest boundary point of each sensed obstacle, up to K_o = ``max_obstacle_points`` of them,
nearest first, so slot 0 is the "virtual robot" v_i of thesis Sec. 4.2 (docs/theory.md §4.2,
§11.4). Obstacles farther than r_o from a robot are invisible to it (theory §10.6). The analytic
baselines are the saturated law with one repulsive virtual robot per sensed obstacle
(``saturated_aggregation``, theory §4.1.4) and with the closest one only (``virtual_robot``,
theory §4.2), each plus a goal attraction; learners get the same observations. With the default
K_o = 1 only the closest point is observed and the two coincide.

By default every swarm gets its own seeded random layout of ``n_discs`` discs and
``n_walls`` walls, placed in a corridor between the start box and the goal region and never
overlapping either (with a gap of ``max(safety_margin, collision_distance)``). A route to the
goal is likely but not guaranteed (walls are short and the corridor is wider than the start
box). With the v0 defaults (4 discs, 1 wall; n = 10: start box half-side s ≈ 2.9, goal 12.7
away) a simple reference law (local aggregation + smooth-cut-off virtual-robot repulsion + 0.6·goal
direction, saturated at k) reached the goal in 97 of 100 random layouts, after a median of
about 400 steps (20 s; n = 30: 92 of 100, about 550 steps) within ``max_cycles`` = 800.
Pass ``obstacles`` (an :class:`~swarm_marl.core.ObstacleSet` or a dict of its fields) for a
fixed layout shared by all swarms.

``obstacle_layout="clustered"`` packs the ``n_discs`` discs instead into one cluster across the
route (centres in a ball of radius ``cluster_radius`` midway between start and goal, shifted
sideways so the straight route crosses it, gaps >= ``max(safety_margin, collision_distance)``),
seeded per swarm. Robots in the gaps sense two or three discs at once, which is where the two
readings differ: the 4.1.4 sum is smooth across a gap (the repulsions of facing discs cancel
at its middle), while the closest point jumps from one disc to the other on the gap's mid-line,
so ``virtual_robot`` chatters there (docs/results.md, "obstacles: the clustered scene").

Action space
------------
``Box(-1, 1, (dim,), float32)`` per agent: a velocity command scaled by ``max_speed`` and then
saturated by ``saturation`` (``norm``: ||v|| <= k; ``box``: per axis; ``smooth``: Eq. 4.1.1).
With ``dynamics="unicycle"`` (``dim=2``): ``(a_v, a_ω)``, forward speed and turn rate; the
observation gains ``heading`` (2,) = ``(cos θ, sin θ)`` after ``velocity``, and with
``body_frame=True`` the velocity, obstacle points, goal direction and neighbour vectors are
expressed in the robot's frame (theory §11.8; :mod:`swarm_marl.scenarios.base`).

Observation space
-----------------
A flat ``Box`` (float32, finite bounds) with this layout (K = ``max_neighbors``, d = ``dim``,
r_o = ``obstacle_range``, D = ``goal_distance_clip``; ``env.observation_layout`` gives the
slices), or the dict form with ``obs_mode="dict"``:

======================  ==========  =================  =============================================
field                   shape       bounds             meaning
======================  ==========  =================  =============================================
``velocity``            (d,)        [-k, k]            own velocity applied in the last step
``obstacle_rel_pos``    (K_o, d)    [-r_o, r_o]        p - x_i for the closest boundary point p of
                                                       each obstacle within r_o, one slot per
                                                       obstacle, nearest first; 0 in empty slots.
                                                       Shape (d,) when K_o = 1 (the v0 layout):
                                                       v_i - x_i, the closest point
``obstacle_mask``       (K_o,)      [0, 1]             1 for a filled slot (an obstacle within
                                                       r_o), 0 for an empty one
``goal_direction``      (d,)        [-1, 1]            unit vector from the robot to the goal
                                                       centre (0 exactly at the centre)
``goal_distance``       (1,)        [0, D]             distance to the goal centre, clipped at D
``neighbor_count``      (1,)        [0, n-1]           number of robots within r
``neighbor_rel_pos``    (K, d)      [-r, r]            x_j - x_i of the K nearest visible robots
``neighbor_rel_vel``    (K, d)      [-2k, 2k]          v_j - v_i for the same slots
``neighbor_mask``       (K,)        [0, 1]             1 for a filled slot, 0 for an empty one
======================  ==========  =================  =============================================

"Within r_o" means signed distance to the boundary <= r_o (non-strict, as for the proximity
graph); a robot inside an obstacle (signed distance < 0) also senses it. Robots are points for
obstacle contact (the signed distance is measured from the robot's position). Slots are sorted
by signed distance (ties: the lower obstacle index, discs before boxes before walls); with more
than K_o obstacles in range the farthest are left out. Relative positions are clipped to
``[-r_o, r_o]``, which only matters deep inside an obstacle.

Rewards
-------
Per robot, ``Σ_term reward_weights[term] · term`` with (defaults in brackets):

* ``cohesion`` [1.0], ``collision`` [1.0], ``connectivity`` [1.0], ``effort`` [0.05]: as in
  ``aggregation``.
* ``clearance`` [1.0]: with σ the signed distance to the closest obstacle and m =
  ``safety_margin``: ``-contact_penalty`` (default -10) on contact (σ <= 0),
  ``-((m - σ)/m)²`` inside the margin (0 < σ < m; grows from 0 to -1 towards contact), else 0.
* ``progress`` [1.0]: the decrease of the robot's own distance to the goal centre over the
  step, divided by ``max_speed·dt`` (in [-1, 1] for the ``norm`` and ``smooth`` models).

Swarm metrics (``env.metrics``) add to the common ones: ``min_clearance`` (min
signed distance over alive robots, capped at D, which is also its value with no obstacle),
``contacts`` (robots with signed distance <= 0), ``goal_reached`` (fraction of alive robots in
the goal region), ``goal_distance`` (barycenter to goal centre) and ``time_to_goal`` (steps
until the barycenter first entered the goal region, -1 while it has not).

Safety cost and success
-----------------------
Kept out of the reward (docs/theory.md §7.7). Per robot and step the **cost** is
``proximity`` (1 while another robot is closer than ``collision_distance``) plus ``contact``
(1 while the robot touches or is inside an obstacle, signed distance <= 0); ``env.costs``,
``env.cost_terms``. The ``clearance`` reward term still shapes the approach; the cost is what a
safe-RL method constrains. An episode **succeeds** (``env.success``) when no robot touched an
obstacle during the whole episode and, over each of its last ``success_window`` steps
(default: the last tenth), every alive robot was inside the goal region at zero cost.

Starting state
--------------
The ``aggregation`` start (uniform in ``[-s, s]^d``, resampled until the proximity graph is
connected), shifted to ``start_center``; with a fixed ``obstacles`` layout, swarms with a robot
inside or on an obstacle are resampled. Zero velocities. ``reset(options={"initial_positions":
array(n, d)})`` fixes the start (not checked against obstacles).

Episode end
-----------
No termination; truncation after ``max_cycles`` steps (default 1000 = 50 s; v0: 800).

Arguments
---------
All :class:`~swarm_marl.scenarios.base.ScenarioParams` fields (as in ``aggregation``, with
the v1 defaults ``interaction="inverse_square"``, ``collision_distance=None`` = min(δ, r/3)/4,
``separated_start=True``, and ``max_cycles=1000``), plus

* ``obstacles=None``: fixed layout (ObstacleSet or dict of its fields, no batch axis), or
  ``None`` for a seeded random layout per swarm;
* ``n_discs=6``, ``n_walls=2`` (v0: 4 and 1), ``disc_radius_range=(0.3, 0.8)``,
  ``wall_length_range=(1.0, 2.0)``, ``wall_half_width=0.1``, ``field_half_width=None``
  (lateral half-width of the random field; default ``s + 4``): the random layout;
* ``start_center=None`` (origin), ``goal=None`` (default ``start_center + (2s + goal_radius +
  5)·e_x``, so the goal is clear of the start box for any n), ``goal_radius=2.0``;
* ``obstacle_range=None`` (r_o, 0 < r_o <= visibility_radius; default ``visibility_radius / 3``,
  1.0 at r = 3), ``safety_margin=None`` (0 <= m <= r_o; default ``0.3·r_o``, 0.3 at r = 3),
  ``contact_penalty=10.0``;
* ``goal_distance_clip=None`` (D; default ``2(||goal - start_center|| + s·sqrt(d))``);
* ``max_obstacle_points=1`` (K_o, 1..64): observed obstacle points per robot;
* ``obstacle_layout="random"`` (or ``"clustered"``, with ``obstacles=None`` only),
  ``cluster_radius=2.5``: the generated layout.

Version history
---------------
* v1: defaults that agree with the laws (docs/theory.md §7.7): a field that stands in the way
  (``n_discs=6``, ``n_walls=2``: a goal seeker blind to obstacles touches one in most
  episodes), ``max_cycles=1000`` (the law reaches the goal and settles in it),
  ``interaction="inverse_square"`` (the exponential law lets robots merge while squeezing
  past obstacles), ``collision_distance=None`` (min(δ, r/3)/4) and ``separated_start=True``; the safety
  cost, the success criterion and ``success_window``. ``obstacles_v0`` keeps the v0 defaults
  and reproduces v0 exactly.
* v0: initial release.
* v0 (not bumped): ``max_obstacle_points`` (K_o) observes one point per sensed obstacle
  (theory §4.1.4), and ``obstacle_layout="clustered"`` adds the clustered scene. The default
  K_o = 1 gives the v0 observation exactly (same field names, shapes, bounds and values; the
  same dynamics, rewards, metrics and random layouts), so nothing an existing user or a
  trained model sees changes, which is why the version (bumped when dynamics, observations
  or rewards change) stays 0. K_o > 1 is opt-in: ``obstacle_rel_pos`` becomes (K_o, d) and
  ``obstacle_mask`` (K_o,), with the v0 values in slot 0.
* v0 (additive): ``dynamics="unicycle"`` (actions (v, ω), the ``heading`` field,
  ``max_turn_rate``, ``reverse``, ``body_frame``; theory §11.8). The default
  ``dynamics="single_integrator"`` keeps the layout and the trajectories bit for bit, so the
  version stays 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from swarm_marl.core import safety
from swarm_marl.core._validate import check_array, check_choice, check_int, check_real
from swarm_marl.core.context import LocalGraph
from swarm_marl.core.geometry import barycenter
from swarm_marl.core.obstacles import (
    ObstacleSet,
    box_query,
    closest_boundary,
    sense_obstacle_points,
    sense_obstacles,
)
from swarm_marl.scenarios.base import ObsField, Scenario, ScenarioParams, SwarmState
from swarm_marl.scenarios.registry import register

__all__ = [
    "OBSTACLE_LAYOUTS",
    "ObstaclesParams",
    "ObstaclesParamsV0",
    "Obstacles",
    "ObstaclesV0",
    "clearance_term",
    "clustered_obstacle_field",
    "random_obstacle_field",
    "resolve_obstacle_set",
    "resolve_sensing",
    "sense_obstacle_points",
]

#: generated layouts (``obstacle_layout``): a random field, or a cluster of discs across the route
OBSTACLE_LAYOUTS = ("random", "clustered")

#: the largest ``max_obstacle_points`` (K_o) accepted
MAX_OBSTACLE_POINTS = 64

#: keys of the per-swarm obstacle arrays in ``SwarmState.extras`` (leading axis B)
OBSTACLE_EXTRAS = {
    "disc_centers": "obstacle_disc_centers",
    "disc_radii": "obstacle_disc_radii",
    "box_lows": "obstacle_box_lows",
    "box_highs": "obstacle_box_highs",
    "wall_starts": "obstacle_wall_starts",
    "wall_ends": "obstacle_wall_ends",
    "wall_half_widths": "obstacle_wall_half_widths",
}


# ---------------------------------------------------------------------------------------------
# pure helpers shared with other obstacle-aware scenarios
# ---------------------------------------------------------------------------------------------
def clearance_term(signed_distance: np.ndarray, safety_margin: float,
                   contact_penalty: float) -> np.ndarray:
    """Clearance reward ``(..., N)``: ``-contact_penalty`` on contact (σ <= 0),
    ``-((m - σ)/m)²`` inside the safety margin m, else 0."""
    sd = signed_distance
    out = np.zeros(sd.shape)
    if safety_margin > 0:
        inside = (sd > 0) & (sd < safety_margin)
        frac = (safety_margin - np.where(inside, sd, safety_margin)) / safety_margin
        out = np.where(inside, -frac * frac, out)
    return np.where(sd <= 0, -float(contact_penalty), out)


def resolve_sensing(obstacle_range: float | None, safety_margin: float | None,
                    visibility_radius: float) -> tuple[float, float]:
    """The obstacle-sensing range r_o and the safety margin m of an obstacle-aware scenario.

    ``None`` derives the value from the others, so it fits whatever the user set:
    ``r_o = visibility_radius / 3`` (1.0 at the default r = 3) and ``m = 0.3·r_o`` (0.3).
    An explicit value is checked, with a message naming it: ``0 < r_o <= visibility_radius``,
    ``0 <= m <= r_o``.
    """
    if obstacle_range is None:
        r_o = visibility_radius / 3.0
    else:
        r_o = check_real("obstacle_range", obstacle_range, low=0.0, low_open=True)
        if r_o > visibility_radius:
            raise ValueError(f"obstacle_range must be in (0, visibility_radius] = (0, "
                             f"{visibility_radius:g}] (a robot senses obstacles no farther than "
                             f"robots), got {r_o:g}")
    if safety_margin is None:
        return r_o, 0.3 * r_o
    m = check_real("safety_margin", safety_margin, low=0.0)
    if m > r_o:
        raise ValueError(f"safety_margin must be in [0, obstacle_range] = [0, {r_o:g}], got {m:g}")
    return r_o, m


def resolve_obstacle_set(value: Any, dim: int, name: str = "obstacles") -> ObstacleSet:
    """An unbatched :class:`ObstacleSet` from an instance or a dict of its fields."""
    if isinstance(value, Mapping):
        allowed = {"disc_centers", "disc_radii", "box_lows", "box_highs", "wall_starts",
                   "wall_ends", "wall_half_widths"}
        unknown = sorted(set(value) - allowed - {"dim"})
        if unknown:
            raise ValueError(f"{name} has unknown key(s) {unknown}; allowed: {sorted(allowed)}")
        value = ObstacleSet(**{"dim": dim, **dict(value)})
    if not isinstance(value, ObstacleSet):
        raise ValueError(f"{name} must be None, an ObstacleSet or a dict of its fields, got "
                         f"{type(value).__name__}")
    if value.dim != dim:
        raise ValueError(f"{name}.dim must equal dim={dim}, got {value.dim}")
    if (value.disc_centers.ndim != 2 or value.box_lows.ndim != 2 or value.wall_starts.ndim != 2):
        raise ValueError(f"{name} must be one shared layout without a batch axis (random "
                         "per-swarm layouts come from obstacles=None)")
    return value


def _perp_basis(e: np.ndarray) -> np.ndarray:
    """Rows: an orthonormal basis of the complement of the unit vector ``e``."""
    if e.size == 2:
        return np.array([[-e[1], e[0]]])
    return np.linalg.svd(e[None, :])[2][1:]


def _route(start_center: np.ndarray, goal: np.ndarray):
    """``(start, goal, length, e, perp)`` of the straight start→goal route: its length, its unit
    axis ``e`` and an orthonormal basis ``perp`` (rows) of the lateral directions."""
    start = np.asarray(start_center, float)
    goal = np.asarray(goal, float)
    axis = goal - start
    length = float(np.linalg.norm(axis))
    e = axis / length
    return start, goal, length, e, _perp_basis(e)


def _clear_of_start_and_goal(c: np.ndarray, margin: np.ndarray, start: np.ndarray,
                             start_half: float, goal: np.ndarray,
                             goal_radius: float) -> np.ndarray:
    """Whether each point of ``c`` ``(M, d)`` lies farther than its ``margin`` ``(M,)`` from the
    start box ``[start − h, start + h]^d`` and from the goal ball."""
    _, d_box = box_query(c[:, None, :], (start - start_half)[None], (start + start_half)[None])
    d_goal = np.linalg.norm(c - goal, axis=-1) - goal_radius
    return (d_box[:, 0, 0] > margin) & (d_goal > margin)


def random_obstacle_field(rng: np.random.Generator, batch: int, *, dim: int, n_discs: int,
                          n_walls: int, start_center: np.ndarray, start_half: float,
                          goal: np.ndarray, goal_radius: float, field_half_width: float,
                          disc_radius_range: tuple[float, float],
                          wall_length_range: tuple[float, float], wall_half_width: float,
                          gap: float, max_tries: int = 100) -> dict[str, np.ndarray]:
    """Seeded random obstacle layouts, one per swarm, between a start box and a goal ball.

    Obstacle centres are uniform in a corridor: along the start→goal axis in [0, ||goal −
    start||] and laterally in [-W, W] on each orthogonal axis. Each obstacle's bounding ball
    (radius + gap for discs, half-length + half-width + gap for walls) must stay clear of the
    start box ``[start − h, start + h]^d`` and of the goal ball; offending obstacles are
    resampled (vectorized) up to ``max_tries`` times.

    Returns:
        ``{ObstacleSet field: array with leading axis batch}`` (boxes empty).

    Raises:
        ValueError: when no valid layout is found in ``max_tries`` rounds.
    """
    start, goal, length, e, perp = _route(start_center, goal)

    def centres(count: int) -> np.ndarray:
        lam = rng.uniform(0.0, length, count)
        lat = rng.uniform(-field_half_width, field_half_width, (count, dim - 1))
        return start + lam[:, None] * e + lat @ perp

    def clear(c: np.ndarray, rb: np.ndarray) -> np.ndarray:
        return _clear_of_start_and_goal(c, rb + gap, start, start_half, goal, goal_radius)

    def place(m: int, rb: np.ndarray, what: str) -> np.ndarray:
        rb = rb.reshape(-1)
        c = centres(rb.size)
        bad = ~clear(c, rb)
        for _ in range(max_tries):
            if not bad.any():
                return c.reshape(batch, m, dim)
            c[bad] = centres(int(bad.sum()))
            bad[bad] = ~clear(c[bad], rb[bad])
        if not bad.any():
            return c.reshape(batch, m, dim)
        raise ValueError(f"could not place {m} {what} clear of the start box and the goal in "
                         f"{max_tries} tries: lower n_discs/n_walls or the obstacle sizes, or "
                         "raise field_half_width or the start-goal distance")

    radii = rng.uniform(*disc_radius_range, (batch, n_discs))
    discs = place(n_discs, radii, "discs") if n_discs else np.zeros((batch, 0, dim))
    lengths = rng.uniform(*wall_length_range, (batch, n_walls))
    if dim == 2:
        th = rng.uniform(0.0, math.pi, (batch, n_walls))
        u = np.stack([np.cos(th), np.sin(th)], axis=-1)
    else:
        u = rng.normal(size=(batch, n_walls, dim))
        nrm = np.linalg.norm(u, axis=-1, keepdims=True)
        u = np.where(nrm > 1e-12, u / np.maximum(nrm, 1e-12), np.eye(dim)[0])
    mids = (place(n_walls, 0.5 * lengths + wall_half_width, "walls") if n_walls
            else np.zeros((batch, 0, dim)))
    half = 0.5 * lengths[..., None] * u
    return {
        "disc_centers": discs,
        "disc_radii": radii,
        "box_lows": np.zeros((batch, 0, dim)),
        "box_highs": np.zeros((batch, 0, dim)),
        "wall_starts": mids - half,
        "wall_ends": mids + half,
        "wall_half_widths": np.full((batch, n_walls), float(wall_half_width)),
    }


def clustered_obstacle_field(rng: np.random.Generator, batch: int, *, dim: int, n_discs: int,
                             start_center: np.ndarray, start_half: float, goal: np.ndarray,
                             goal_radius: float, cluster_radius: float,
                             disc_radius_range: tuple[float, float], gap: float,
                             max_tries: int = 100) -> dict[str, np.ndarray]:
    """Seeded clusters of discs across the route, one per swarm (``obstacle_layout="clustered"``).

    The cluster's centre lies on the start→goal axis, midway along the free stretch between the
    start box ``[start − h, start + h]^d`` and the goal ball, shifted sideways by an offset
    uniform in the ball of radius R_c = ``cluster_radius`` of the orthogonal complement, so the
    straight route crosses the cluster, mostly off-centre. Disc centres are uniform in the ball
    of radius R_c around it, radii uniform in ``disc_radius_range``; discs are placed one after
    another and each is resampled (vectorized over swarms) until it keeps a boundary gap
    ``>= gap`` to the discs already placed and stays clear of the start box and the goal ball
    (as in :func:`random_obstacle_field`); a swarm whose cluster jams starts it again. The gaps
    between neighbouring discs are mostly narrower than 2 r_o, so a robot between them senses
    two or more discs at once.

    Returns:
        ``{ObstacleSet field: array with leading axis batch}`` (discs only; boxes and walls empty).

    Raises:
        ValueError: when a disc cannot be placed in ``max_tries`` rounds.
    """
    start, goal, length, e, perp = _route(start_center, goal)
    near = start_half * float(np.abs(e).sum())  # the start box's extent along the axis
    mid = 0.5 * (near + length - goal_radius)
    # lateral offset uniform in the (d-1)-ball of radius R_c: the route meets the cluster
    lat = rng.normal(size=(batch, dim - 1))
    lat /= np.maximum(np.linalg.norm(lat, axis=-1, keepdims=True), 1e-12)
    lat *= cluster_radius * rng.uniform(0.0, 1.0, (batch, 1)) ** (1.0 / (dim - 1))
    centre = start + mid * e + lat @ perp                                    # (B, d)
    radii = rng.uniform(*disc_radius_range, (batch, n_discs))
    discs = np.zeros((batch, n_discs, dim))

    def sample(rows: np.ndarray) -> np.ndarray:
        u = rng.normal(size=(rows.size, dim))
        u /= np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
        rad = cluster_radius * rng.uniform(0.0, 1.0, rows.size) ** (1.0 / dim)
        return centre[rows] + rad[:, None] * u

    def bad_rows(rows: np.ndarray, j: int, c: np.ndarray) -> np.ndarray:
        r = radii[rows, j]
        bad = ~_clear_of_start_and_goal(c, r + gap, start, start_half, goal, goal_radius)
        if j:
            sep = np.linalg.norm(c[:, None, :] - discs[rows, :j], axis=-1)
            bad |= (sep < r[:, None] + radii[rows, :j] + gap).any(axis=-1)
        return bad

    # discs one after another, up to max_tries samples each; a swarm whose cluster jams (no
    # room left for the next disc) starts its cluster again, up to max_tries times
    todo = np.arange(batch if n_discs else 0)
    for _ in range(max_tries):
        if not todo.size:
            break
        jammed = todo[:0]
        for j in range(n_discs):
            rows = todo
            for _ in range(max_tries):
                c = sample(rows)
                bad = bad_rows(rows, j, c)
                discs[rows[~bad], j] = c[~bad]
                rows = rows[bad]
                if not rows.size:
                    break
            todo = np.setdiff1d(todo, rows)  # jammed swarms drop out of this round
            jammed = np.union1d(jammed, rows)
        todo = jammed
    if todo.size:
        raise ValueError(f"could not place n_discs={n_discs} discs in a cluster of radius "
                         f"cluster_radius={cluster_radius:g} in {max_tries} tries: lower n_discs "
                         "or disc_radius_range, or raise cluster_radius or the start-goal distance")
    empty = np.zeros((batch, 0, dim))
    return {
        "disc_centers": discs,
        "disc_radii": radii,
        "box_lows": empty,
        "box_highs": empty.copy(),
        "wall_starts": empty.copy(),
        "wall_ends": empty.copy(),
        "wall_half_widths": np.zeros((batch, 0)),
    }


def _check_range(name: str, value: Any) -> tuple[float, float]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}") from None
    lo = check_real(f"{name}[0]", lo, low=0.0, low_open=True)
    hi = check_real(f"{name}[1]", hi, low=lo)
    return (lo, hi)


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObstaclesParams(ScenarioParams):
    """Parameters of ``obstacles``: the common ones plus the layout, goal and sensing.

    Args:
        obstacles: a fixed shared layout (:class:`ObstacleSet` or a dict of its fields, no
            batch axis), or ``None`` for a seeded random layout per swarm.
        n_discs: discs in a random layout (>= 0).
        n_walls: walls in a random layout (>= 0).
        disc_radius_range: (low, high) of the random disc radii (0 < low <= high).
        wall_length_range: (low, high) of the random wall lengths (0 < low <= high).
        wall_half_width: half-thickness of the random walls (>= 0).
        field_half_width: lateral half-width of the random field; ``None`` means
            ``spread + 4``.
        start_center: centre of the start box ``(d,)``; ``None`` means the origin.
        goal: goal centre ``(d,)``; ``None`` means ``start_center + (2·spread + goal_radius +
            5)·e_x``. The goal ball must not overlap the start box.
        goal_radius: radius of the goal region (> 0).
        obstacle_range: obstacle-sensing range r_o, 0 < r_o <= visibility_radius; ``None``
            means ``visibility_radius / 3`` (1.0 at the default r = 3).
        safety_margin: clearance below which the ``clearance`` penalty starts,
            0 <= m <= obstacle_range; ``None`` means ``0.3·obstacle_range`` (0.3 by default).
        contact_penalty: penalty on contact, signed distance <= 0 (>= 0).
        goal_distance_clip: upper bound D of the ``goal_distance`` observation; ``None``
            means ``2(||goal - start_center|| + spread·sqrt(d))``.
        max_obstacle_points: K_o, the observed obstacle points per robot (one per sensed
            obstacle, nearest first), 1 <= K_o <= 64; 1 (the default) is the v0 layout, the
            closest point only (theory §4.2).
        obstacle_layout: how a layout is generated when ``obstacles`` is ``None``:
            ``"random"`` (``n_discs`` discs and ``n_walls`` walls scattered in the corridor) or
            ``"clustered"`` (the ``n_discs`` discs packed in a ball of radius
            ``cluster_radius`` across the route, plus ``n_walls`` random walls).
        cluster_radius: radius of the ball holding the disc centres of a clustered layout (> 0).

    Derived defaults: a field left to ``None`` is worked out from the fields it depends on
    (the rule is given with each field), so it always fits the other settings; only a value
    given explicitly can be refused. :meth:`replace` works the derived fields out again from
    the new values (an explicit value is kept).

    The v1 defaults (``max_cycles=1000``, ``interaction="inverse_square"``,
    ``collision_distance=None`` = min(δ, r/3)/4, ``n_discs=6``, ``n_walls=2``) replace v0's (800,
    exponential, 0.25, 4, 1), which :class:`ObstaclesParamsV0` keeps.
    """

    max_cycles: int = 1000
    interaction: Any = "inverse_square"
    collision_distance: float | None = None
    separated_start: bool = True
    obstacles: Any = None
    n_discs: int = 6
    n_walls: int = 2
    disc_radius_range: tuple[float, float] = (0.3, 0.8)
    wall_length_range: tuple[float, float] = (1.0, 2.0)
    wall_half_width: float = 0.1
    field_half_width: float | None = None
    start_center: Any = None
    goal: Any = None
    goal_radius: float = 2.0
    obstacle_range: float | None = None
    safety_margin: float | None = None
    contact_penalty: float = 10.0
    goal_distance_clip: float | None = None
    max_obstacle_points: int = 1
    obstacle_layout: str = "random"
    cluster_radius: float = 2.5

    #: fields whose ``None`` is worked out from the others (see the class docstring)
    DERIVED_FIELDS = ("field_half_width", "goal", "obstacle_range", "safety_margin",
                      "goal_distance_clip")

    DEFAULT_REWARD_WEIGHTS = {**ScenarioParams.DEFAULT_REWARD_WEIGHTS,
                              "clearance": 1.0, "progress": 1.0}

    def __post_init__(self) -> None:
        object.__setattr__(self, "_derived",
                           frozenset(k for k in self.DERIVED_FIELDS if getattr(self, k) is None))
        super().__post_init__()
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        d = self.dim
        if self.obstacles is not None:
            s("obstacles", resolve_obstacle_set(self.obstacles, d))
        s("n_discs", check_int("n_discs", self.n_discs, low=0))
        s("n_walls", check_int("n_walls", self.n_walls, low=0))
        s("disc_radius_range", _check_range("disc_radius_range", self.disc_radius_range))
        s("wall_length_range", _check_range("wall_length_range", self.wall_length_range))
        s("wall_half_width", check_real("wall_half_width", self.wall_half_width, low=0.0))
        if self.field_half_width is None:
            s("field_half_width", self.spread + 4.0)
        else:
            s("field_half_width", check_real("field_half_width", self.field_half_width,
                                             low=0.0, low_open=True))
        start = (np.zeros(d) if self.start_center is None
                 else check_array("start_center", self.start_center, shape=(d,)))
        s("start_center", tuple(float(v) for v in start))
        s("goal_radius", check_real("goal_radius", self.goal_radius, low=0.0, low_open=True))
        if self.goal is None:
            goal = start + (2.0 * self.spread + self.goal_radius + 5.0) * np.eye(d)[0]
        else:
            goal = check_array("goal", self.goal, shape=(d,))
        s("goal", tuple(float(v) for v in goal))
        sep = float(np.linalg.norm(goal - start))
        need = self.goal_radius + self.spread * math.sqrt(d)
        if sep <= need:
            raise ValueError(f"goal must lie farther than goal_radius + init spread·sqrt(d) = "
                             f"{need:.4g} from start_center (the goal region would overlap the "
                             f"start box), got distance {sep:.4g}")
        r_o, m = resolve_sensing(self.obstacle_range, self.safety_margin, self.visibility_radius)
        s("obstacle_range", r_o)
        s("safety_margin", m)
        s("contact_penalty", check_real("contact_penalty", self.contact_penalty, low=0.0))
        if self.goal_distance_clip is None:
            s("goal_distance_clip", 2.0 * (sep + self.spread * math.sqrt(d)))
        else:
            s("goal_distance_clip", check_real("goal_distance_clip", self.goal_distance_clip,
                                               low=0.0, low_open=True))
        s("max_obstacle_points", check_int("max_obstacle_points", self.max_obstacle_points,
                                           low=1, high=MAX_OBSTACLE_POINTS))
        check_choice("obstacle_layout", self.obstacle_layout, OBSTACLE_LAYOUTS)
        if self.obstacles is not None and self.obstacle_layout != "random":
            raise ValueError(f"obstacle_layout={self.obstacle_layout!r} generates a layout per "
                             "swarm, so it needs obstacles=None (a fixed layout was given)")
        s("cluster_radius", check_real("cluster_radius", self.cluster_radius, low=0.0,
                                       low_open=True))

    @property
    def obstacle_count(self) -> int:
        """Obstacles per swarm: the fixed layout's count, or those a generated layout places."""
        if self.obstacles is not None:
            return self.obstacles.count
        return self.n_discs + self.n_walls

    def replace(self, **changes: Any) -> "ObstaclesParams":
        """A copy with some fields changed (validated again); the fields that were derived
        (left to ``None``) are derived again from the new values unless given."""
        again = {k: None for k in getattr(self, "_derived", ()) if k not in changes}
        return super().replace(**again, **changes)


@dataclass(frozen=True)
class ObstaclesParamsV0(ObstaclesParams):
    """The v0 defaults: 800 steps, exponential interaction, collision at 0.25, 4 discs, 1 wall."""

    max_cycles: int = 800
    interaction: Any = None
    collision_distance: float | None = 0.25
    separated_start: bool = False
    n_discs: int = 4
    n_walls: int = 1


# ---------------------------------------------------------------------------------------------
# the scenario
# ---------------------------------------------------------------------------------------------
@register
class Obstacles(Scenario):
    """Aggregation and migration to a goal through obstacles (see the module docstring)."""

    name = "obstacles"
    version = 1
    Params = ObstaclesParams
    REFERENCE_LAW = "saturated_aggregation"
    COST_COMPONENTS = {
        **Scenario.COST_COMPONENTS,
        "contact": "1 while the robot touches or is inside an obstacle (signed distance <= 0)"}
    EPISODE_CONSTRAINTS = ("contact",)
    SUCCESS_DOC = ("no obstacle contact over the whole episode, and over the last "
                   "``success_window`` steps every alive robot inside the goal region at zero "
                   "cost")

    # -- layout ---------------------------------------------------------------------------
    def extra_fields(self) -> list[ObsField]:
        p = self.params
        d, ro, k = p.dim, p.obstacle_range, p.max_obstacle_points
        world = self.world_vectors
        if k == 1:  # the v0 layout
            points = [
                ObsField("obstacle_rel_pos", (d,), -ro, ro,
                         "v_i - x_i, closest obstacle boundary point within r_o (else 0)",
                         vector=world),
                ObsField("obstacle_mask", (1,), 0.0, 1.0, "1 when an obstacle is within r_o"),
            ]
        else:
            points = [
                ObsField("obstacle_rel_pos", (k, d), -ro, ro,
                         "p - x_i, closest boundary point of each obstacle within r_o, nearest "
                         "first (else 0)", vector=world),
                ObsField("obstacle_mask", (k,), 0.0, 1.0, "1 for a filled obstacle slot"),
            ]
        return points + [
            ObsField("goal_direction", (d,), -1.0, 1.0, "unit vector from the robot to the goal",
                     vector=world),
            ObsField("goal_distance", (1,), 0.0, p.goal_distance_clip,
                     "distance to the goal centre, clipped"),
        ]

    # -- obstacles ------------------------------------------------------------------------
    def obstacle_set(self, state: SwarmState) -> ObstacleSet:
        """The batched obstacle layout of ``state`` (arrays with leading axis B)."""
        ex = state.extras
        return ObstacleSet(dim=self.params.dim,
                           **{f: ex[k] for f, k in OBSTACLE_EXTRAS.items()})

    def obstacles_for(self, state: SwarmState, index: int) -> ObstacleSet:
        """The layout of swarm ``index`` (no batch axis), for the renderer."""
        ex = state.extras
        return ObstacleSet(dim=self.params.dim,
                           **{f: ex[k][index] for f, k in OBSTACLE_EXTRAS.items()})

    def _sensed(self, state: SwarmState, graph: LocalGraph | None):
        """``(rel, mask, sd)``: the observed points ``(B, N, d)`` (K_o = 1) or ``(B, N, K_o, d)``,
        their mask ``(B, N, K_o)`` and the signed distance to the closest obstacle ``(B, N)``."""
        cached = getattr(graph, "_obstacle_sensing", None) if graph is not None else None
        if cached is not None and cached[0] is state.pos:
            return cached[1]
        p = self.params
        if p.max_obstacle_points == 1:
            rel, sensed, sd = sense_obstacles(self.obstacle_set(state), state.pos,
                                              p.obstacle_range)
            out = (rel, sensed[..., None], sd)
        else:
            out = sense_obstacle_points(self.obstacle_set(state), state.pos, p.obstacle_range,
                                        p.max_obstacle_points)
        if graph is not None:
            graph._obstacle_sensing = (state.pos, out)
        return out

    def _goal_offsets(self, pos: np.ndarray):
        rel = np.asarray(self.params.goal) - pos
        dist = np.sqrt(np.einsum("...k,...k->...", rel, rel))
        return rel, dist

    # -- hooks ----------------------------------------------------------------------------
    def sample_positions(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        p = self.params
        start = np.asarray(p.start_center)
        pos = super().sample_positions(rng, batch) + start
        if p.obstacles is None or p.obstacles.count == 0:
            return pos
        for _ in range(p.max_init_tries):
            _, sd = closest_boundary(p.obstacles, pos)
            bad = (sd <= 0).any(axis=-1)
            if not bad.any():
                return pos
            pos[bad] = super().sample_positions(rng, int(bad.sum())) + start
        raise ValueError(f"could not sample a start outside the obstacles in max_init_tries="
                         f"{p.max_init_tries} tries: move start_center or the obstacles")

    def initial_extras(self, rng: np.random.Generator, batch: int,
                       pos: np.ndarray) -> dict[str, np.ndarray]:
        p = self.params
        if p.obstacles is None:
            clustered = p.obstacle_layout == "clustered"
            layout = random_obstacle_field(
                rng, batch, dim=p.dim, n_discs=0 if clustered else p.n_discs, n_walls=p.n_walls,
                start_center=np.asarray(p.start_center), start_half=p.spread,
                goal=np.asarray(p.goal), goal_radius=p.goal_radius,
                field_half_width=p.field_half_width, disc_radius_range=p.disc_radius_range,
                wall_length_range=p.wall_length_range, wall_half_width=p.wall_half_width,
                gap=max(p.safety_margin, p.collision_distance), max_tries=p.max_init_tries)
            if clustered:
                discs = clustered_obstacle_field(
                    rng, batch, dim=p.dim, n_discs=p.n_discs,
                    start_center=np.asarray(p.start_center), start_half=p.spread,
                    goal=np.asarray(p.goal), goal_radius=p.goal_radius,
                    cluster_radius=p.cluster_radius, disc_radius_range=p.disc_radius_range,
                    gap=max(p.safety_margin, p.collision_distance), max_tries=p.max_init_tries)
                layout["disc_centers"] = discs["disc_centers"]
                layout["disc_radii"] = discs["disc_radii"]
        else:
            o = p.obstacles
            layout = {f: np.broadcast_to(getattr(o, f), (batch,) + getattr(o, f).shape).copy()
                      for f in OBSTACLE_EXTRAS}
        extras = {OBSTACLE_EXTRAS[f]: v for f, v in layout.items()}
        alive = np.ones(pos.shape[:2], bool)
        xb = barycenter(pos, alive)
        in_goal = np.linalg.norm(xb - np.asarray(p.goal), axis=-1) <= p.goal_radius
        extras["time_to_goal"] = np.where(in_goal, 0, -1).astype(np.int64)
        extras["goal_distance_prev"] = self._goal_offsets(pos)[1]
        return extras

    def advance(self, state: SwarmState, vel: np.ndarray) -> SwarmState:
        """x' = u (base integration), plus the goal bookkeeping in ``extras``."""
        new = super().advance(state, vel)
        p = self.params
        extras = dict(state.extras)
        extras["goal_distance_prev"] = self._goal_offsets(state.pos)[1]
        xb = barycenter(new.pos, new.alive)
        in_goal = np.linalg.norm(xb - np.asarray(p.goal), axis=-1) <= p.goal_radius
        ttg = state.extras["time_to_goal"]
        extras["time_to_goal"] = np.where((ttg < 0) & in_goal, new.t, ttg).astype(np.int64)
        return SwarmState(new.pos, new.vel, new.alive, new.t, extras)

    def observe_extra(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        p = self.params
        rel, sensed, _ = self._sensed(state, graph)
        g_rel, g_dist = self._goal_offsets(state.pos)
        safe = g_dist > 0
        direction = np.where(safe[..., None], g_rel / np.where(safe, g_dist, 1.0)[..., None], 0.0)
        return {
            "obstacle_rel_pos": rel,
            "obstacle_mask": sensed.astype(float),
            "goal_direction": np.clip(direction, -1.0, 1.0),
            "goal_distance": np.minimum(g_dist, p.goal_distance_clip)[..., None],
        }

    def reward_terms(self, state: SwarmState, graph: LocalGraph,
                     vel: np.ndarray) -> dict[str, np.ndarray]:
        p = self.params
        terms = super().reward_terms(state, graph, vel)
        _, _, sd = self._sensed(state, graph)
        terms["clearance"] = clearance_term(sd, p.safety_margin, p.contact_penalty)
        dist = self._goal_offsets(state.pos)[1]
        terms["progress"] = (state.extras["goal_distance_prev"] - dist) / (p.max_speed * p.dt)
        return terms

    def cost_terms(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        terms = super().cost_terms(state, graph)
        _, _, sd = self._sensed(state, graph)
        terms["contact"] = safety.obstacle_contact(sd, state.alive).astype(float)
        return terms

    def task_done(self, state: SwarmState, graph: LocalGraph) -> np.ndarray:
        dist = self._goal_offsets(state.pos)[1]
        alive = state.alive
        return ~(alive & (dist > self.params.goal_radius)).any(axis=-1) & alive.any(axis=-1)

    def extra_metrics(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        p = self.params
        _, _, sd = self._sensed(state, graph)
        alive = state.alive
        cap = p.goal_distance_clip
        min_clear = np.minimum(np.where(alive, sd, np.inf).min(axis=-1, initial=np.inf), cap)
        dist = self._goal_offsets(state.pos)[1]
        n_alive = np.maximum(alive.sum(axis=-1), 1)
        xb = barycenter(state.pos, alive)
        return {
            "min_clearance": min_clear,
            "contacts": (alive & (sd <= 0)).sum(axis=-1),
            "goal_reached": (alive & (dist <= p.goal_radius)).sum(axis=-1) / n_alive,
            "goal_distance": np.linalg.norm(xb - np.asarray(p.goal), axis=-1),
            "time_to_goal": state.extras["time_to_goal"].copy(),
        }

    # -- rendering ------------------------------------------------------------------------
    def render_overlay(self, ax, state: SwarmState, index: int) -> None:
        """Draw the goal region (and the start box centre) on a matplotlib axes."""
        from matplotlib.patches import Circle

        p = self.params
        g = np.asarray(p.goal)[:2]
        ax.add_patch(Circle(g, p.goal_radius, facecolor="tab:green", alpha=0.2,
                            edgecolor="tab:green", zorder=0))
        ax.plot(*g, marker="*", color="tab:green", markersize=10, zorder=2)


@register
class ObstaclesV0(Obstacles):
    """``obstacles`` v0: the v1 task with the v0 defaults (reproduces v0 exactly)."""

    version = 0
    Params = ObstaclesParamsV0
