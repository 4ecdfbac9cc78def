"""Reward terms as pure functions of batched arrays.

Every term returns a per-robot value of shape ``(B, N)``, signed as a reward (penalties are
``<= 0``). Scenarios weight and sum them; the environments report each term separately.
Terms use what a robot perceives (its visible neighbour slots), so a policy is rewarded for
what it can observe.
"""

from __future__ import annotations

import numpy as np

from swarm_marl.core.interactions import Interaction

__all__ = [
    "cohesion_scale",
    "cohesion_term",
    "collision_term",
    "isolation_term",
    "components_term",
    "effort_term",
    "COHESION_CLIP",
]

#: per-pair cohesion penalties are clipped at this many units of ``J(r) - J(δ)`` so the
#: unbounded potential of the inverse-square law cannot dominate (collisions have their own term).
COHESION_CLIP = 2.0


def cohesion_scale(interaction: Interaction, radius: float) -> tuple[float, float]:
    """``(J(δ), J(r) - J(δ))``: the offset and normalisation of :func:`cohesion_term`."""
    d = interaction.delta
    j_d = float(interaction.potential(d))
    return j_d, max(float(interaction.potential(max(radius, d * 1.0001))) - j_d, 1e-12)


def cohesion_term(nb_dist: np.ndarray, nb_mask: np.ndarray, interaction: Interaction,
                  radius: float, scale: tuple[float, float] | None = None) -> np.ndarray:
    """Mean normalised pair-potential excess over the visible neighbours.

    ``-mean_j [J(ρ_ij) - J(δ)] / [J(r) - J(δ)]`` over the neighbour slots (pair potential J of
    assumption A2, minimum at the equilibrium distance δ), each pair clipped at
    ``COHESION_CLIP``; 0 for a robot that sees nobody (isolation is penalised by
    :func:`isolation_term`). A swarm at the thesis equilibrium spacing scores close to 0.

    Args:
        scale: optional precomputed :func:`cohesion_scale` (saves two potential evaluations).
    """
    j_d, norm = cohesion_scale(interaction, radius) if scale is None else scale
    excess = interaction.potential(nb_dist)
    excess -= j_d
    excess *= 1.0 / norm
    np.minimum(excess, COHESION_CLIP, out=excess)
    excess *= nb_mask
    cnt = nb_mask.sum(axis=-1)
    return -excess.sum(axis=-1) / np.maximum(cnt, 1)


def collision_term(nb_dist: np.ndarray, nb_mask: np.ndarray, collision_distance: float) -> np.ndarray:
    """Minus the number of visible neighbours closer than ``collision_distance``."""
    return 0.0 - (nb_mask & (nb_dist < collision_distance)).sum(axis=-1).astype(float)


def isolation_term(nb_mask: np.ndarray) -> np.ndarray:
    """-1 for a robot with no visible neighbour, else 0."""
    return 0.0 - (~nb_mask.any(axis=-1)).astype(float)


def components_term(components: np.ndarray, n_alive: np.ndarray | int, n: int) -> np.ndarray:
    """Team connectivity penalty ``-(C - 1)/(n_alive - 1)`` shared by every robot, ``(B, N)``."""
    frac = (components - 1) / np.maximum(np.asarray(n_alive) - 1, 1)
    out = np.empty(np.shape(components) + (n,))
    out[...] = 0.0 - np.maximum(frac, 0.0)[..., None]
    return out


def effort_term(vel: np.ndarray, max_speed: float) -> np.ndarray:
    """Normalised control effort ``-||v||² / k²``."""
    w = vel / max_speed  # normalise first: max_speed**2 could underflow
    return -np.einsum("...k,...k->...", w, w)
