"""Decentralized baseline policies: the thesis laws acting only on an env's observations.

``baselines.make(name, env, **params)`` builds a policy for a swarm_marl environment (the
PettingZoo :class:`~swarm_marl.envs.parallel.SwarmParallelEnv`, the vectorized
:class:`~swarm_marl.envs.batched.BatchedSwarmEnv`, or a bare
:class:`~swarm_marl.scenarios.Scenario`). A policy reads each robot's own observation through
``env.observation_layout`` (named slices, no magic indices), evaluates the law with the kernels
of :mod:`baselines.laws` (the same code as the pure full-state laws) and converts the desired
velocity to an action in ``[-1, 1]^d`` with
:func:`swarm_marl.core.saturation.velocity_to_action` for the env's saturation model.

=========================  ==========================================================  ==================
name                       desired velocity from robot i's observation                 needs fields
=========================  ==========================================================  ==================
``gazi_passino``           ``Σ_j g(x_i - x_j)`` over all others, Eq. (3.2.1)           ``max_neighbors = n-1``
``local_aggregation``      ``Σ_{j∈N_i} g(x_i - x_j)``, Eq. (3.3.37)                    neighbours
``saturated_aggregation``  ``k u/(1+||u||)``, ``u = Σ g + Σ_p u^o + goal``, (4.1.1)  neighbours
``virtual_robot``          ``k (u + u^o)/(1+||u + u^o||)`` (theory §4.2), or per pair   neighbours
``swarm_path_following``   ``Σ_{j∈N_i} g + u_g`` (+ ``u^o``), Eq. (3.4.5)              ``guidance_velocity``
=========================  ==========================================================  ==================

Fields read: ``neighbor_rel_pos`` ``(K, d)`` (``x_j - x_i``), ``neighbor_mask`` ``(K,)``, and
when present ``obstacle_rel_pos`` ``(K_o, d)`` (``p - x_i``, one sensed point per obstacle,
nearest first; ``(d,)`` when K_o = 1), ``obstacle_mask`` ``(K_o,)``, ``goal_direction``
``(d,)``, ``goal_distance`` ``(1,)``, ``guidance_velocity`` ``(d,)``. ``saturated_aggregation``
sums the repulsion of every filled obstacle slot (theory §4.1.4: one virtual robot per sensed
obstacle), ``virtual_robot`` uses slot 0, the closest point (theory §4.2); with K_o = 1 the
two coincide. ``swarm_path_following`` sums every slot.

Parameters default from the env (``interaction`` a, b, c, family; ``r`` = visibility radius;
``k`` = max speed; ``r_o`` = obstacle range) and are validated. What a policy cannot honour
is reported: an error when the observation lacks what the law needs, a
:class:`BaselineWarning` when it can only approximate it (e.g. ``gazi_passino`` sees only the
robots within the visibility radius).

Documented extension (not thesis text): on a scenario with ``goal_direction`` the saturated
and virtual-robot laws add ``goal_gain · goal_direction · min(goal_distance, 1)`` to ``u``
before the saturation (the ``obstacles`` scenario's migration to the goal).

Environments cap speeds (``norm``: ``||v|| <= max_speed``); a velocity the env cannot apply is
sent along its own ray at the largest reachable speed (``velocity_to_action``), and
:attr:`BaselinePolicy.last_unreachable_fraction` reports how often that happened.

Unicycles (``dynamics="unicycle"``, theory §11.8): the law's desired velocity drives the point
ℓ = ``offset`` ahead of the robot's axle through the off-axis feedback linearization
(:func:`baselines.laws.unicycle_action`, ``v = uᵀh``, ``ω = uᵀh⊥/ℓ``), with the robot's heading
h read from its ``heading`` observation; ``offset`` defaults to ``max_speed / max_turn_rate``
(1/π ≈ 0.32 at the defaults), for which the point obeys the env's actuator model exactly. The
robot itself trails the point by ℓ, so a law's equilibria and paths hold for the robots up to ℓ.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, Mapping

import numpy as np

from baselines.laws import (
    CUTOFFS,
    goal_input,
    neighbor_input,
    obstacle_repulsion,
    saturated_law,
    unicycle_action,
)
from swarm_marl.core._validate import check_choice, check_real
from swarm_marl.core.dynamics import off_axis_velocity, unicycle_commands
from swarm_marl.core.interactions import FAMILIES, Interaction, make_interaction
from swarm_marl.core.saturation import saturate, velocity_to_action

__all__ = [
    "BaselinePolicy",
    "BaselineWarning",
    "GaziPassinoPolicy",
    "LocalAggregationPolicy",
    "SaturatedAggregationPolicy",
    "SwarmPathFollowingPolicy",
    "VirtualRobotPolicy",
    "make",
    "names",
]


class BaselineWarning(UserWarning):
    """A baseline runs on an env whose parameters it can only approximate."""


_DICT_OBS_EXCLUDED = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_mask")


class BaselinePolicy:
    """Base class: observation parsing, parameter defaults and the action conversion.

    Args:
        env: a swarm_marl env (``.params`` and ``.observation_layout``) or a Scenario.
        **params: law parameters (see each subclass); unknown names raise ``ValueError``.

    Attributes:
        params: the validated law parameters (dict).
        interaction: the law g.
        last_unreachable_fraction: share of robots whose last desired velocity the env's
            saturation could not apply exactly.
    """

    name: ClassVar[str] = ""
    #: law parameters accepted by this policy (besides the interaction's family, a, b, c)
    PARAMS: ClassVar[tuple[str, ...]] = ("r",)

    def __init__(self, env: Any, **params: Any) -> None:
        self.env_params = getattr(env, "params", None)
        layout = getattr(env, "observation_layout", None) or getattr(env, "layout", None)
        if self.env_params is None or layout is None:
            raise ValueError(f"{self.name} needs a swarm_marl env or scenario (with .params and "
                             f".observation_layout), got {type(env).__name__}")
        self.layout = layout
        scenario = env if hasattr(env, "action_bounds") else getattr(env, "scenario", None)
        # a scenario may append non-motion action parts (e.g. a broadcast message): the thesis
        # laws leave them at the value nearest 0 inside their bounds (a silent message)
        self._extra_action = None
        if scenario is not None and scenario.action_size > env.params.dim:
            lo, hi = scenario.action_bounds()
            d = env.params.dim
            self._extra_action = np.clip(0.0, lo[d:], hi[d:]).astype(np.float32)
        p = self.env_params
        self.n_agents, self.dim = p.n_agents, p.dim
        self.max_speed, self.saturation = p.max_speed, p.saturation
        self.max_neighbors = p.max_neighbors
        allowed = set(self.PARAMS) | {"interaction", "family", "a", "b", "c", "offset"}
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise ValueError(f"{self.name} got unknown parameter(s) {unknown}; allowed: "
                             f"{sorted(allowed)}")
        self.interaction = self._interaction(params)
        self._require("neighbor_rel_pos", "neighbor_mask")
        r = params.get("r", p.visibility_radius)
        self.radius = check_real("r", r, low=0.0, low_open=True)
        if self.radius > p.visibility_radius:
            raise ValueError(f"{self.name}: r={self.radius:g} exceeds the env's visibility_radius="
                             f"{p.visibility_radius:g}; a robot cannot see that far")
        self.params: dict[str, Any] = {"r": self.radius}
        self._configure(params)
        self._configure_unicycle(params)
        if self.max_neighbors < self.n_agents - 1 and self.name != "gazi_passino":
            warnings.warn(f"{self.name}: env max_neighbors={self.max_neighbors} < n_agents-1="
                          f"{self.n_agents - 1}; a robot with more visible neighbours uses only "
                          "its K nearest, a truncation of the thesis law", BaselineWarning,
                          stacklevel=3)
        if self.saturation == "smooth":
            warnings.warn(f"{self.name}: the env's 'smooth' saturation cannot reach speeds above "
                          "max_speed/2 along the axes from the action box; faster desired "
                          "velocities are capped along their direction", BaselineWarning,
                          stacklevel=3)
        self.last_unreachable_fraction = 0.0

    # -- configuration --------------------------------------------------------------------
    def _interaction(self, params: Mapping[str, Any]) -> Interaction:
        base = self.env_params.interaction
        if "interaction" in params:
            if any(k in params for k in ("family", "a", "b", "c")):
                raise ValueError(f"{self.name}: pass either interaction=... or family/a/b/c, "
                                 "not both")
            return make_interaction(params["interaction"])
        fields = base.to_dict()
        for key in ("family", "a", "b", "c"):
            if key in params:
                fields[key] = params[key]
        if fields["family"] not in FAMILIES:
            raise ValueError(f"family must be one of {list(FAMILIES)}, got {fields['family']!r}")
        return Interaction(**fields)

    def _configure(self, params: Mapping[str, Any]) -> None:
        """Validate the subclass' parameters into ``self.params``."""

    def _configure_unicycle(self, params: Mapping[str, Any]) -> None:
        """``offset`` ℓ of the off-axis point on a unicycle env (``self.offset``; ``None`` on a
        single integrator, where passing it is an error)."""
        p = self.env_params
        self.offset = None
        if getattr(p, "dynamics", "single_integrator") != "unicycle":
            if "offset" in params:
                raise ValueError(f"{self.name}: offset is the off-axis point of a unicycle; this "
                                 "env has dynamics='single_integrator'")
            return
        self._require("heading")
        ell = params.get("offset", p.max_speed / p.max_turn_rate)
        self.offset = check_real("offset", ell, low=0.0, low_open=True)
        self.params["offset"] = self.offset
        if p.max_speed * p.dt / self.offset >= 2.0:
            warnings.warn(f"{self.name}: offset={self.offset:g} <= max_speed·dt/2 = "
                          f"{p.max_speed * p.dt / 2:g}: the discrete heading loop of the off-axis "
                          "linearization (gain dt·k/ℓ) overshoots and may not settle",
                          BaselineWarning, stacklevel=4)

    def _require(self, *names: str) -> None:
        missing = [n for n in names if n not in self.layout.slices]
        if missing:
            raise ValueError(f"{self.name} needs the observation field(s) {missing}, which this "
                             f"scenario does not provide (fields: {list(self.layout.slices)})")

    def has(self, name: str) -> bool:
        """Whether the env's observation has the field ``name``."""
        return name in self.layout.slices

    # -- the law ----------------------------------------------------------------------------
    def neighbor_term(self, fields: Mapping[str, np.ndarray], pair_saturation=None) -> np.ndarray:
        """``Σ_j g(x_i - x_j)`` over the observed neighbours within ``r`` ``(..., d)``."""
        rel = np.asarray(fields["neighbor_rel_pos"], dtype=float)
        mask = np.asarray(fields["neighbor_mask"]) > 0.5
        if self.radius < self.env_params.visibility_radius:
            mask = mask & (np.sqrt(np.einsum("...k,...k->...", rel, rel)) <= self.radius)
        return neighbor_input(self.interaction, rel, mask, pair_saturation)

    def velocity(self, fields: Mapping[str, np.ndarray]) -> np.ndarray:
        """Desired velocity ``(..., d)`` from the named observation fields ``{name: (..., *shape)}``."""
        raise NotImplementedError

    # -- acting ---------------------------------------------------------------------------
    def fields(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of flat observations ``(..., obs_dim)``."""
        obs = np.asarray(obs)
        if obs.shape[-1:] != (self.layout.size,):
            raise ValueError(f"{self.name}: observations must have last axis {self.layout.size} "
                             f"(the env's flat layout), got shape {obs.shape}")
        return self.layout.unflatten(obs)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(..., action_size)`` (float32; motion in ``[-1, 1]``) for flat observations.

        Works for one robot ``(obs_dim,)``, one swarm ``(N, obs_dim)`` or a vectorized env's
        ``(B, N, obs_dim)``.
        """
        fields = self.fields(obs)
        v = self.velocity(fields)
        actions, applied = self.motion_action(v, fields)
        off = np.sqrt(np.einsum("...k,...k->...", applied - v, applied - v))
        self.last_unreachable_fraction = float(np.mean(off > 1e-6 * self.max_speed)) if off.size else 0.0
        actions = actions.astype(np.float32)
        if self._extra_action is not None:
            extra = np.broadcast_to(self._extra_action, actions.shape[:-1] + self._extra_action.shape)
            actions = np.concatenate([actions, extra], axis=-1)
        return actions

    def motion_action(self, v: np.ndarray, fields: Mapping[str, np.ndarray]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``(motion actions, applied velocities)`` for desired velocities ``v (..., d)``.

        Single integrator: the env's actuator model inverted
        (:func:`~swarm_marl.core.saturation.velocity_to_action`). Unicycle: the off-axis
        linearization (:func:`baselines.laws.unicycle_action`) with the observed ``heading``;
        the applied velocity is then that of the point ``offset`` ahead of the axle.
        """
        if self.offset is None:
            actions = velocity_to_action(v, self.saturation, self.max_speed)
            applied, _ = saturate(actions, self.saturation, self.max_speed)
            return actions, applied
        p = self.env_params
        h = np.asarray(fields["heading"], dtype=float)
        actions = unicycle_action(v, h, max_speed=p.max_speed, max_turn_rate=p.max_turn_rate,
                                  saturation=p.saturation, offset=self.offset, reverse=p.reverse)
        speed, omega, _ = unicycle_commands(actions, p.saturation, p.max_speed, p.max_turn_rate,
                                            p.reverse)
        h = h / np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-12)
        return actions, off_axis_velocity(speed, omega, h, self.offset)

    def act(self, observations: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Actions for a PettingZoo observation dict ``{agent: obs}`` (flat or dict obs mode)."""
        if not isinstance(observations, Mapping):
            raise ValueError(f"{self.name}.act expects a dict {{agent: observation}}; for arrays "
                             f"use act_batch, got {type(observations).__name__}")
        agents = list(observations)
        if not agents:
            return {}
        flat = np.stack([self._flat(observations[a]) for a in agents])
        actions = self.act_batch(flat)
        return dict(zip(agents, actions, strict=True))

    def __call__(self, observations):
        """``act`` for dicts, ``act_batch`` for arrays."""
        if isinstance(observations, Mapping):
            return self.act(observations)
        return self.act_batch(observations)

    def _flat(self, ob: Any) -> np.ndarray:
        if not isinstance(ob, Mapping):
            return np.asarray(ob, dtype=np.float32)
        # obs_mode="dict": {"self": non-neighbour fields in layout order, "neighbors": [rel_pos,
        # rel_vel], "mask"}
        lay = self.layout
        out = np.zeros(lay.size, np.float32)
        selfv = np.asarray(ob["self"], np.float32)
        start = 0
        for f in lay.fields:
            if f.name in _DICT_OBS_EXCLUDED:
                continue
            out[lay.slices[f.name]] = selfv[start:start + f.size]
            start += f.size
        nb = np.asarray(ob["neighbors"], np.float32)
        d = self.dim
        out[lay.slices["neighbor_rel_pos"]] = nb[:, :d].ravel()
        out[lay.slices["neighbor_rel_vel"]] = nb[:, d:].ravel()
        out[lay.slices["neighbor_mask"]] = np.asarray(ob["mask"], np.float32).ravel()
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.interaction.to_dict()}, {self.params})"


class GaziPassinoPolicy(BaselinePolicy):
    """Eq. (3.2.1), ``ẋ_i = Σ_{j≠i} g(x_i - x_j)`` [T], as far as the observation allows.

    Needs ``max_neighbors == n_agents - 1`` (one slot per other robot); even then a robot sees
    only the robots within the visibility radius, so the law equals Eq. (3.2.1) only while the
    swarm's diameter is ``<= r`` (a :class:`BaselineWarning` says so).
    """

    name = "gazi_passino"

    def _configure(self, params):
        if self.max_neighbors != self.n_agents - 1:
            raise ValueError(f"gazi_passino needs one neighbour slot per other robot: "
                             f"max_neighbors={self.max_neighbors}, need n_agents-1="
                             f"{self.n_agents - 1}")
        warnings.warn(f"gazi_passino on an env sees only robots within visibility_radius="
                      f"{self.env_params.visibility_radius:g}: it equals the fully connected "
                      "Eq. (3.2.1) only while the swarm diameter is <= r (local interaction "
                      "otherwise)", BaselineWarning, stacklevel=4)

    def velocity(self, fields):
        return self.neighbor_term(fields)


class LocalAggregationPolicy(BaselinePolicy):
    """Eq. (3.3.37), ``ẋ_i = Σ_{j∈N_i(t)} g(x_i - x_j)`` [T] (switching topology).

    Parameters: ``r`` (<= the env's visibility radius; default equal), interaction overrides.
    A fixed topology (Eq. 3.3.1) is not available: observations carry no robot identities.
    """

    name = "local_aggregation"

    def velocity(self, fields):
        return self.neighbor_term(fields)


class _ObstacleMixin:
    """Shared configuration of the obstacle term (``r_o``, ``b_o``, cut-off)."""

    def _configure_obstacles(self, params, need: bool) -> None:
        p = self.env_params
        env_ro = getattr(p, "obstacle_range", None)
        self.obstacles_on = self.has("obstacle_rel_pos") and self.has("obstacle_mask")
        if need and not self.obstacles_on:
            raise ValueError(f"{self.name} needs the observation fields 'obstacle_rel_pos' and "
                             f"'obstacle_mask' (an obstacle scenario); fields: "
                             f"{list(self.layout.slices)}")
        given = sorted(k for k in ("r_o", "b_o", "cutoff") if k in params)
        if given and not self.obstacles_on:
            raise ValueError(f"{self.name}: obstacle parameter(s) {given} given, but this scenario "
                             "observes no obstacle (no 'obstacle_rel_pos' / 'obstacle_mask' "
                             "fields)")
        r_o = params.get("r_o", env_ro if env_ro is not None else self.radius)
        r_o = check_real("r_o", r_o, low=0.0, low_open=True)
        if env_ro is not None and r_o > env_ro:
            raise ValueError(f"{self.name}: r_o={r_o:g} exceeds the env's obstacle_range="
                             f"{env_ro:g}; obstacles farther than that are not observed")
        self.params["r_o"] = r_o
        self.params["b_o"] = check_real("b_o", params.get("b_o", 5.0), low=0.0)
        #: K_o, the observed obstacle slots (``obstacle_mask`` ``(K_o,)``; 0 without obstacles)
        self.obstacle_slots = self.layout.shapes["obstacle_mask"][0] if self.obstacles_on else 0
        if self.obstacles_on:
            k, d = self.obstacle_slots, self.dim
            want = [(k, d)] + ([(d,)] if k == 1 else [])
            if self.layout.shapes["obstacle_mask"] != (k,) or \
                    self.layout.shapes["obstacle_rel_pos"] not in want:
                raise ValueError(f"{self.name}: obstacle fields must be 'obstacle_rel_pos' (K_o, d) "
                                 f"(or (d,) when K_o = 1) and 'obstacle_mask' (K_o,), got "
                                 f"{self.layout.shapes['obstacle_rel_pos']} and "
                                 f"{self.layout.shapes['obstacle_mask']}")
        self.params["cutoff"] = check_choice("cutoff", params.get("cutoff", "smooth"), CUTOFFS)

    def obstacle_term(self, fields, closest_only: bool = False) -> np.ndarray | None:
        """``u_i^o`` of the observed virtual robots, or ``None`` without obstacle fields.

        The sum of the repulsions of every observed slot (one virtual robot per sensed
        obstacle, theory §4.1.4), or of slot 0 alone with ``closest_only`` (the single virtual
        robot of theory §4.2: the scenario fills the slots nearest first).
        """
        if not self.obstacles_on:
            return None
        mask = np.asarray(fields["obstacle_mask"])
        slots = mask.shape[-1]
        rel_o = np.asarray(fields["obstacle_rel_pos"], dtype=float)
        rel_o = rel_o.reshape(mask.shape + (self.dim,))  # (..., d) when K_o = 1
        active = mask > 0.5
        if closest_only and slots > 1:
            rel_o, active = rel_o[..., :1, :], active[..., :1]
        rep = obstacle_repulsion(rel_o, active, self.params["b_o"], self.params["r_o"],
                                 self.params["cutoff"])
        return rep.sum(axis=-2)

    def _configure_goal(self, params) -> None:
        self.goal_on = self.has("goal_direction")
        gain = check_real("goal_gain", params.get("goal_gain", 1.0 if self.goal_on else 0.0),
                          low=0.0)
        if gain > 0 and not self.goal_on:
            raise ValueError(f"{self.name}: goal_gain={gain:g} needs the 'goal_direction' "
                             "observation field, which this scenario does not provide")
        self.params["goal_gain"] = gain

    def goal_term(self, fields) -> np.ndarray | None:
        """The documented goal-seeking extension, or ``None``."""
        if not self.goal_on or self.params["goal_gain"] == 0:
            return None
        dist = fields["goal_distance"] if self.has("goal_distance") else None
        return goal_input(fields["goal_direction"], self.params["goal_gain"], dist)


class SaturatedAggregationPolicy(_ObstacleMixin, BaselinePolicy):
    """Eq. (4.1.1) with the 4.1.4 obstacle term (theory §4.1.4) and the goal extension.

    Parameters: ``k`` (saturation gain; default the env's max speed), ``r``, ``r_o``
    (default the env's obstacle range), ``b_o`` (5), ``cutoff`` (``"smooth"``/``"hard"``),
    ``goal_gain`` (1 on a goal scenario, else 0), interaction overrides. One virtual robot per
    observed obstacle slot, summed (the 4.1.4 reading): it equals
    ``laws.saturated_aggregation(per_obstacle=True)`` while a robot senses at most K_o
    obstacles (the env's ``max_obstacle_points``). With K_o = 1 (the ``obstacles`` default)
    only the closest point is observed and the law coincides with ``virtual_robot``; a
    :class:`BaselineWarning` says so when the env can hold more obstacles than slots.
    The bounded (exponential) robot-robot repulsion does not keep robots apart when obstacles
    squeeze the swarm (theory §4.1.4): collisions between robots are possible in narrow passages.
    """

    name = "saturated_aggregation"
    PARAMS = ("r", "k", "r_o", "b_o", "cutoff", "goal_gain")
    per_pair = False
    #: sum every observed obstacle slot (4.1.4) rather than the closest one only (4.2)
    per_obstacle: ClassVar[bool] = True

    def _configure(self, params):
        k = check_real("k", params.get("k", self.max_speed), low=0.0, low_open=True)
        if k > self.max_speed:
            warnings.warn(f"{self.name}: k={k:g} > the env's max_speed={self.max_speed:g}; the env "
                          "caps faster velocities", BaselineWarning, stacklevel=4)
        self.params["k"] = k
        self._configure_obstacles(params, need=False)
        self._configure_goal(params)
        count = getattr(self.env_params, "obstacle_count", None)
        if self.per_obstacle and self.obstacles_on and count is not None \
                and count > self.obstacle_slots:
            warnings.warn(f"{self.name}: the env observes at most max_obstacle_points="
                          f"{self.obstacle_slots} of its {count} obstacles per robot, so the "
                          "theory §4.1.4 sum over sensed obstacles keeps the nearest "
                          f"{self.obstacle_slots}"
                          + (" (with 1 it coincides with virtual_robot)"
                             if self.obstacle_slots == 1 else "")
                          + "; raise max_obstacle_points for the full law", BaselineWarning,
                          stacklevel=4)

    def velocity(self, fields):
        k = self.params["k"]
        u = self.neighbor_term(fields, pair_saturation=k if self.per_pair else None)
        goal = self.goal_term(fields)
        if goal is not None:
            u = u + goal
        u_o = self.obstacle_term(fields, closest_only=not self.per_obstacle)
        return saturated_law(u, k, u_o, u_pair_saturated=self.per_pair)


class VirtualRobotPolicy(SaturatedAggregationPolicy):
    """The refined law of 4.2 with a single virtual robot (theory §4.2, §11.4-§11.5) [R].

    As :class:`SaturatedAggregationPolicy`, but only the closest observed obstacle point acts
    (slot 0; the scenario fills the slots nearest first), whatever the env's K_o; plus
    ``per_pair`` (``False``: saturation of the total input, default; ``True``: per-pair
    saturation [U]). It equals ``laws.virtual_robot`` on the env's state.
    """

    name = "virtual_robot"
    PARAMS = SaturatedAggregationPolicy.PARAMS + ("per_pair",)
    per_obstacle = False

    def _configure(self, params):
        per_pair = params.get("per_pair", False)
        if not isinstance(per_pair, (bool, np.bool_)):
            raise ValueError(f"per_pair must be a bool, got {per_pair!r}")
        self.per_pair = bool(per_pair)
        super()._configure(params)
        self.params["per_pair"] = self.per_pair
        if not self.obstacles_on:
            warnings.warn("virtual_robot: this scenario observes no obstacle, so the law reduces "
                          "to the saturated aggregation of Eq. (4.1.1)"
                          + (" with per-pair saturation" if self.per_pair else ""),
                          BaselineWarning, stacklevel=4)


class SwarmPathFollowingPolicy(_ObstacleMixin, BaselinePolicy):
    """Eq. (3.4.5), ``ẋ_i = Σ_{j∈N_i(t)} g(x_i - x_j) + u_g`` [T], with ``u_g`` observed.

    ``u_g`` (Eq. 3.4.6) is the env's ``guidance_velocity`` field: the scenario runs the guidance
    law on the barycenter centrally (theory §11.7), so the guidance gains are the env's. With
    obstacle fields (``path_obstacle``) the unsaturated virtual-robot repulsion ``u^o`` is
    added (``avoid_obstacles=True``; the thesis' method for Fig. 6.16 is unknown [U]).
    Parameters: ``r``, ``r_o``, ``b_o``, ``cutoff``, ``avoid_obstacles``, interaction overrides.
    """

    name = "swarm_path_following"
    PARAMS = ("r", "r_o", "b_o", "cutoff", "avoid_obstacles")

    #: guidance parameters belong to the env (the scenario runs the guidance law centrally)
    GUIDANCE_PARAMS: ClassVar[tuple[str, ...]] = ("speed", "guidance_speed", "k1", "k2", "k_phi",
                                                  "psi_a", "path")

    def __init__(self, env: Any, **params: Any) -> None:
        given = sorted(set(params) & set(self.GUIDANCE_PARAMS))
        if given:
            raise ValueError(f"swarm_path_following: the guidance parameters {given} belong to the "
                             "env (the path_following scenario computes u_g from the barycenter "
                             "and broadcasts it, theory §11.7); set them when creating the env")
        super().__init__(env, **params)

    def _configure(self, params):
        self._require("guidance_velocity")
        avoid = params.get("avoid_obstacles", True)
        if not isinstance(avoid, (bool, np.bool_)):
            raise ValueError(f"avoid_obstacles must be a bool, got {avoid!r}")
        self._configure_obstacles(params, need=False)
        self.obstacles_on = self.obstacles_on and bool(avoid)
        self.params["avoid_obstacles"] = bool(avoid)

    def velocity(self, fields):
        v = self.neighbor_term(fields) + np.asarray(fields["guidance_velocity"], dtype=float)
        u_o = self.obstacle_term(fields)
        return v if u_o is None else v + u_o


_POLICIES: dict[str, type[BaselinePolicy]] = {
    cls.name: cls for cls in (GaziPassinoPolicy, LocalAggregationPolicy,
                              SaturatedAggregationPolicy, VirtualRobotPolicy,
                              SwarmPathFollowingPolicy)
}


def _register_consensus() -> None:
    # the Chapter 5 rendezvous baseline lives in its own module (it is stateful and talks
    # through the message channel) but is made like the others
    from baselines.rendezvous import ConsensusRendezvous

    _POLICIES[ConsensusRendezvous.name] = ConsensusRendezvous


_register_consensus()


def names() -> list[str]:
    """Names of the baseline policies, sorted."""
    return sorted(_POLICIES)


def make(name: str, env: Any, **params: Any) -> BaselinePolicy:
    """The baseline ``name`` for ``env`` (see the module docstring for names and parameters).

    Raises:
        ValueError: unknown name, unknown or invalid parameter, or an env whose observation
            lacks what the law needs.
    """
    if name not in _POLICIES:
        raise ValueError(f"unknown baseline {name!r}; available: {names()}")
    return _POLICIES[name](env, **params)
