"""The JAX scenario: the pipeline of :meth:`swarm_marl.scenarios.Scenario.step` for one swarm.

A :class:`JaxScenario` wraps the numpy scenario it ports (built and validated from the same
keywords, so there is one definition of every default, range and observation layout) and
composes the same hooks in the same order as the numpy base class::

    command (saturate) -> faults.before_dynamics -> advance -> advance_heading (unicycle)
      -> apply_extra_actions -> faults.after_dynamics -> perceive -> observe, reward_terms,
      terminations, metrics

Every hook is a pure function of one swarm's :class:`SwarmState` (arrays ``(N, d)``, ``(N,)``
and per-swarm extras without a batch axis); ``jax.vmap`` makes the batch. Scenario files
override hooks exactly where their numpy twins do, and register themselves for the numpy
class they port (:func:`register`).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from swarm_marl.core import rewards as R
from swarm_marl.core.dynamics import HEADING_KEY
from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.graphs import connected_components, proximity_adjacency
from swarm_marl.jax.core import rewards as JR
from swarm_marl.jax.core.dynamics import (
    chord_velocity,
    heading_vectors,
    to_body_frame,
    unicycle_commands,
    wrap_heading,
)
from swarm_marl.jax.core.faults import JaxFaults, draw_sensing_noise, draw_step_noise
from swarm_marl.jax.core.geometry import integrate, saturate
from swarm_marl.jax.core.perception import (
    Graph,
    algebraic_connectivity,
    gather_relative,
    is_connected,
    perceive,
)
from swarm_marl.scenarios import Scenario
from swarm_marl.scenarios.base import SUCCESS_STREAK_KEY, SUCCESS_VIOLATED_KEY

__all__ = ["JaxScenario", "StepOut", "SwarmState", "jax_scenario_for", "register"]


@struct.dataclass
class SwarmState:
    """One swarm's state (the numpy :class:`~swarm_marl.scenarios.SwarmState` without its
    batch axis, in float32 / int32).

    Attributes:
        pos, vel: ``(N, d)`` positions and the velocities applied in the last step.
        alive: ``(N,)`` robots still operating.
        t: steps since reset (int32 scalar).
        extras: the scenario's per-swarm arrays, under the numpy engine's keys.
    """

    pos: jnp.ndarray
    vel: jnp.ndarray
    alive: jnp.ndarray
    t: jnp.ndarray
    extras: dict = struct.field(default_factory=dict)


class StepOut(NamedTuple):
    """What :meth:`JaxScenario.step` returns for one swarm."""

    state: SwarmState
    obs: jnp.ndarray          # (N, D) float32
    reward: jnp.ndarray       # (N,) weighted reward
    terms: dict               # {term: (N,)}
    terminated: jnp.ndarray   # (N,) bool
    metrics: dict             # {name: scalar}
    saturated: jnp.ndarray    # (N,) bool
    graph: Graph
    cost: jnp.ndarray         # (N,) the sum of the cost components (not in the reward)
    cost_terms: dict          # {component: (N,)} in {0, 1}
    success: jnp.ndarray      # bool: the success criterion after this step


_REGISTRY: dict[type, type["JaxScenario"]] = {}


def register(numpy_cls: type[Scenario]):
    """Class decorator: the decorated :class:`JaxScenario` ports ``numpy_cls``."""
    def deco(cls):
        cls.numpy_cls = numpy_cls
        _REGISTRY[numpy_cls] = cls
        return cls
    return deco


#: the numpy hooks a port reproduces; a numpy subclass that overrides one of them (a new
#: scenario version with new semantics) has no JAX port until one is registered for it
PORTED_HOOKS = ("observation_fields", "extra_fields", "initial_state", "initial_extras",
                "sample_positions", "observe_extra", "command", "advance", "advance_heading",
                "reward_terms", "terminations", "extra_metrics", "metrics", "split_actions",
                "apply_extra_actions", "perceive", "observe", "step", "action_bounds",
                "cost_terms", "task_done", "track_success", "success", "_resample_disconnected",
                "_too_close")


def jax_scenario_for(scenario: Scenario) -> "JaxScenario":
    """The JAX port of a numpy scenario instance (an error naming the scenario when there is
    none, e.g. a numpy subclass that changes a hook the port reproduces)."""
    for cls in type(scenario).__mro__:
        port = _REGISTRY.get(cls)
        if port is None:
            continue
        changed = [h for h in PORTED_HOOKS
                   if getattr(type(scenario), h, None) is not getattr(cls, h, None)]
        if changed:
            raise ValueError(f"scenario {scenario.name!r} ({type(scenario).__name__}) overrides "
                             f"{changed} of {cls.__name__}, which the JAX engine has no port "
                             "of; use parallel_env for it")
        return port(scenario)
    raise ValueError(f"scenario {scenario.name!r} has no JAX port; ported: "
                     f"{sorted(c.name for c in _REGISTRY)}")


def _squared_distances(pos: jnp.ndarray) -> jnp.ndarray:
    """``||x_i - x_j||²`` ``(N, N)`` (the starts compare them with squared radii: no sqrt)."""
    diff = pos[:, None, :] - pos[None, :, :]
    return jnp.sum(diff * diff, axis=-1)


class JaxScenario:
    """Base class of the JAX ports (see the module docstring).

    Args:
        scenario: the numpy scenario (its validated ``params`` and ``layout`` are used as is).

    Attributes:
        np: the numpy scenario.
        params, layout: its parameters and observation layout.
        faults: the :class:`~swarm_marl.jax.core.faults.JaxFaults` hooks.
    """

    numpy_cls: ClassVar[type[Scenario]] = Scenario

    def __init__(self, scenario: Scenario) -> None:
        self.np = scenario
        self.params = p = scenario.params
        self.layout = scenario.layout
        self.name = scenario.name
        self.unicycle = scenario.unicycle
        self.n, self.d = p.n_agents, p.dim
        self.action_size = int(scenario.action_size)
        lo, hi = scenario.action_bounds()
        self.action_low, self.action_high = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        self.faults = JaxFaults(p.faults, p.max_speed, "norm" if self.unicycle else p.saturation,
                                p.visibility_radius, self.n, self.d)
        self.cohesion_scale = R.cohesion_scale(p.interaction, p.visibility_radius)

    # -- numpy interop --------------------------------------------------------------------
    def extras_from_numpy(self, extras: Mapping[str, np.ndarray]) -> dict:
        """One numpy swarm's extras (no batch axis) as JAX arrays: floats to float32,
        integers to int32."""
        out = {}
        for k, v in extras.items():
            v = np.asarray(v)
            if v.dtype == bool:
                out[k] = jnp.asarray(v)
            elif np.issubdtype(v.dtype, np.integer):
                out[k] = jnp.asarray(v, jnp.int32)
            else:
                out[k] = jnp.asarray(v, jnp.float32)
        return out

    def extras_to_numpy(self, extras: Mapping[str, np.ndarray]) -> dict:
        """The inverse of :meth:`extras_from_numpy` (float64, int64)."""
        out = {}
        for k, v in extras.items():
            v = np.asarray(v)
            if v.dtype == bool:
                out[k] = v.copy()
            elif np.issubdtype(v.dtype, np.integer):
                out[k] = v.astype(np.int64)
            else:
                out[k] = v.astype(np.float64)
        return out

    # -- reset ----------------------------------------------------------------------------
    def uniform_box(self, key) -> jnp.ndarray:
        """Positions uniform in ``[-s, s]^d`` ``(N, d)``."""
        s = self.params.spread
        return jax.random.uniform(key, (self.n, self.d), minval=-s, maxval=s)

    def is_connected(self, pos: jnp.ndarray) -> jnp.ndarray:
        """Whether the proximity graph of ``pos`` (all robots) is connected."""
        r = self.params.visibility_radius
        return is_connected(_squared_distances(pos) <= r * r)

    def too_close(self, pos: jnp.ndarray) -> jnp.ndarray:
        """``(N,)``: robots closer than ``collision_distance`` to a lower-indexed robot."""
        lower = jnp.tri(self.n, k=-1, dtype=bool)
        cd = self.params.collision_distance
        return ((_squared_distances(pos) < cd * cd) & lower).any(-1)

    #: redraw rounds of :meth:`separate` made from a pool of spare draws before any
    #: ``while_loop``, and the pool's size (per swarm, shared by its candidate starts)
    SEPARATION_ROUNDS: ClassVar[int] = 3
    SEPARATION_POOL: ClassVar[int] = 8

    def separate(self, key, pos: jnp.ndarray) -> jnp.ndarray:
        """``separated_start`` on candidate starts ``(C, N, d)``: round after round, every
        robot closer than ``collision_distance`` to a lower-indexed one is redrawn, up to
        ``max_init_tries`` rounds (the numpy start's first stage, on each candidate).

        The first :attr:`SEPARATION_ROUNDS` rounds take their redraws, in order, from one pool
        of :attr:`SEPARATION_POOL` spare draws, each used at most once (so every redraw is a
        fresh uniform, as in numpy); a ``while_loop`` goes on only for a candidate still too
        close after them or left without spares (rare: under ``vmap`` a loop runs as many
        rounds as its worst lane, and drawing a spare for every robot would cost more
        random numbers than the start itself).
        """
        p = self.params
        if not p.separated_start:
            return pos
        s = p.spread
        close_of = jax.vmap(self.too_close)
        rounds = min(self.SEPARATION_ROUNDS, p.max_init_tries)
        k_pool, key = jax.random.split(key)
        pool = jax.random.uniform(k_pool, (self.SEPARATION_POOL, self.d), minval=-s, maxval=s)
        used = jnp.int32(0)
        for _ in range(rounds):
            close = close_of(pos).reshape(-1)
            slot = used + jnp.cumsum(close) - 1
            take = close & (slot < self.SEPARATION_POOL)
            fresh = pool[jnp.clip(slot, 0, self.SEPARATION_POOL - 1)].reshape(pos.shape)
            pos = jnp.where(take.reshape(pos.shape[:2])[..., None], fresh, pos)
            used = used + close.sum()
        # a robot left without a spare is still close: the loop below redraws it

        def cond(st):
            return st[2].any() & (st[3] < p.max_init_tries)

        def body(st):
            k, sub = jax.random.split(st[0])
            fresh = jax.random.uniform(sub, st[1].shape, minval=-s, maxval=s)
            x = jnp.where(st[2][..., None], fresh, st[1])
            return k, x, close_of(x), st[3] + 1

        return jax.lax.while_loop(cond, body, (key, pos, close_of(pos), rounds))[1]

    def connected_box(self, key) -> jnp.ndarray:
        """The base start: uniform in the box; with ``separated_start`` robots too close to
        another are redrawn (:meth:`separate`); with ``connected_start`` the whole swarm is
        redrawn until its proximity graph is connected (up to ``max_init_tries`` redraws, as
        the numpy start; after them the last draw is kept, where numpy raises:
        :func:`swarm_marl.jax.jax_env` draws a numpy start first, so that a setting that
        cannot be met fails at construction).

        The first :attr:`start_candidates` draws are made at once and the first connected one
        is kept (the same distribution as drawing them one after another); a ``while_loop``
        draws on only for the rare swarm with none connected among them. A loop alone would
        run, under ``vmap``, as many rounds as the unluckiest swarm of the batch needs.
        """
        p = self.params
        k_draw, k_sep, key = jax.random.split(key, 3)
        s = p.spread
        if self.n == 1 or not (p.connected_start or p.separated_start):
            return self.uniform_box(k_draw)
        if not p.connected_start:
            return self.separate(k_sep, self.uniform_box(k_draw)[None])[0]
        c = min(self.start_candidates, p.max_init_tries + 1)
        cand = jax.random.uniform(k_draw, (c, self.n, self.d), minval=-s, maxval=s)
        cand = self.separate(k_sep, cand)
        ok = jax.vmap(self.is_connected)(cand)
        first = jnp.argmax(ok)  # the first connected one (0 when none is)
        pos = jnp.where(ok.any(), cand[first], cand[-1])

        def cond(st):
            return (~st[2]) & (st[3] < p.max_init_tries + 1)

        def body(st):
            k, k1, k2 = jax.random.split(st[0], 3)
            pos = self.separate(k2, self.uniform_box(k1)[None])[0]
            return k, pos, self.is_connected(pos), st[3] + 1

        return jax.lax.while_loop(cond, body, (key, pos, ok.any(), c))[1]

    @property
    def start_candidates(self) -> int:
        """Starts drawn at once by :meth:`connected_box`: enough that all of them are
        disconnected with probability below 1e-3, at the connected fraction of 200 numpy
        starts (at most 8; 1 without ``connected_start``)."""
        cached = getattr(self, "_start_candidates", None)
        if cached is not None:
            return cached
        p = self.params
        c = 1
        if p.connected_start and self.n > 1:
            rng = np.random.default_rng(0)
            pos = rng.uniform(-p.spread, p.spread, (200, self.n, self.d))
            adj = proximity_adjacency(pairwise_distances(pos), p.visibility_radius)
            frac = float(np.mean(connected_components(adj)[0] == 1))
            c = 8 if frac < 0.6 else max(1, math.ceil(math.log(1e-3) / math.log(1.0 - frac)))
            c = min(c, 8) if frac < 1.0 else 1
        self._start_candidates = c
        return c

    def sample_positions(self, key) -> jnp.ndarray:
        """Starting positions when none are given ``(N, d)``."""
        return self.connected_box(key)

    def initial_extras(self, key, pos: jnp.ndarray) -> dict:
        """Scenario state at reset (numpy :meth:`~swarm_marl.scenarios.Scenario.initial_extras`)."""
        return {}

    def initial_state(self, key, options: Mapping[str, Any]) -> SwarmState:
        """The starting state; ``options`` holds validated ``initial_positions`` ``(N, d)``
        and, with the unicycle, ``initial_headings`` ``(N,)`` (already wrapped)."""
        k_pos, k_extra, k_head = jax.random.split(key, 3)
        given = options.get("initial_positions")
        pos = self.sample_positions(k_pos) if given is None else jnp.asarray(given, jnp.float32)
        extras = dict(self.initial_extras(k_extra, pos))
        extras.update(self.faults.initial_extras())
        extras[SUCCESS_STREAK_KEY] = jnp.int32(0)
        extras[SUCCESS_VIOLATED_KEY] = jnp.bool_(False)
        if self.unicycle:
            theta = options.get("initial_headings")
            extras[HEADING_KEY] = (jax.random.uniform(k_head, (self.n,), minval=-math.pi,
                                                      maxval=math.pi)
                                   if theta is None else jnp.asarray(theta, jnp.float32))
        return SwarmState(pos, jnp.zeros((self.n, self.d)), jnp.ones(self.n, bool),
                          jnp.int32(0), extras)

    def reset(self, key, options: Mapping[str, Any] | None = None):
        """``(state, obs (N, D))`` of a new episode."""
        k_state, k_obs = jax.random.split(key)
        state = self.initial_state(k_state, dict(options or {}))
        return state, self.observe(state, self.perceive(state), k_obs)

    # -- step hooks -----------------------------------------------------------------------
    def split_actions(self, actions):
        d = self.d
        if actions.shape[-1] == d:
            return actions, None
        return actions[..., :d], actions[..., d:]

    def command(self, state: SwarmState, motion):
        """``(vel, turn rate or None, saturated)`` (numpy :meth:`Scenario.command`)."""
        p = self.params
        if not self.unicycle:
            vel, sat = saturate(motion, p.saturation, p.max_speed)
            return vel, None, sat
        v, omega, sat = unicycle_commands(motion, p.saturation, p.max_speed, p.max_turn_rate,
                                          p.reverse)
        return chord_velocity(state.extras[HEADING_KEY], v, omega, p.dt), omega, sat

    def advance(self, state: SwarmState, vel) -> SwarmState:
        """x' = x + dt·u (the unicycle's chord velocity makes it its exact arc end point)."""
        return state.replace(pos=integrate(state.pos, vel, self.params.dt), vel=vel, t=state.t + 1)

    def advance_heading(self, state: SwarmState, new: SwarmState, turn_rate) -> SwarmState:
        theta = state.extras[HEADING_KEY]
        turned = wrap_heading(theta + self.params.dt * jnp.where(state.alive, turn_rate, 0.0))
        return new.replace(extras={**new.extras, HEADING_KEY: turned})

    def apply_extra_actions(self, state: SwarmState, extra) -> SwarmState:
        return state

    def perceive(self, state: SwarmState) -> Graph:
        p = self.params
        return perceive(state.pos, state.alive, p.visibility_radius, p.max_neighbors,
                        p.collision_distance, self.faults.visibility(state.pos, state.extras))

    def observe_extra(self, state: SwarmState, graph: Graph) -> dict:
        return {}

    def observe(self, state: SwarmState, graph: Graph, key) -> jnp.ndarray:
        """The flat float32 observation ``(N, D)`` in the numpy layout's order."""
        p = self.params
        rel = gather_relative(jnp.concatenate([state.pos, state.vel], axis=-1), graph.nb_idx,
                              graph.nb_mask)
        d = self.d
        noise = self.sensing_draws(key)
        fields = {
            "velocity": state.vel,
            "neighbor_count": graph.degree[:, None].astype(jnp.float32),
            "neighbor_rel_pos": self.faults.sensing(rel[..., :d], graph.nb_mask, noise),
            "neighbor_rel_vel": rel[..., d:],
            "neighbor_mask": graph.nb_mask.astype(jnp.float32),
        }
        fields.update(self.observe_extra(state, graph))
        if self.unicycle:
            h = heading_vectors(state.extras[HEADING_KEY])
            if not p.body_frame:
                fields["heading"] = h
            else:
                fields["heading"] = jnp.broadcast_to(jnp.array([1.0, 0.0]), (self.n, 2))
                for f in self.layout.fields:
                    if f.name not in self.np.vector_fields:
                        continue
                    v = fields[f.name].reshape((self.n,) + f.shape)
                    axes = h.reshape((self.n,) + (1,) * (v.ndim - 2) + (2,))
                    fields[f.name] = jnp.clip(to_body_frame(v, axes), f.low, f.high)
        return jnp.concatenate([jnp.asarray(fields[f.name], jnp.float32).reshape(self.n, f.size)
                                for f in self.layout.fields], axis=-1)

    def reward_terms(self, state: SwarmState, graph: Graph, vel) -> dict:
        """The common terms: cohesion, collision, connectivity, effort ``(N,)``."""
        p = self.params
        nd, nm = graph.nb_dist, graph.nb_mask
        return {
            "cohesion": JR.cohesion_term(nd, nm, p.interaction, self.cohesion_scale),
            "collision": JR.collision_term(nd, nm, p.collision_distance),
            "connectivity": JR.isolation_term(nm) + JR.components_term(
                graph.components, state.alive.sum(), self.n),
            "effort": JR.effort_term(vel, p.max_speed),
        }

    def terminations(self, state: SwarmState, graph: Graph):
        return jnp.zeros(self.n, bool)

    # -- safety cost and success (docs/theory.md §7.7) -----------------------------------
    def cost_terms(self, state: SwarmState, graph: Graph) -> dict:
        """The safety-cost components ``{name: (N,)}`` in {0, 1} on the true state (numpy
        :meth:`Scenario.cost_terms`); the base: ``proximity``, another alive robot closer
        than ``collision_distance``."""
        n = self.n
        pair = state.alive[:, None] & state.alive[None, :] & ~jnp.eye(n, dtype=bool)
        near = (pair & (graph.dist < self.params.collision_distance)).any(axis=-1)
        return {"proximity": near.astype(jnp.float32)}

    def task_done(self, state: SwarmState, graph: Graph):
        """Whether the state meets the scenario's task criterion now (a bool scalar)."""
        raise NotImplementedError(f"{type(self).__name__} defines no success criterion")

    def track_success(self, state: SwarmState, graph: Graph, cost_terms) -> SwarmState:
        """``state`` with the success counters updated after a step (numpy
        :meth:`Scenario.track_success`)."""
        ex = state.extras
        cost_free = jnp.bool_(True)
        violated = ex[SUCCESS_VIOLATED_KEY]
        for name, value in cost_terms.items():
            hit = (value > 0).any()
            cost_free = cost_free & ~hit
            if name in self.np.EPISODE_CONSTRAINTS:
                violated = violated | hit
        ok = cost_free & self.task_done(state, graph)
        streak = jnp.where(ok, ex[SUCCESS_STREAK_KEY] + 1, 0).astype(jnp.int32)
        return state.replace(extras={**ex, SUCCESS_STREAK_KEY: streak,
                                     SUCCESS_VIOLATED_KEY: violated})

    def success(self, state: SwarmState):
        """The criterion held, at zero cost, over the last ``success_window`` steps, and no
        episode constraint was violated (a bool scalar)."""
        ex = state.extras
        return (ex[SUCCESS_STREAK_KEY] >= self.params.success_window) & ~ex[SUCCESS_VIOLATED_KEY]

    def extra_metrics(self, state: SwarmState, graph: Graph) -> dict:
        return {}

    def metrics(self, state: SwarmState, graph: Graph) -> dict:
        """Swarm metrics ``{name: scalar}`` (numpy :meth:`Scenario.metrics`)."""
        out = JR.cohesion_metrics(state.pos, state.alive)
        out["min_distance"] = graph.min_distance
        out["collisions"] = graph.collisions
        out["components"] = graph.components
        if self.params.compute_lambda2:
            out["lambda2"] = algebraic_connectivity(graph.adj, graph.components, state.alive)
        out["alive"] = state.alive.sum()
        out.update(self.extra_metrics(state, graph))
        return out

    def step_draws(self, key):
        """``(dynamics draws, observation key)`` of one step: the fault layer's draws
        (:func:`~swarm_marl.jax.core.faults.draw_step_noise`) and the key from which
        :meth:`observe` draws the sensing noise."""
        k_dyn, k_obs = jax.random.split(key)
        return draw_step_noise(self.faults.model, k_dyn, self.n, self.d), k_obs

    def sensing_draws(self, key):
        """The sensing-noise draws :meth:`observe` makes from ``key``."""
        return draw_sensing_noise(self.faults.model, key, self.n, self.params.max_neighbors,
                                  self.d)

    def step(self, state: SwarmState, actions, key) -> StepOut:
        """One step of one swarm: a pure function of ``(state, actions (N, A), key)``
        (numpy :meth:`Scenario.step`)."""
        noise, k_obs = self.step_draws(key)
        motion, extra = self.split_actions(actions)
        vel, turn_rate, saturated = self.command(state, motion)
        alive, extras, vel = self.faults.before_dynamics(state.pos, vel, state.alive, state.t,
                                                         state.extras, noise)
        state = state.replace(alive=alive, extras=extras)
        saturated = saturated & alive
        new = self.advance(state, vel)
        if turn_rate is not None:
            new = self.advance_heading(state, new, turn_rate)
        if extra is not None:
            new = self.apply_extra_actions(new, extra)
        new = new.replace(extras=self.faults.after_dynamics(state.extras, new.extras, vel))
        graph = self.perceive(new)
        terms = self.reward_terms(new, graph, vel)
        cost_terms = self.cost_terms(new, graph)
        new = self.track_success(new, graph, cost_terms)
        cost = sum(cost_terms.values()) if cost_terms else jnp.zeros(self.n)
        metrics = self.metrics(new, graph)
        metrics["saturation_fraction"] = saturated.sum() / jnp.maximum(new.alive.sum(), 1)
        return StepOut(new, self.observe(new, graph, k_obs), self.np.weighted_reward(terms), terms,
                       self.terminations(new, graph), metrics, saturated, graph, cost,
                       cost_terms, self.success(new))
