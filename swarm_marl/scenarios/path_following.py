"""Swarm path following with a virtual-target guidance velocity (thesis Secs. 3.4, 6.5).

Theory (docs/theory.md): §3.4, §8 (S5), §10.7, §11.7.

Description
-----------
``n_agents`` kinematic robots (ẋ_i = u_i, planar) must follow a path (a straight line, a
circle, a lemniscate or user waypoints) as one cohesive swarm. A virtual target with
abscissa s moves along the path, and the guidance law of Lapierre/Bibuli (Eqs. 3.4.1–3.4.4)
computed from the swarm barycenter x̄ and the integrated heading ψ̂ = ∫ r dt produces one
common guidance velocity u_g = U [cos ψ̂, sin ψ̂] (Eq. 3.4.6). Every robot observes u_g and the
barycenter's path error (docs/theory.md §11.7: x̄ is computed centrally and broadcast; the thesis does
not say how robots learn it). The thesis' swarm law ẋ_i = Σ_{j∈N_i} g(x_i − x_j) + u_g
(Eq. 3.4.5) is the ``path_following`` baseline: with the symmetric unsaturated law
dx̄/dt = u_g exactly, so x̄ behaves as a unicycle and (s_1, y_1, ψ̃) → 0 (theory §3.4.2); under the
env's saturation that identity only holds while no robot saturates (theory §10.7).

The virtual-target state (s, ψ̂) lives in ``state.extras`` (``path_s``, ``path_psi_hat``) and
is advanced once per step by :func:`~swarm_marl.core.guidance.guidance_step` with the
barycenter of the positions *before* the step, exactly as the "Discrete form" of theory §3.4.2.
The observed u_g is therefore the one the thesis law applies during the next step.

Optionally a disc obstacle sits on the path (``path_obstacle``; thesis Fig. 6.16, whose
obstacle method is unknown [U]) and robots get the ``obstacles`` scenario's virtual-robot
observations.

Action space
------------
``Box(-1, 1, (2,), float32)`` per agent: a velocity command scaled by ``max_speed`` and then
saturated by ``saturation`` (``norm``: ||v|| <= k; ``box``: per axis; ``smooth``: Eq. 4.1.1).
With ``dynamics="unicycle"`` (the USVs of the thesis cannot move sideways): ``(a_v, a_ω)``,
saturated as a 2-vector, then scaled to the forward speed v (``max_speed``) and the turn rate ω
(``max_turn_rate``) (:mod:`swarm_marl.core.dynamics`).

Observation space
-----------------
A flat ``Box`` (float32, finite bounds) with this layout (K = ``max_neighbors``, U =
``guidance_speed``, E = ``path_error_clip``, r_o = ``obstacle_range``; ``env.observation_layout``
gives the slices), or the dict form with ``obs_mode="dict"``:

======================  ==========  =================  =============================================
field                   shape       bounds             meaning
======================  ==========  =================  =============================================
``velocity``            (2,)        [-k, k]            own velocity applied in the last step
``guidance_velocity``   (2,)        [-U, U]            u_g = U [cos ψ̂, sin ψ̂] (Eq. 3.4.6), the
                                                       same for every robot
``path_error``          (2,)        [-E, E]            (s_1, y_1) of the barycenter w.r.t. the
                                                       virtual target (along-, cross-track),
                                                       clipped at E
``obstacle_rel_pos``    (2,)        [-r_o, r_o]        only with ``path_obstacle``: v_i - x_i,
                                                       closest boundary point within r_o, else 0
``obstacle_mask``       (1,)        [0, 1]             only with ``path_obstacle``: 1 when sensed
``neighbor_count``      (1,)        [0, n-1]           number of robots within r
``neighbor_rel_pos``    (K, 2)      [-r, r]            x_j - x_i of the K nearest visible robots
``neighbor_rel_vel``    (K, 2)      [-2k, 2k]          v_j - v_i for the same slots
``neighbor_mask``       (K,)        [0, 1]             1 for a filled slot, 0 for an empty one
======================  ==========  =================  =============================================

With ``dynamics="unicycle"`` a field ``heading`` (2,) in [-1, 1], ``(cos θ, sin θ)``, follows
``velocity``. With ``body_frame=True`` the velocity, ``guidance_velocity``, ``obstacle_rel_pos``
and the neighbour vectors are expressed in the robot's own frame (x-axis along its heading),
``heading`` is ``(1, 0)``, and ``path_error`` (already in the path's Frenet frame) is unchanged.

Rewards
-------
Per robot, ``Σ_term reward_weights[term] · term`` with (defaults in brackets):

* ``cohesion`` [1.0], ``collision`` [1.0], ``connectivity`` [1.0], ``effort`` [0.05]: as in
  ``aggregation``.
* ``cross_track`` [1.0]: ``-min(|y_1| / E, 1)`` (shared by the team).
* ``along_track`` [0.5]: ``-min(|s_1| / E, 1)`` (shared by the team).
* ``clearance`` [1.0], only with ``path_obstacle``: as in ``obstacles`` (``-contact_penalty``
  on contact, ``-((m - σ)/m)²`` inside the safety margin m).

Swarm metrics add ``cross_track_error`` |y_1|, ``along_track_error`` |s_1|, ``course_error``
|ψ̃| (unclipped), ``path_abscissa`` s, and with ``path_obstacle`` ``min_clearance`` and
``contacts``.

Starting state
--------------
The ``aggregation`` start box (uniform in ``[-s, s]²``, resampled until connected), centred at
P(s_a) + ``start_offset``·n(s_a) with s_a = ``start_abscissa`` and n the left normal (so the
initial cross-track error is about ``start_offset``; the default -3 starts outside the CCW
circle). The virtual target starts at the closest abscissa to the barycenter, with ψ̂ equal to
the path tangent there (ψ̃ = 0). Zero velocities. ``reset(options={"initial_positions":
array(n, 2)})`` fixes the start. With the unicycle, headings are uniform in [-π, π)
(``options["initial_headings"]``: ``(n,)`` radians).

Episode end
-----------
No termination; truncation after ``max_cycles`` steps (default 1000 = 50 s).

Arguments
---------
All :class:`~swarm_marl.scenarios.base.ScenarioParams` fields (as in ``aggregation``; ``dim``
must be 2, ``max_cycles`` defaults to 1000), plus

* ``path="circle"``: a spec accepted by :func:`~swarm_marl.core.paths.make_path` (default CCW
  circle of radius 15 around the origin);
* ``guidance_speed=None`` (U, 0 < U <= max_speed; default ``0.4·max_speed``, 0.4 at k = 1),
  ``k1=1.0``, ``k2=1.0``, ``k_phi=0.4``, ``psi_a=π/4`` (0 < ψ_a < π/2): the guidance gains;
* ``start_abscissa=0.0``, ``start_offset=-3.0``;
* ``path_error_clip=10.0`` (E);
* ``path_obstacle=None``: ``None`` or a dict / :class:`PathObstacle` with ``s`` (abscissa of
  the disc centre's foot point; default ``start_abscissa + 10``), ``radius`` (1.0) and
  ``offset`` (lateral offset along the left normal, 0.0); it must not overlap the start box;
* ``obstacle_range=None`` (r_o <= visibility_radius; default ``visibility_radius / 3``),
  ``safety_margin=None`` (m <= r_o; default ``0.3·r_o``), ``contact_penalty=10.0``.

A ``None`` default is derived from the parameters it depends on, so it fits whatever else is
set; only a value given explicitly can be refused (with a message naming it).

The thesis' values of U, k_1, k_2, k_φ, ψ_a, a, b, c and r for the USV runs are unknown [U]
(theory §3.4.2). The defaults scale the verified test S5 of theory §8 (R = 60 m, k_φ = 0.1 /m, U = 1 m/s,
a = 0.01, b = 0.2, c = 25) down to the env's interaction (a = 0.5, b = 2, c = 1, δ ≈ 1.18,
r = 3) and max speed k = 1: lengths by 1/4 (R = 15, k_φ = 0.4), U = 0.4·k so the swarm law
Σ g + u_g stays below k near equilibrium (|Σ g| <= 0.6·k leaves room for cohesion).

Safety cost and success
-----------------------
Kept out of the reward (docs/theory.md §7.7). Per robot and step the **cost** is ``proximity``
(1 while another robot is closer than ``collision_distance``), plus ``contact`` with a
``path_obstacle`` (1 while the robot touches or is inside it); ``env.costs``,
``env.cost_terms``. An episode **succeeds** (``env.success``) when no robot touched the
obstacle and, over each of its last ``success_window`` steps (default: the last tenth), the
swarm paid no cost, stayed connected and tracked the path with |y_1| <= ``track_tolerance``
and |s_1| <= ``track_tolerance`` (default 0.25).

Version history
---------------
* v1: ``interaction="inverse_square"``, ``collision_distance=None`` (min(δ, r/3)/4) and
  ``separated_start=True`` (docs/theory.md §7.7); the safety cost, the success criterion,
  ``success_window`` and ``track_tolerance``. ``path_following_v0`` keeps the v0 defaults and
  reproduces v0 exactly.
* v0: initial release.
* v0 (additive): ``dynamics="unicycle"`` (ẋ = v (cos θ, sin θ), θ̇ = ω; actions (v, ω); the
  ``heading`` field; ``max_turn_rate``, ``reverse``, ``body_frame``; theory §11.8). The guidance
  law still runs on the barycenter of the robots' positions. The default
  ``dynamics="single_integrator"`` keeps the layout and the trajectories bit for bit, so the
  version stays 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from swarm_marl.core import safety
from swarm_marl.core._validate import check_real
from swarm_marl.core.context import LocalGraph
from swarm_marl.core.geometry import barycenter
from swarm_marl.core.guidance import GuidanceGains, frenet_errors, guidance_step
from swarm_marl.core.obstacles import ObstacleSet, box_query, sense_obstacles
from swarm_marl.core.paths import Path, make_path
from swarm_marl.scenarios.base import ObsField, Scenario, ScenarioParams, SwarmState
from swarm_marl.scenarios.obstacles import clearance_term, resolve_sensing
from swarm_marl.scenarios.registry import register

__all__ = ["PathObstacle", "PathFollowingParams", "PathFollowingParamsV0", "PathFollowing",
           "PathFollowingV0"]


@dataclass(frozen=True)
class PathObstacle:
    """A disc obstacle placed relative to the path (thesis Fig. 6.16).

    Args:
        s: abscissa of the foot point of the centre on the path; ``None`` is resolved by
            :class:`PathFollowingParams` to ``start_abscissa + 10``.
        radius: disc radius (> 0).
        offset: lateral offset of the centre along the left normal (0: on the path).
    """

    s: float | None = None
    radius: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.s is not None:
            object.__setattr__(self, "s", check_real("path_obstacle.s", self.s))
        object.__setattr__(self, "radius", check_real("path_obstacle.radius", self.radius,
                                                      low=0.0, low_open=True))
        object.__setattr__(self, "offset", check_real("path_obstacle.offset", self.offset))


@dataclass(frozen=True)
class PathFollowingParams(ScenarioParams):
    """Parameters of ``path_following`` (see the module docstring for defaults and why).

    Args:
        path: a path spec for :func:`~swarm_marl.core.paths.make_path` (resolved to a Path).
        guidance_speed: U = |u_g|, 0 < U <= max_speed; ``None`` means ``0.4·max_speed``.
        k1, k2, k_phi: guidance gains (> 0).
        psi_a: approach angle, 0 < ψ_a < π/2.
        start_abscissa: abscissa s_a of the start box's foot point.
        start_offset: signed lateral offset of the start box centre (left normal positive).
        path_error_clip: bound E of the ``path_error`` observation and scale of the
            ``cross_track`` / ``along_track`` rewards (> 0).
        path_obstacle: ``None``, a :class:`PathObstacle` or a dict of its fields.
        obstacle_range: obstacle-sensing range r_o, 0 < r_o <= visibility_radius; ``None``
            means ``visibility_radius / 3`` (1.0 at the default r = 3).
        safety_margin: clearance penalty margin, 0 <= m <= obstacle_range; ``None`` means
            ``0.3·obstacle_range``.
        contact_penalty: penalty on contact (>= 0).
        track_tolerance: the success criterion's bound on the tracking errors |y_1| and
            |s_1| (> 0).

    The v1 defaults ``interaction="inverse_square"`` and ``collision_distance=None`` (min(δ, r/3)/4)
    replace v0's (exponential, 0.25), which :class:`PathFollowingParamsV0` keeps.

    Derived defaults: a field left to ``None`` (and ``path_obstacle.s``) is worked out from the
    fields it depends on, so it always fits the other settings; only a value given explicitly
    can be refused. :meth:`replace` works the derived fields out again from the new values.
    """

    max_cycles: int = 1000
    interaction: Any = "inverse_square"
    collision_distance: float | None = None
    separated_start: bool = True
    path: Any = "circle"
    guidance_speed: float | None = None
    k1: float = 1.0
    k2: float = 1.0
    k_phi: float = 0.4
    psi_a: float = math.pi / 4
    start_abscissa: float = 0.0
    start_offset: float = -3.0
    path_error_clip: float = 10.0
    path_obstacle: Any = None
    obstacle_range: float | None = None
    safety_margin: float | None = None
    contact_penalty: float = 10.0
    track_tolerance: float = 0.25

    #: fields whose ``None`` is worked out from the others (see the class docstring)
    DERIVED_FIELDS = ("guidance_speed", "obstacle_range", "safety_margin")

    DEFAULT_REWARD_WEIGHTS = {**ScenarioParams.DEFAULT_REWARD_WEIGHTS,
                              "cross_track": 1.0, "along_track": 0.5, "clearance": 1.0}

    def __post_init__(self) -> None:
        derived = {k for k in self.DERIVED_FIELDS if getattr(self, k) is None}
        ob = self.path_obstacle
        ob_s = ob.get("s") if isinstance(ob, Mapping) else getattr(ob, "s", None)
        if ob is not None and ob_s is None:
            derived.add("path_obstacle.s")
        object.__setattr__(self, "_derived", frozenset(derived))
        super().__post_init__()
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if self.dim != 2:
            raise ValueError(f"path_following is planar: dim must be 2, got {self.dim}")
        s("path", make_path(self.path))
        s("track_tolerance", check_real("track_tolerance", self.track_tolerance, low=0.0,
                                        low_open=True))
        if self.guidance_speed is None:
            s("guidance_speed", 0.4 * self.max_speed)
        else:
            U = check_real("guidance_speed", self.guidance_speed, low=0.0, low_open=True)
            if U > self.max_speed:
                raise ValueError(f"guidance_speed must be in (0, max_speed] = (0, "
                                 f"{self.max_speed:g}] (the robots could not keep up), got {U:g}")
            s("guidance_speed", U)
        # validates k1, k2, k_phi, psi_a (messages name them)
        gains = GuidanceGains(self.guidance_speed, self.k1, self.k2, self.k_phi, self.psi_a)
        for name in ("k1", "k2", "k_phi", "psi_a"):
            s(name, getattr(gains, name))
        s("start_abscissa", check_real("start_abscissa", self.start_abscissa))
        s("start_offset", check_real("start_offset", self.start_offset))
        s("path_error_clip", check_real("path_error_clip", self.path_error_clip, low=0.0,
                                        low_open=True))
        r_o, m = resolve_sensing(self.obstacle_range, self.safety_margin, self.visibility_radius)
        s("obstacle_range", r_o)
        s("safety_margin", m)
        s("contact_penalty", check_real("contact_penalty", self.contact_penalty, low=0.0))
        if ob is not None:
            if isinstance(ob, Mapping):
                unknown = sorted(set(ob) - {"s", "radius", "offset"})
                if unknown:
                    raise ValueError(f"path_obstacle has unknown key(s) {unknown}; allowed: "
                                     "['offset', 'radius', 's']")
                ob = PathObstacle(**ob)
            if not isinstance(ob, PathObstacle):
                raise ValueError("path_obstacle must be None, a PathObstacle or a dict with "
                                 f"keys s, radius, offset; got {type(ob).__name__}")
            if ob.s is None:
                ob = PathObstacle(self.start_abscissa + 10.0, ob.radius, ob.offset)
            s("path_obstacle", ob)
            c = self.obstacle_center
            lo = self.start_center - self.spread
            _, sd = box_query(c[None], lo[None], (lo + 2 * self.spread)[None])
            gap = max(self.safety_margin, self.collision_distance)
            if float(sd[0, 0]) <= ob.radius + gap:
                raise ValueError(f"path_obstacle (centre {np.round(c, 3).tolist()}, radius "
                                 f"{ob.radius:g}) overlaps the start box of half-side "
                                 f"{self.spread:.3g} around "
                                 f"{np.round(self.start_center, 3).tolist()} (with a gap of "
                                 f"{gap:g}): move it along the path (s) or change "
                                 "start_offset / start_abscissa")

    def replace(self, **changes: Any) -> "PathFollowingParams":
        """A copy with some fields changed (validated again); the fields that were derived
        (left to ``None``) are derived again from the new values unless given."""
        derived = getattr(self, "_derived", frozenset())
        again: dict[str, Any] = {k: None for k in derived & set(self.DERIVED_FIELDS)
                                 if k not in changes}
        ob = self.path_obstacle
        if "path_obstacle.s" in derived and "path_obstacle" not in changes:
            again["path_obstacle"] = PathObstacle(None, ob.radius, ob.offset)
        return super().replace(**again, **changes)

    @property
    def gains(self) -> GuidanceGains:
        """The guidance gains as a :class:`~swarm_marl.core.guidance.GuidanceGains`."""
        return GuidanceGains(self.guidance_speed, self.k1, self.k2, self.k_phi, self.psi_a)

    @property
    def start_center(self) -> np.ndarray:
        """Centre of the start box, P(s_a) + start_offset·n(s_a)."""
        path: Path = self.path
        sa = self.start_abscissa
        return path.point(sa) + self.start_offset * path.normal(sa)

    @property
    def obstacle_center(self) -> np.ndarray | None:
        """Centre of the path obstacle (``None`` without one)."""
        ob = self.path_obstacle
        if ob is None:
            return None
        path: Path = self.path
        return path.point(ob.s) + ob.offset * path.normal(ob.s)


@dataclass(frozen=True)
class PathFollowingParamsV0(PathFollowingParams):
    """The v0 defaults: exponential interaction (a = 0.5, b = 2, c = 1), collision at 0.25."""

    interaction: Any = None
    collision_distance: float | None = 0.25
    separated_start: bool = False


@register
class PathFollowing(Scenario):
    """Swarm path following (see the module docstring)."""

    name = "path_following"
    version = 1
    Params = PathFollowingParams
    REFERENCE_LAW = "swarm_path_following"
    COST_COMPONENTS = {
        **Scenario.COST_COMPONENTS,
        "contact": "with a ``path_obstacle`` only: 1 while the robot touches or is inside it"}
    EPISODE_CONSTRAINTS = ("contact",)
    SUCCESS_DOC = ("no obstacle contact over the whole episode, and over the last "
                   "``success_window`` steps zero cost, a connected proximity graph and both "
                   "tracking errors |y_1|, |s_1| at most ``track_tolerance``")

    def __init__(self, params: ScenarioParams | None = None, **kwargs: Any) -> None:
        super().__init__(params, **kwargs)
        p = self.params
        self.path: Path = p.path
        self.gains = p.gains
        if p.path_obstacle is None:
            self._obstacles = ObstacleSet(dim=2)
        else:
            self._obstacles = ObstacleSet(dim=2, disc_centers=p.obstacle_center[None],
                                          disc_radii=[p.path_obstacle.radius])

    # -- layout ---------------------------------------------------------------------------
    def extra_fields(self) -> list[ObsField]:
        p = self.params
        U, E, ro = p.guidance_speed, p.path_error_clip, p.obstacle_range
        world = self.world_vectors
        out = [
            ObsField("guidance_velocity", (2,), -U, U, "u_g = U [cos psi_hat, sin psi_hat]",
                     vector=world),
            ObsField("path_error", (2,), -E, E, "(s1, y1) of the barycenter, clipped"),
        ]
        if p.path_obstacle is not None:
            out += [
                ObsField("obstacle_rel_pos", (2,), -ro, ro,
                         "v_i - x_i, closest obstacle boundary point within r_o (else 0)",
                         vector=world),
                ObsField("obstacle_mask", (1,), 0.0, 1.0, "1 when an obstacle is within r_o"),
            ]
        return out

    # -- obstacles ------------------------------------------------------------------------
    def obstacle_set(self, state: SwarmState | None = None) -> ObstacleSet:
        """The (shared, unbatched) obstacle layout: the path obstacle, or an empty set."""
        return self._obstacles

    def obstacles_for(self, state: SwarmState, index: int) -> ObstacleSet:
        """The layout for the renderer (shared by all swarms)."""
        return self._obstacles

    def _sensed(self, state: SwarmState, graph: LocalGraph | None):
        cached = getattr(graph, "_obstacle_sensing", None) if graph is not None else None
        if cached is not None and cached[0] is state.pos:
            return cached[1]
        out = sense_obstacles(self._obstacles, state.pos, self.params.obstacle_range)
        if graph is not None:
            graph._obstacle_sensing = (state.pos, out)
        return out

    # -- guidance -------------------------------------------------------------------------
    def path_errors(self, state: SwarmState, graph: LocalGraph | None = None):
        """``(s1, y1, psi_tilde)`` of the barycenter of each swarm, each ``(B,)``.

        With ``graph`` (the step's context) the result is computed once per step and shared
        by observations, rewards and metrics.
        """
        key = (state.pos, state.extras["path_s"], state.extras["path_psi_hat"])
        cached = getattr(graph, "_path_errors", None) if graph is not None else None
        if cached is not None and all(a is b for a, b in zip(cached[0], key, strict=True)):
            return cached[1]
        xb = barycenter(state.pos, state.alive)
        out = frenet_errors(self.path, state.extras["path_s"], xb, state.extras["path_psi_hat"])
        if graph is not None:
            graph._path_errors = (key, out)
        return out

    def guidance_velocity(self, state: SwarmState) -> np.ndarray:
        """u_g = U [cos ψ̂, sin ψ̂] of each swarm ``(B, 2)`` (Eq. 3.4.6)."""
        psi = state.extras["path_psi_hat"]
        return self.gains.speed * np.stack([np.cos(psi), np.sin(psi)], axis=-1)

    # -- hooks ----------------------------------------------------------------------------
    def sample_positions(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        return super().sample_positions(rng, batch) + self.params.start_center

    def initial_extras(self, rng: np.random.Generator, batch: int,
                       pos: np.ndarray) -> dict[str, np.ndarray]:
        xb = barycenter(pos, np.ones(pos.shape[:2], bool))
        s0 = np.asarray(self.path.project(xb), dtype=float).reshape(batch)
        return {"path_s": s0, "path_psi_hat": np.asarray(self.path.tangent_angle(s0), float)}

    def advance(self, state: SwarmState, vel: np.ndarray) -> SwarmState:
        """x' = u (base integration); the virtual target advances by one guidance step
        computed from the barycenter before the step (theory §3.4.2, Discrete form)."""
        xb = barycenter(state.pos, state.alive)
        _, s_next, psi_next, _ = guidance_step(self.path, self.gains, state.extras["path_s"],
                                               state.extras["path_psi_hat"], xb, self.params.dt)
        new = super().advance(state, vel)
        extras = dict(state.extras)
        extras["path_s"] = s_next
        extras["path_psi_hat"] = psi_next
        return SwarmState(new.pos, new.vel, new.alive, new.t, extras)

    def observe_extra(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        p = self.params
        B, N = state.alive.shape
        s1, y1, _ = self.path_errors(state, graph)
        E = p.path_error_clip
        err = np.clip(np.stack([s1, y1], axis=-1), -E, E)
        U = p.guidance_speed
        out = {
            "guidance_velocity": np.broadcast_to(
                np.clip(self.guidance_velocity(state), -U, U)[:, None, :], (B, N, 2)),
            "path_error": np.broadcast_to(err[:, None, :], (B, N, 2)),
        }
        if p.path_obstacle is not None:
            rel, sensed, _ = self._sensed(state, graph)
            out["obstacle_rel_pos"] = rel
            out["obstacle_mask"] = sensed[..., None].astype(float)
        return out

    def reward_terms(self, state: SwarmState, graph: LocalGraph,
                     vel: np.ndarray) -> dict[str, np.ndarray]:
        p = self.params
        terms = super().reward_terms(state, graph, vel)
        s1, y1, _ = self.path_errors(state, graph)
        E = p.path_error_clip
        shape = state.alive.shape
        terms["cross_track"] = np.broadcast_to(-np.minimum(np.abs(y1) / E, 1.0)[:, None],
                                               shape).copy()
        terms["along_track"] = np.broadcast_to(-np.minimum(np.abs(s1) / E, 1.0)[:, None],
                                               shape).copy()
        if p.path_obstacle is not None:
            _, _, sd = self._sensed(state, graph)
            terms["clearance"] = clearance_term(sd, p.safety_margin, p.contact_penalty)
        return terms

    def cost_terms(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        terms = super().cost_terms(state, graph)
        if self.params.path_obstacle is not None:
            _, _, sd = self._sensed(state, graph)
            terms["contact"] = safety.obstacle_contact(sd, state.alive).astype(float)
        return terms

    def task_done(self, state: SwarmState, graph: LocalGraph) -> np.ndarray:
        s1, y1, _ = self.path_errors(state, graph)
        tol = self.params.track_tolerance
        return (graph.components == 1) & (np.abs(y1) <= tol) & (np.abs(s1) <= tol)

    def extra_metrics(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        s1, y1, psit = self.path_errors(state, graph)
        out = {"cross_track_error": np.abs(y1), "along_track_error": np.abs(s1),
               "course_error": np.abs(psit), "path_abscissa": state.extras["path_s"].copy()}
        if self.params.path_obstacle is not None:
            _, _, sd = self._sensed(state, graph)
            alive = state.alive
            out["min_clearance"] = np.where(alive, sd, np.inf).min(axis=-1)
            out["contacts"] = (alive & (sd <= 0)).sum(axis=-1)
        return out

    # -- rendering ------------------------------------------------------------------------
    def render_overlay(self, ax, state: SwarmState, index: int) -> None:
        """Draw the path, the virtual target P(s) and the barycenter."""
        path = self.path
        s_t = float(state.extras["path_s"][index])
        if path.closed:
            grid = np.linspace(0.0, path.length, 512)
        elif math.isfinite(path.length):
            grid = np.linspace(-5.0, path.length + 5.0, 512)
        else:
            grid = np.linspace(s_t - 40.0, s_t + 40.0, 2)
        pts = path.point(grid)
        ax.plot(pts[:, 0], pts[:, 1], color="tab:purple", lw=1.0, ls="--", zorder=0)
        tgt = path.point(s_t)
        ax.plot(tgt[0], tgt[1], marker="x", color="tab:purple", markersize=9, zorder=5)
        xb = barycenter(state.pos[index], state.alive[index])
        ax.plot(xb[0], xb[1], marker="+", color="k", markersize=9, zorder=5)


@register
class PathFollowingV0(PathFollowing):
    """``path_following`` v0: the v1 task with the v0 defaults (reproduces v0 exactly)."""

    version = 0
    Params = PathFollowingParamsV0
