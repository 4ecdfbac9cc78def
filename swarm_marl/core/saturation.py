"""Actuator saturation models and single-integrator dynamics (thesis Eqs. 3.1.1, 4.1.1).

The environments map an action ``a ∈ [-1, 1]^d`` to a commanded velocity ``v_cmd = k·a``
(``k`` = maximum speed) and apply one of these models:

============  ==================================  =====================================
model         applied velocity                    bound
============  ==================================  =====================================
``norm``      ``v_cmd · min(1, k/||v_cmd||)``     ``||v|| <= k``
``box``       ``clip(v_cmd, -k, k)`` per axis     ``|v_m| <= k`` (``||v|| <= k·sqrt(d)``)
``smooth``    ``k·a / (1 + ||a||)`` (Eq. 4.1.1)   ``||v|| < k``
============  ==================================  =====================================

``smooth`` is the thesis' saturated law ẋ = k u/(1 + ||u||) applied to the dimensionless
command u = a: direction is kept, magnitude compressed, and the speed reachable from the action
box is ``k·||a||/(1+||a||)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SATURATIONS", "saturate", "smooth_saturation", "velocity_to_action", "integrate"]

SATURATIONS = ("norm", "box", "smooth")


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...k,...k->...", v, v))


def smooth_saturation(u: np.ndarray, k: float) -> np.ndarray:
    """The saturated law of Eq. (4.1.1): ``k·u / (1 + ||u||)`` for inputs ``u`` of shape ``(..., d)``."""
    return k * u / (1.0 + _norm(u))[..., None]


def saturate(actions: np.ndarray, model: str, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Applied velocities for normalised actions under a saturation model.

    Args:
        actions: actions ``a``, shape ``(..., d)`` (usually inside ``[-1, 1]^d``).
        model: ``"norm"``, ``"box"`` or ``"smooth"``.
        max_speed: k > 0.

    Returns:
        ``(velocity, active)``: velocities ``(..., d)`` and a boolean ``(...)`` that is True where
        the model changed the commanded velocity ``k·a`` (for ``smooth``, wherever ``a != 0``).
    """
    if model == "norm":
        speed = _norm(actions)
        scale = 1.0 / np.maximum(speed, 1.0)  # exactly 1.0 where speed <= 1
        scale *= max_speed
        return actions * scale[..., None], speed > 1.0
    if model == "box":
        clipped = np.clip(actions, -1.0, 1.0)
        active = np.any(clipped != actions, axis=-1)
        return max_speed * clipped, active
    if model == "smooth":
        speed = _norm(actions)
        return actions * (max_speed / (1.0 + speed))[..., None], speed > 0.0
    raise ValueError(f"saturation must be one of {list(SATURATIONS)}, got {model!r}")


def velocity_to_action(velocity: np.ndarray, model: str, max_speed: float) -> np.ndarray:
    """Actions in ``[-1, 1]^d`` whose applied velocity under ``model`` is ``velocity``.

    Exact where the velocity is reachable; otherwise the reachable velocity with the same
    direction and the largest magnitude (so a baseline law keeps its heading when the
    environment caps its speed).

    Args:
        velocity: desired velocities ``(..., d)``.
        model: saturation model of the environment.
        max_speed: k > 0.
    """
    w = velocity / max_speed
    if model == "smooth":
        # invert k·a/(1+||a||) = v  ->  a = w / (1 - ||w||) for ||w|| < 1
        speed = _norm(w)
        w = w / np.maximum(1.0 - speed, 1e-12)[..., None]
    elif model not in SATURATIONS:
        raise ValueError(f"saturation must be one of {list(SATURATIONS)}, got {model!r}")
    # shrink along the ray so the action lies in the box (and, for norm, in the unit ball)
    peak = np.max(np.abs(w), axis=-1)
    if model == "norm":
        peak = np.maximum(peak, _norm(w))
    scale = 1.0 / np.maximum(peak, 1.0)
    return w * scale[..., None]


def integrate(pos: np.ndarray, vel: np.ndarray, dt: float) -> np.ndarray:
    """Single-integrator step ``x[k+1] = x[k] + dt·v[k]`` (Eq. 3.1.1, velocity held over dt)."""
    return pos + dt * vel
