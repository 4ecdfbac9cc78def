"""Robot dynamics of the scenarios: the single integrator and the unicycle (docs/theory.md §11.8).

Every scenario takes ``dynamics=`` (a :class:`~swarm_marl.scenarios.ScenarioParams` field):

=====================  ==============================  =============================================
``dynamics``           model                           action ``a`` (per robot)
=====================  ==============================  =============================================
``single_integrator``  ẋ = u (Eq. 3.1.1; the thesis)   ``[-1, 1]^d``: u = k·a through the actuator
                                                       model (:func:`~swarm_marl.core.saturation.saturate`)
``unicycle`` (d = 2)   ẋ = v (cos θ, sin θ), θ̇ = ω      ``(a_v, a_ω) ∈ [-1, 1]²``: the actuator model
                                                       acts on the 2-vector, then v = k·ã_v and
                                                       ω = ω_max·ã_ω (:func:`unicycle_commands`)
=====================  ==============================  =============================================

(k = ``max_speed``, ω_max = ``max_turn_rate``.) A unicycle cannot move sideways: a ground robot
with a differential drive, or a surface vessel without lateral thrust. With ``reverse=False`` it
cannot back up either: a backward command ``a_v < 0`` is clipped to 0 *before* the actuator model
(the robot stops and may still turn in place).

**Discretization: exact.** (v, ω) is held over the control period dt (the zero-order hold of
the single integrator), so the robot runs along the arc of radius v/ω and

    θ_{k+1} = θ_k + ω·dt  (wrapped into [-π, π)),
    x_{k+1} = x_k + dt·c_k,   c_k = v·sinc(ω·dt/2)·(cos, sin)(θ_k + ω·dt/2)

with sinc(x) = sin(x)/x (:func:`chord_velocity`; c → v (cos θ, sin θ) as ω → 0). c_k, the
*chord velocity*, is the mean velocity over the period: it is what a scenario integrates,
records as the applied velocity and observes, exactly as the single integrator's u. Its norm is
at most |v| <= k, whatever the actuator model.

**Body frame.** A vector y of the world frame is ``R(θ)ᵀ y`` in robot i's own frame (x-axis
along its heading, y-axis to its left): :func:`to_body_frame`. Observations expressed this way
do not change when the whole world and every heading turn by one angle.

The heading θ of each robot lives in the swarm state as ``extras[HEADING_KEY]`` ``(B, N)``
(radians in [-π, π)), so copying, slicing, stacking and auto-resetting states carry it.
"""

from __future__ import annotations

import numpy as np

from swarm_marl.core.paths import wrap_angle
from swarm_marl.core.saturation import saturate

__all__ = [
    "DYNAMICS",
    "HEADING_KEY",
    "chord_velocity",
    "heading_vectors",
    "off_axis_velocity",
    "to_body_frame",
    "from_body_frame",
    "unicycle_commands",
    "unicycle_step",
    "wrap_heading",
]

#: the ``dynamics`` values every scenario accepts (``unicycle`` only in the plane)
DYNAMICS = ("single_integrator", "unicycle")

#: the ``SwarmState.extras`` entry holding the unicycle headings θ ``(B, N)``
HEADING_KEY = "heading"


def wrap_heading(theta: np.ndarray) -> np.ndarray:
    """Headings wrapped into ``[-π, π)``; values already inside are returned exactly as they
    are (so a robot that does not turn keeps its heading bit for bit)."""
    theta = np.asarray(theta, dtype=float)
    inside = (theta >= -np.pi) & (theta < np.pi)
    return theta if inside.all() else np.where(inside, theta, wrap_angle(theta))


def heading_vectors(theta: np.ndarray) -> np.ndarray:
    """``h = (cos θ, sin θ)`` for headings ``θ (...)``: unit vectors ``(..., 2)``."""
    theta = np.asarray(theta, dtype=float)
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def to_body_frame(vec: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """World-frame planar vectors ``(..., 2)`` in the frames of unit headings ``h (..., 2)``.

    ``R(θ)ᵀ y = (hᵀy, h⊥ᵀy)`` with ``h⊥ = (-sin θ, cos θ)``; ``heading`` broadcasts against
    ``vec`` (e.g. ``(B, N, 1, 2)`` against neighbour slots ``(B, N, K, 2)``).
    """
    c, s = heading[..., 0], heading[..., 1]
    x, y = vec[..., 0], vec[..., 1]
    return np.stack([c * x + s * y, c * y - s * x], axis=-1)


def from_body_frame(vec: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Body-frame planar vectors ``(..., 2)`` back in the world frame: ``R(θ) y``."""
    c, s = heading[..., 0], heading[..., 1]
    x, y = vec[..., 0], vec[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def unicycle_commands(actions: np.ndarray, model: str, max_speed: float, max_turn_rate: float,
                      reverse: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward speeds and turn rates of normalised unicycle actions ``(a_v, a_ω)``.

    The actuator model ``model`` (``norm``, ``box`` or ``smooth``, as for velocity actions)
    acts on the dimensionless 2-vector ``a``; then ``v = k·ã_v`` and ``ω = ω_max·ã_ω``. With
    ``reverse=False`` a backward command is clipped to ``a_v = 0`` first.

    Args:
        actions: ``(..., 2)`` normalised actions.
        model: the actuator model.
        max_speed: k > 0 (m/s).
        max_turn_rate: ω_max > 0 (rad/s).
        reverse: whether the robot may drive backwards (``v < 0``).

    Returns:
        ``(v (...), ω (...), active (...))``, ``active`` True where the model changed ``a``.
    """
    a = np.asarray(actions, dtype=float)
    if not reverse:
        a = np.concatenate([np.maximum(a[..., :1], 0.0), a[..., 1:]], axis=-1)
    sat, active = saturate(a, model, 1.0)
    return max_speed * sat[..., 0], max_turn_rate * sat[..., 1], active


def chord_velocity(theta: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """The mean velocity ``(..., 2)`` of a unicycle holding ``(v, ω)`` for ``dt`` from heading θ.

    ``v·sinc(ω·dt/2)·(cos, sin)(θ + ω·dt/2)``: the chord of the arc divided by dt, so that
    ``x + dt·c`` is the exact end point of the arc (see the module docstring).
    """
    half = 0.5 * dt * np.asarray(omega, dtype=float)
    return (np.asarray(v, dtype=float) * np.sinc(half / np.pi))[..., None] * heading_vectors(theta + half)


def unicycle_step(pos: np.ndarray, theta: np.ndarray, v: np.ndarray, omega: np.ndarray,
                  dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One exact unicycle step: ``(x + dt·chord_velocity, wrap(θ + ω·dt))``."""
    return (pos + dt * chord_velocity(theta, v, omega, dt),
            wrap_heading(np.asarray(theta, dtype=float) + dt * np.asarray(omega, dtype=float)))


def off_axis_velocity(v: np.ndarray, omega: np.ndarray, heading: np.ndarray,
                      offset: float) -> np.ndarray:
    """Velocity ``(..., 2)`` of the point ℓ = ``offset`` ahead of a unicycle's axle.

    ``p = x + ℓ h`` moves with ``ṗ = v h + ℓ ω h⊥`` (the map that the off-axis feedback
    linearization inverts, docs/theory.md §11.8); ``heading`` holds the unit vectors h.
    """
    h = np.asarray(heading, dtype=float)
    perp = np.stack([-h[..., 1], h[..., 0]], axis=-1)
    turn = offset * np.asarray(omega, dtype=float)
    return np.asarray(v, dtype=float)[..., None] * h + turn[..., None] * perp
