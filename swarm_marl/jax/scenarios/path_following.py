"""``path_following`` in JAX: swarm path following with a virtual-target guidance velocity
(thesis Secs. 3.4, 6.5; :mod:`swarm_marl.scenarios.path_following`, whose docstring holds the
spec)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from swarm_marl.jax.core import obstacles as O
from swarm_marl.jax.core.geometry import barycenter
from swarm_marl.jax.core.paths import frenet_errors, guidance_step, path_frame, project
from swarm_marl.jax.scenarios.base import JaxScenario, SwarmState, register
from swarm_marl.scenarios.path_following import PathFollowing

__all__ = ["JaxPathFollowing"]


@register(PathFollowing)
class JaxPathFollowing(JaxScenario):
    """Swarm path following."""

    def __init__(self, scenario) -> None:
        super().__init__(scenario)
        p = self.params
        self.path = p.path
        self.gains = p.gains
        self.start = np.asarray(p.start_center, np.float32)
        self.layout_obstacle = None
        if p.path_obstacle is not None:
            empty = jnp.zeros((0, 2))
            self.layout_obstacle = {
                "disc_centers": jnp.asarray(p.obstacle_center, jnp.float32)[None],
                "disc_radii": jnp.asarray([p.path_obstacle.radius], jnp.float32),
                "box_lows": empty, "box_highs": empty, "wall_starts": empty, "wall_ends": empty,
                "wall_half_widths": jnp.zeros((0,))}
        path_frame(self.path, jnp.zeros(()))  # refuses a path kind without a port, now

    def sensed(self, state: SwarmState):
        return O.sense_closest(self.layout_obstacle, state.pos, self.params.obstacle_range)

    def path_errors(self, state: SwarmState):
        """``(s1, y1, ψ̃)`` of the barycenter of the alive robots."""
        xb = barycenter(state.pos, state.alive)
        return frenet_errors(self.path, state.extras["path_s"], xb, state.extras["path_psi_hat"])

    # -- hooks ----------------------------------------------------------------------------
    def sample_positions(self, key):
        return self.connected_box(key) + self.start

    def initial_extras(self, key, pos) -> dict:
        s0 = project(self.path, barycenter(pos, jnp.ones(self.n, bool)))
        return {"path_s": s0, "path_psi_hat": path_frame(self.path, s0)[1]}

    def advance(self, state: SwarmState, vel) -> SwarmState:
        xb = barycenter(state.pos, state.alive)
        s_next, psi_next = guidance_step(self.path, self.gains, state.extras["path_s"],
                                         state.extras["path_psi_hat"], xb, self.params.dt)
        new = super().advance(state, vel)
        return new.replace(extras={**state.extras, "path_s": s_next, "path_psi_hat": psi_next})

    def observe_extra(self, state: SwarmState, graph) -> dict:
        p = self.params
        n = self.n
        s1, y1, _ = self.path_errors(state)
        E, U = p.path_error_clip, p.guidance_speed
        psi = state.extras["path_psi_hat"]
        ug = jnp.clip(U * jnp.stack([jnp.cos(psi), jnp.sin(psi)]), -U, U)
        out = {"guidance_velocity": jnp.broadcast_to(ug, (n, 2)),
               "path_error": jnp.broadcast_to(jnp.clip(jnp.stack([s1, y1]), -E, E), (n, 2))}
        if self.layout_obstacle is not None:
            rel, sensed, _ = self.sensed(state)
            out["obstacle_rel_pos"] = rel
            out["obstacle_mask"] = sensed[:, None].astype(jnp.float32)
        return out

    def reward_terms(self, state: SwarmState, graph, vel) -> dict:
        p = self.params
        terms = super().reward_terms(state, graph, vel)
        s1, y1, _ = self.path_errors(state)
        E = p.path_error_clip
        terms["cross_track"] = jnp.full((self.n,), -jnp.minimum(jnp.abs(y1) / E, 1.0))
        terms["along_track"] = jnp.full((self.n,), -jnp.minimum(jnp.abs(s1) / E, 1.0))
        if self.layout_obstacle is not None:
            terms["clearance"] = O.clearance_term(self.sensed(state)[2], p.safety_margin,
                                                  p.contact_penalty)
        return terms

    def cost_terms(self, state: SwarmState, graph) -> dict:
        terms = super().cost_terms(state, graph)
        if self.layout_obstacle is not None:
            sd = self.sensed(state)[2]
            terms["contact"] = (state.alive & (sd <= 0.0)).astype(jnp.float32)
        return terms

    def task_done(self, state: SwarmState, graph):
        s1, y1, _ = self.path_errors(state)
        tol = self.params.track_tolerance
        return (graph.components == 1) & (jnp.abs(y1) <= tol) & (jnp.abs(s1) <= tol)

    def extra_metrics(self, state: SwarmState, graph) -> dict:
        s1, y1, psit = self.path_errors(state)
        out = {"cross_track_error": jnp.abs(y1), "along_track_error": jnp.abs(s1),
               "course_error": jnp.abs(psit), "path_abscissa": state.extras["path_s"]}
        if self.layout_obstacle is not None:
            sd = self.sensed(state)[2]
            alive = state.alive
            out["min_clearance"] = jnp.min(jnp.where(alive, sd, jnp.inf))
            out["contacts"] = jnp.sum(alive & (sd <= 0))
        return out
