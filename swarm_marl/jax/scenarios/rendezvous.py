"""``rendezvous`` in JAX: average consensus over a directed, weighted communication graph
(thesis Ch. 5; docs/theory.md §5, §10.8-10, §11.6; :mod:`swarm_marl.scenarios.rendezvous`,
whose docstring holds the spec).

The message channel keeps the numpy engine's layout in the state: ``outbox`` ``(N, S)`` (this
round's broadcasts), ``delivered`` ``(N, N)`` (the weights of the links that delivered), and
with ``message_delay`` D > 0 the ring ``message_ring`` ``(D + 1, N, S)`` / ``sent_ring``
``(D + 1, N)`` of the last D + 1 broadcasts. Packet losses come from the counter-based
uniforms of the swarm's ``link_seed`` (:func:`swarm_marl.jax.core.comm.link_uniforms`), the
numpy engine's own.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from swarm_marl.core.comm import NEAR_FIELD_DISTANCE
from swarm_marl.jax.core import comm as C
from swarm_marl.jax.core import rewards as JR
from swarm_marl.jax.core.geometry import norm
from swarm_marl.jax.scenarios.base import JaxScenario, SwarmState, register
from swarm_marl.scenarios.rendezvous import ROUND_CAP, Rendezvous

__all__ = ["JaxRendezvous"]


@register(Rendezvous)
class JaxRendezvous(JaxScenario):
    """Rendezvous by consensus over a directed communication graph."""

    def __init__(self, scenario) -> None:
        super().__init__(scenario)
        p = self.params
        self.fixed_adjacency = (None if p.adjacency is None
                                else jnp.asarray(p.adjacency, jnp.float32))

    # -- numpy interop: the uint64 seed as two uint32 ---------------------------------------
    def extras_from_numpy(self, extras) -> dict:
        extras = dict(extras)
        seed = extras.pop("link_seed", None)
        out = super().extras_from_numpy(extras)
        if seed is not None:
            out["link_seed"] = jnp.asarray(C.seed_from_u64(seed))
        return out

    def extras_to_numpy(self, extras) -> dict:
        extras = dict(extras)
        seed = extras.pop("link_seed", None)
        out = super().extras_to_numpy(extras)
        if seed is not None:
            out["link_seed"] = np.asarray(C.seed_to_u64(seed))
        return out

    # -- communication graph ---------------------------------------------------------------
    def draw_links(self, key) -> dict:
        """Ranges, link weights and shadowing (numpy ``_draw_links``)."""
        p = self.params
        n = self.n
        k_r, k_w, k_s = jax.random.split(key, 3)
        if p.transmission_ranges is not None:
            ranges = jnp.asarray(p.transmission_ranges, jnp.float32)
        else:
            ranges = jax.random.uniform(k_r, (n,), minval=p.transmission_range[0],
                                        maxval=p.transmission_range[1])
        weights = jax.random.uniform(k_w, (n, n), minval=p.weight_range[0],
                                     maxval=p.weight_range[1])
        weights = jnp.where(jnp.eye(n, dtype=bool), 0.0, weights)
        if p.link_model == "path_loss" and p.shadowing_std_db > 0:
            shadowing = p.shadowing_std_db * jax.random.normal(k_s, (n, n))
        else:
            shadowing = jnp.zeros((n, n))
        return {"ranges": ranges, "link_weights": weights, "shadowing": shadowing}

    def comm_adjacency(self, pos, links) -> jnp.ndarray:
        """Nominal weighted adjacency ``(N, N)`` (theory §11.6)."""
        p = self.params
        if self.fixed_adjacency is not None:
            return self.fixed_adjacency
        if p.link_model == "range":
            return C.range_adjacency(pos, links["ranges"], links["link_weights"])
        return C.path_loss_adjacency(pos, links["ranges"], links["link_weights"],
                                     links["shadowing"], p.path_loss_exponent, NEAR_FIELD_DISTANCE)

    def deliver(self, extras, sent, alive, t):
        """Weights of the links that deliver at round ``t`` (numpy ``_deliver``)."""
        p = self.params
        delivered = extras["adjacency"] * (alive[:, None] & sent[None, :])
        if p.packet_loss > 0:
            u = C.link_uniforms(extras["link_seed"], t, self.n)
            delivered = jnp.where(u >= p.packet_loss, delivered, 0.0)
        return delivered

    # -- hooks ----------------------------------------------------------------------------
    def initial_state(self, key, options) -> SwarmState:
        """Base start plus the communication draws, redrawn until strongly connected (up to
        ``max_init_tries`` times; the positions too unless given). Where numpy raises (a given
        start whose deterministic digraph is not strongly connected, or no such digraph
        within the tries) nothing can raise inside ``jit``: the last draw is kept, and its
        ``strongly_connected`` extra (the ``strongly_connected`` metric) says so."""
        p = self.params
        n = self.n
        k_base, k_links, k_loop, k_vals, k_seed = jax.random.split(key, 5)
        state = super().initial_state(k_base, options)
        given = options.get("initial_positions") is not None
        links = self.draw_links(k_links)
        pos = state.pos
        if p.require_strongly_connected and self.fixed_adjacency is None:
            def cond(s):
                return ~C.strongly_connected(self.comm_adjacency(s[1], s[2])) & (
                    s[3] < p.max_init_tries)

            def body(s):
                k, k1, k2 = jax.random.split(s[0], 3)
                pos = s[1] if given else self.sample_positions(k1)
                return k, pos, self.draw_links(k2), s[3] + 1

            _, pos, links, _ = jax.lax.while_loop(cond, body, (k_loop, pos, links, 0))
        adj = self.comm_adjacency(pos, links)
        m = p.value_dim
        if p.target == "positions":
            values = pos
        elif p.measurements is not None:
            values = jnp.asarray(p.measurements, jnp.float32)
        else:
            values = jax.random.uniform(k_vals, (n, m), minval=p.measurement_range[0],
                                        maxval=p.measurement_range[1])
        extras = {**state.extras, **links, "initial_values": values,
                  "target": values.mean(axis=0), "adjacency": adj,
                  "strongly_connected": C.strongly_connected(adj),
                  "delivered": jnp.zeros((n, n)), "outbox": jnp.zeros((n, p.message_size)),
                  "link_seed": jax.random.bits(k_seed, (2,), jnp.uint32) & jnp.array(
                      [0x7FFFFFFF, 0xFFFFFFFF], jnp.uint32)}
        if p.target == "measurement":
            extras["estimate"] = values
        if p.message_delay > 0:
            ring = p.message_delay + 1
            extras["message_ring"] = jnp.zeros((ring, n, p.message_size))
            extras["sent_ring"] = jnp.zeros((ring, n), bool)
        return state.replace(pos=pos, extras=extras)

    def advance(self, state: SwarmState, vel) -> SwarmState:
        p = self.params
        new = super().advance(state, vel)
        extras = dict(state.extras)
        if p.comm_topology == "position":
            adj = self.comm_adjacency(new.pos, extras)
            extras["adjacency"] = adj
            extras["strongly_connected"] = C.strongly_connected(adj)
        extras["outbox"] = jnp.zeros_like(extras["outbox"])
        if p.message_delay == 0:
            extras["delivered"] = jnp.zeros_like(extras["delivered"])
            return new.replace(extras=extras)
        ring = p.message_delay + 1
        sent = extras["sent_ring"][new.t % ring]
        extras["delivered"] = self.deliver(extras, sent, new.alive, new.t)
        slot = (new.t - 1) % ring
        extras["message_ring"] = extras["message_ring"].at[slot].set(0.0)
        extras["sent_ring"] = extras["sent_ring"].at[slot].set(False)
        return new.replace(extras=extras)

    def apply_extra_actions(self, state: SwarmState, extra) -> SwarmState:
        p = self.params
        extras = dict(state.extras)
        if p.target == "measurement":
            m = p.measurement_dim
            extras["estimate"] = jnp.clip(extra[:, :m], *p.measurement_range)
            extra = extra[:, m:]
        extras["outbox"] = jnp.clip(extra, -p.message_bound, p.message_bound)
        if p.message_delay > 0:
            slot = (state.t - 1) % (p.message_delay + 1)
            extras["message_ring"] = extras["message_ring"].at[slot].set(extras["outbox"])
            extras["sent_ring"] = extras["sent_ring"].at[slot].set(state.alive)
            return state.replace(extras=extras)
        extras["delivered"] = self.deliver(extras, state.alive, state.alive, state.t)
        return state.replace(extras=extras)

    def observe_extra(self, state: SwarmState, graph) -> dict:
        p = self.params
        n = self.n
        k = p.max_in_neighbors
        dl = state.extras["delivered"]
        if k == 0:
            order = jnp.zeros((n, 0), jnp.int32)
        else:
            order = jax.lax.top_k(jnp.where(dl > 0, dl, -jnp.inf), k)[1]
        weights = jnp.take_along_axis(dl, order, axis=-1)
        mask = weights > 0
        if p.message_delay == 0:
            outbox = state.extras["outbox"]
        else:
            outbox = state.extras["message_ring"][state.t % (p.message_delay + 1)]
        msgs = jnp.where(mask[..., None], outbox[order], 0.0)
        vlo, vhi = p.value_bounds
        pb = p.position_bound
        return {
            "position": jnp.clip(state.pos, -pb, pb),
            "robot_id": jnp.eye(n),
            "own_value": jnp.clip(state.extras["initial_values"], vlo, vhi),
            "round": jnp.full((n, 1), jnp.minimum(state.t, ROUND_CAP).astype(jnp.float32)),
            "messages": msgs,
            "message_weights": jnp.where(mask, weights, 0.0),
            "message_mask": mask.astype(jnp.float32),
        }

    def errors(self, state: SwarmState):
        """``||p_i - x̄⁰||`` and ``||p_i - mean_j p_j||`` ``(N,)`` (numpy ``_errors``)."""
        val = state.pos if self.params.target == "positions" else state.extras["estimate"]
        alive = state.alive
        mean = (val * alive[:, None]).sum(axis=0) / jnp.maximum(alive.sum(), 1)
        return norm(val - state.extras["target"][None]), norm(val - mean[None])

    def reward_terms(self, state: SwarmState, graph, vel) -> dict:
        p = self.params
        err, dis = self.errors(state)
        scale = p.value_scale
        return {
            "distance_to_target": -err / scale,
            "disagreement": -dis / scale,
            "effort": JR.effort_term(vel, p.max_speed),
            "collision": JR.collision_term(graph.nb_dist, graph.nb_mask, p.collision_distance),
        }

    def cost_terms(self, state: SwarmState, graph) -> dict:
        """``arena``: 1 while the robot is outside ``[-A, A]^d`` (meeting at one point is the
        task, so closeness is no violation)."""
        out = state.alive & (jnp.abs(state.pos) > self.params.arena_half_width).any(axis=-1)
        return {"arena": out.astype(jnp.float32)}

    def task_done(self, state: SwarmState, graph):
        err, dis = self.errors(state)
        alive = state.alive
        tol = self.params.consensus_tolerance * self.params.value_scale
        return ~(alive & ((err > tol) | (dis > tol))).any() & alive.any()

    def extra_metrics(self, state: SwarmState, graph) -> dict:
        err, dis = self.errors(state)
        alive = state.alive
        ex = state.extras
        links = ex["adjacency"] * (alive[:, None] & alive[None, :]) > 0
        return {
            "consensus_error": jnp.max(jnp.where(alive, err, 0.0), initial=0.0),
            "disagreement": jnp.max(jnp.where(alive, dis, 0.0), initial=0.0),
            "strongly_connected": ex["strongly_connected"].astype(jnp.int32),
            "comm_links": links.sum(),
            "delivered_links": (ex["delivered"] > 0).sum(),
        }
