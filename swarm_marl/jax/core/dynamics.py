"""The unicycle of docs/theory.md §11.8 (exact zero-order-hold arcs), as
:mod:`swarm_marl.core.dynamics`."""

from __future__ import annotations

import math

import jax.numpy as jnp

from swarm_marl.jax.core.geometry import saturate

__all__ = ["chord_velocity", "heading_vectors", "to_body_frame", "unicycle_commands",
           "wrap_angle", "wrap_heading"]


def wrap_angle(a: jnp.ndarray) -> jnp.ndarray:
    """Angles wrapped into ``[-π, π)``."""
    return jnp.mod(a + math.pi, 2.0 * math.pi) - math.pi


def wrap_heading(theta: jnp.ndarray) -> jnp.ndarray:
    """Headings wrapped into ``[-π, π)``; those already inside are kept exactly."""
    inside = (theta >= -math.pi) & (theta < math.pi)
    return jnp.where(inside, theta, wrap_angle(theta))


def heading_vectors(theta: jnp.ndarray) -> jnp.ndarray:
    """``(cos θ, sin θ)`` ``(..., 2)``."""
    return jnp.stack([jnp.cos(theta), jnp.sin(theta)], axis=-1)


def to_body_frame(vec: jnp.ndarray, heading: jnp.ndarray) -> jnp.ndarray:
    """``R(θ)ᵀ y`` for planar vectors ``(..., 2)`` and unit headings broadcasting against them."""
    c, s = heading[..., 0], heading[..., 1]
    x, y = vec[..., 0], vec[..., 1]
    return jnp.stack([c * x + s * y, c * y - s * x], axis=-1)


def unicycle_commands(actions: jnp.ndarray, model: str, max_speed: float, max_turn_rate: float,
                      reverse: bool):
    """``(v, ω, active)`` of normalised actions ``(a_v, a_ω)``: the actuator model acts on the
    2-vector, a backward command is clipped to 0 first when ``reverse`` is False."""
    a = actions
    if not reverse:
        a = jnp.concatenate([jnp.maximum(a[..., :1], 0.0), a[..., 1:]], axis=-1)
    sat, active = saturate(a, model, 1.0)
    return max_speed * sat[..., 0], max_turn_rate * sat[..., 1], active


def chord_velocity(theta: jnp.ndarray, v: jnp.ndarray, omega: jnp.ndarray, dt: float) -> jnp.ndarray:
    """Mean velocity over the period of a unicycle holding ``(v, ω)``:
    ``v·sinc(ω·dt/2)·(cos, sin)(θ + ω·dt/2)`` (docs/theory.md §11.8)."""
    half = 0.5 * dt * omega
    return (v * jnp.sinc(half / math.pi))[..., None] * heading_vectors(theta + half)
