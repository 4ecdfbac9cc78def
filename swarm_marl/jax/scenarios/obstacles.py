"""``obstacles`` in JAX: migration to a goal through an obstacle field (thesis Secs. 4.1.4,
4.2; :mod:`swarm_marl.scenarios.obstacles`, whose docstring holds the spec)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from swarm_marl.jax.core import obstacles as O
from swarm_marl.jax.core.geometry import barycenter, norm
from swarm_marl.jax.scenarios.base import JaxScenario, SwarmState, register
from swarm_marl.scenarios.obstacles import OBSTACLE_EXTRAS, Obstacles

__all__ = ["JaxObstacles"]


@register(Obstacles)
class JaxObstacles(JaxScenario):
    """Aggregation and migration to a goal through obstacles."""

    def __init__(self, scenario) -> None:
        super().__init__(scenario)
        p = self.params
        self.goal = np.asarray(p.goal, np.float32)
        self.start = np.asarray(p.start_center, np.float32)
        self.fixed = None
        if p.obstacles is not None:
            self.fixed = {f: jnp.asarray(getattr(p.obstacles, f), jnp.float32)
                          for f in OBSTACLE_EXTRAS}

    # -- obstacles ------------------------------------------------------------------------
    def layout_of(self, state: SwarmState) -> dict:
        """The swarm's obstacle layout (its extras, under the ObstacleSet field names)."""
        return {f: state.extras[k] for f, k in OBSTACLE_EXTRAS.items()}

    def sensed(self, state: SwarmState):
        """``(rel (N, K_o, d) or (N, d), mask (N, K_o), sd (N,))`` (numpy ``_sensed``)."""
        p = self.params
        lay = self.layout_of(state)
        if p.max_obstacle_points == 1:
            rel, sensed, sd = O.sense_closest(lay, state.pos, p.obstacle_range)
            return rel, sensed[:, None], sd
        return O.sense_points(lay, state.pos, p.obstacle_range, p.max_obstacle_points)

    def goal_offsets(self, pos):
        rel = self.goal - pos
        return rel, norm(rel)

    # -- hooks ----------------------------------------------------------------------------
    def sample_positions(self, key):
        p = self.params
        k0, key = jax.random.split(key)
        pos = self.connected_box(k0) + self.start
        if self.fixed is None or p.obstacles.count == 0:
            return pos

        def inside(x):
            return jnp.any(O.sense_closest(self.fixed, x, p.obstacle_range)[2] <= 0)

        def cond(s):
            return inside(s[1]) & (s[2] < p.max_init_tries)

        def body(s):
            k, sub = jax.random.split(s[0])
            return k, self.connected_box(sub) + self.start, s[2] + 1

        return jax.lax.while_loop(cond, body, (key, pos, 0))[1]

    def initial_extras(self, key, pos) -> dict:
        p = self.params
        k_field, k_cluster = jax.random.split(key)
        if self.fixed is None:
            gap = max(p.safety_margin, p.collision_distance)
            clustered = p.obstacle_layout == "clustered"
            layout = O.random_field(
                k_field, dim=p.dim, n_discs=0 if clustered else p.n_discs, n_walls=p.n_walls,
                start_center=p.start_center, start_half=p.spread, goal=p.goal,
                goal_radius=p.goal_radius, field_half_width=p.field_half_width,
                disc_radius_range=p.disc_radius_range, wall_length_range=p.wall_length_range,
                wall_half_width=p.wall_half_width, gap=gap, max_tries=p.max_init_tries)
            if clustered:
                discs = O.clustered_field(
                    k_cluster, dim=p.dim, n_discs=p.n_discs, start_center=p.start_center,
                    start_half=p.spread, goal=p.goal, goal_radius=p.goal_radius,
                    cluster_radius=p.cluster_radius, disc_radius_range=p.disc_radius_range,
                    gap=gap, max_tries=p.max_init_tries)
                layout["disc_centers"] = discs["disc_centers"]
                layout["disc_radii"] = discs["disc_radii"]
        else:
            layout = dict(self.fixed)
        extras = {OBSTACLE_EXTRAS[f]: v for f, v in layout.items()}
        xb = barycenter(pos, jnp.ones(self.n, bool))
        in_goal = norm(xb - self.goal) <= p.goal_radius
        extras["time_to_goal"] = jnp.where(in_goal, 0, -1).astype(jnp.int32)
        extras["goal_distance_prev"] = self.goal_offsets(pos)[1]
        return extras

    def advance(self, state: SwarmState, vel) -> SwarmState:
        new = super().advance(state, vel)
        p = self.params
        xb = barycenter(new.pos, new.alive)
        in_goal = norm(xb - self.goal) <= p.goal_radius
        ttg = state.extras["time_to_goal"]
        extras = {**state.extras,
                  "goal_distance_prev": self.goal_offsets(state.pos)[1],
                  "time_to_goal": jnp.where((ttg < 0) & in_goal, new.t, ttg).astype(jnp.int32)}
        return new.replace(extras=extras)

    def observe_extra(self, state: SwarmState, graph) -> dict:
        p = self.params
        rel, sensed, _ = self.sensed(state)
        g_rel, g_dist = self.goal_offsets(state.pos)
        safe = g_dist > 0
        direction = jnp.where(safe[:, None], g_rel / jnp.where(safe, g_dist, 1.0)[:, None], 0.0)
        return {
            "obstacle_rel_pos": rel,
            "obstacle_mask": sensed.astype(jnp.float32),
            "goal_direction": jnp.clip(direction, -1.0, 1.0),
            "goal_distance": jnp.minimum(g_dist, p.goal_distance_clip)[:, None],
        }

    def reward_terms(self, state: SwarmState, graph, vel) -> dict:
        p = self.params
        terms = super().reward_terms(state, graph, vel)
        terms["clearance"] = O.clearance_term(self.sensed(state)[2], p.safety_margin,
                                              p.contact_penalty)
        dist = self.goal_offsets(state.pos)[1]
        terms["progress"] = (state.extras["goal_distance_prev"] - dist) / (p.max_speed * p.dt)
        return terms

    def cost_terms(self, state: SwarmState, graph) -> dict:
        terms = super().cost_terms(state, graph)
        terms["contact"] = (state.alive & (self.sensed(state)[2] <= 0.0)).astype(jnp.float32)
        return terms

    def task_done(self, state: SwarmState, graph):
        dist = self.goal_offsets(state.pos)[1]
        alive = state.alive
        return ~(alive & (dist > self.params.goal_radius)).any() & alive.any()

    def extra_metrics(self, state: SwarmState, graph) -> dict:
        p = self.params
        sd = self.sensed(state)[2]
        alive = state.alive
        min_clear = jnp.minimum(jnp.min(jnp.where(alive, sd, jnp.inf)), p.goal_distance_clip)
        dist = self.goal_offsets(state.pos)[1]
        xb = barycenter(state.pos, alive)
        return {
            "min_clearance": min_clear,
            "contacts": jnp.sum(alive & (sd <= 0)),
            "goal_reached": jnp.sum(alive & (dist <= p.goal_radius)) / jnp.maximum(alive.sum(), 1),
            "goal_distance": norm(xb - self.goal),
            "time_to_goal": state.extras["time_to_goal"],
        }
