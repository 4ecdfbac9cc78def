"""Reward terms and swarm metrics of one swarm (:mod:`swarm_marl.core.rewards`,
:mod:`swarm_marl.core.metrics`, :mod:`swarm_marl.core.interactions`; the pair potential J of
assumption A2, thesis Sec. 3.1)."""

from __future__ import annotations

import jax.numpy as jnp

from swarm_marl.core.interactions import Interaction
from swarm_marl.core.rewards import COHESION_CLIP
from swarm_marl.jax.core.geometry import barycenter

__all__ = ["cohesion_metrics", "cohesion_term", "collision_term", "components_term",
           "effort_term", "isolation_term", "potential"]


def potential(interaction: Interaction, rho: jnp.ndarray) -> jnp.ndarray:
    """Pair potential ``J(ρ)`` of the law (minimum at δ)."""
    a, b, c = interaction.a, interaction.b, interaction.c
    if interaction.family == "exponential":
        return 0.5 * a * rho * rho + 0.5 * b * c * jnp.exp(-(rho * rho) / c)
    r = jnp.maximum(rho, interaction.min_distance)
    return 0.5 * a * r * r - b * jnp.log(r)


def cohesion_term(nb_dist, nb_mask, interaction: Interaction, scale: tuple[float, float]):
    """``-mean_j min([J(ρ_ij) - J(δ)] / [J(r) - J(δ)], 2)`` over the visible slots; ``scale``
    is :func:`swarm_marl.core.rewards.cohesion_scale`."""
    j_d, nrm = scale
    excess = jnp.minimum((potential(interaction, nb_dist) - j_d) * (1.0 / nrm), COHESION_CLIP)
    excess = jnp.where(nb_mask, excess, 0.0)
    return -excess.sum(axis=-1) / jnp.maximum(nb_mask.sum(axis=-1), 1)


def collision_term(nb_dist, nb_mask, collision_distance: float):
    """Minus the number of visible neighbours closer than ``collision_distance``."""
    return -(nb_mask & (nb_dist < collision_distance)).sum(axis=-1).astype(jnp.float32)


def isolation_term(nb_mask):
    """-1 for a robot that sees nobody, else 0."""
    return -(~nb_mask.any(axis=-1)).astype(jnp.float32)


def components_term(components, n_alive, n: int):
    """``-(C - 1)/(n_alive - 1)`` shared by the team ``(N,)``."""
    frac = (components - 1) / jnp.maximum(n_alive - 1, 1)
    return jnp.full((n,), -jnp.maximum(frac, 0.0), jnp.float32)


def effort_term(vel, max_speed: float):
    """``-||v||²/k²``."""
    w = vel / max_speed
    return -jnp.sum(w * w, axis=-1)


def cohesion_metrics(pos, alive):
    """``radius_max`` and ``radius_rms`` of the alive robots around their barycenter."""
    e = pos - barycenter(pos, alive)[None, :]
    r2 = jnp.sum(e * e, axis=-1) * alive
    cnt = jnp.maximum(alive.sum(), 1)
    return {"radius_max": jnp.sqrt(r2.max()), "radius_rms": jnp.sqrt(r2.sum() / cnt)}
