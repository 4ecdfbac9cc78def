"""The fault layer of :mod:`swarm_marl.core.faults` as pure JAX functions of one swarm.

Failures (scheduled and random, ``stop`` or ``drift``), the actuation dead band and noise,
sensing noise (Gaussian and RSSI range noise) and the field of view act at the same points of
the step as in the numpy layer (:class:`swarm_marl.core.faults.FaultLayer`). The random draws
of one step come from :func:`draw_step_noise` and :func:`draw_sensing_noise` as standard
normals and uniforms, scaled where they are used (``N(0, σ²) = σ·z``), so a test can hand the
very same draws to the numpy layer. The layer's per-robot state is the packed ``faults`` extra
``(N, 2, d)`` (heading of the last motion, drift velocity), as in numpy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swarm_marl.core.dynamics import HEADING_KEY
from swarm_marl.core.faults import FAULT_STATE_KEY, FaultModel, cone_cos_min
from swarm_marl.jax.core.dynamics import heading_vectors
from swarm_marl.jax.core.geometry import TINY, norm

__all__ = ["JaxFaults", "draw_sensing_noise", "draw_step_noise"]


def draw_step_noise(model: FaultModel | None, key, n: int, d: int) -> dict[str, jnp.ndarray]:
    """The random draws of one step's dynamics faults (only those the model uses).

    Returns ``{"failure_u": (n,) uniforms, "drift_z": (n, d) normals, "actuation_z": (n, d)
    normals}`` (keys absent when unused).
    """
    out: dict[str, jnp.ndarray] = {}
    if model is None or not model.active:
        return out
    k1, k2, k3 = jax.random.split(key, 3)
    if model.failure_rate > 0:
        out["failure_u"] = jax.random.uniform(k1, (n,))
    if model.failures and model.failure_mode == "drift":
        out["drift_z"] = jax.random.normal(k2, (n, d))
    if model.actuation_noise > 0:
        out["actuation_z"] = jax.random.normal(k3, (n, d))
    return out


def draw_sensing_noise(model: FaultModel | None, key, n: int, k: int, d: int) -> dict[str, jnp.ndarray]:
    """The random draws of one observation's sensing noise: ``{"range_z": (n, k),
    "position_z": (n, k, d)}`` standard normals (keys absent when unused)."""
    out: dict[str, jnp.ndarray] = {}
    if model is None:
        return out
    k1, k2 = jax.random.split(key)
    if model.range_noise_db > 0:
        out["range_z"] = jax.random.normal(k1, (n, k))
    if model.position_noise > 0:
        out["position_z"] = jax.random.normal(k2, (n, k, d))
    return out


class JaxFaults:
    """The fault hooks of one scenario (static configuration; every method is pure).

    Args:
        model: the validated :class:`~swarm_marl.core.faults.FaultModel` (or ``None``).
        max_speed, saturation, radius: as :class:`swarm_marl.core.faults.FaultLayer`.
        n, d: swarm size and dimension.
    """

    def __init__(self, model: FaultModel | None, max_speed: float, saturation: str,
                 radius: float, n: int, d: int) -> None:
        self.model = model if model is not None and model.active else None
        self.max_speed, self.saturation, self.radius = max_speed, saturation, radius
        self.n, self.d = n, d
        m = self.model
        self.exact_sensing = m is None or not m.sensing
        self.failure_times = (None if m is None or m.failure_times is None
                              else jnp.asarray(m.failure_times, jnp.int32))

    @property
    def active(self) -> bool:
        return self.model is not None

    def initial_extras(self) -> dict[str, jnp.ndarray]:
        """``{"faults": (N, 2, d)}`` (heading ``e_1``, no drift), or nothing without faults."""
        if self.model is None:
            return {}
        packed = jnp.zeros((self.n, 2, self.d)).at[:, 0, 0].set(1.0)
        return {FAULT_STATE_KEY: packed}

    def before_dynamics(self, pos, vel, alive, t, extras, noise):
        """``(alive, extras, applied velocities)`` after this step's failures and the actuation
        faults (:meth:`swarm_marl.core.faults.FaultLayer.before_dynamics`)."""
        fm = self.model
        if fm is None:
            return alive, extras, vel * alive[..., None]
        n = self.n
        if fm.failures:
            fail = jnp.zeros((n,), bool)
            if self.failure_times is not None:
                fail = fail | (self.failure_times == t)
            if fm.failure_rate > 0:
                fail = fail | (noise["failure_u"] < fm.failure_rate)
            fail = fail & alive
            cap = n - 1 if fm.max_failures is None else fm.max_failures
            budget = jnp.maximum(cap - (n - alive.sum()), 0)
            fail = fail & (jnp.cumsum(fail) <= budget)  # the lowest-index failures first
            new_alive = alive & ~fail
            if fm.failure_mode == "drift":
                z = noise["drift_z"]
                direction = z / jnp.maximum(norm(z), TINY)[..., None]
                drift = direction * (fm.drift_speed * self.max_speed)
                packed = extras[FAULT_STATE_KEY]
                packed = packed.at[:, 1, :].set(jnp.where(fail[:, None], drift, packed[:, 1, :]))
                extras = {**extras, FAULT_STATE_KEY: packed}
            alive = new_alive
        k = self.max_speed
        if fm.min_speed > 0:
            vel = jnp.where((norm(vel) < fm.min_speed * k)[..., None], 0.0, vel)
        if fm.actuation_noise > 0:
            vel = vel + (fm.actuation_noise * k) * noise["actuation_z"]
            if self.saturation == "box":
                vel = jnp.clip(vel, -k, k)
            else:
                vel = vel * jnp.minimum(1.0, k / jnp.maximum(norm(vel), TINY))[..., None]
        vel = vel * alive[..., None]
        if fm.failure_mode == "drift":
            vel = vel + extras[FAULT_STATE_KEY][:, 1, :] * ~alive[..., None]
        return alive, extras, vel

    def after_dynamics(self, extras, new_extras, vel):
        """``new_extras`` with each moving robot's heading set to the direction of ``vel``."""
        if self.model is None:
            return new_extras
        packed = extras[FAULT_STATE_KEY]
        speed = norm(vel)
        moving = (speed > 0)[..., None]
        heading = jnp.where(moving, vel / jnp.where(moving, speed[..., None], 1.0), packed[:, 0, :])
        return {**new_extras, FAULT_STATE_KEY: packed.at[:, 0, :].set(heading)}

    def visibility(self, pos, extras):
        """The ``(N, N)`` field-of-view mask, or ``None`` without a limited field of view."""
        fm = self.model
        if fm is None or not fm.limited_fov:
            return None
        from swarm_marl.jax.core.perception import field_of_view

        theta = extras.get(HEADING_KEY)
        axis = extras[FAULT_STATE_KEY][:, 0, :] if theta is None else heading_vectors(theta)
        return field_of_view(pos, axis, cone_cos_min(fm.field_of_view))

    def sensing(self, rel, mask, noise):
        """Sensed relative positions ``(N, K, d)``: range noise, Gaussian noise, clipped to r
        (:func:`swarm_marl.core.faults.perturb_relative`)."""
        fm = self.model
        if self.exact_sensing:
            return rel
        out = rel
        if fm.range_noise_db > 0:
            x = fm.range_noise_db * noise["range_z"]
            expo = jnp.clip(x / (10.0 * fm.path_loss_exponent), -30.0, 30.0)
            out = out * (10.0 ** expo)[..., None]
        if fm.position_noise > 0:
            out = out + fm.position_noise * noise["position_z"]
        out = jnp.clip(out, -self.radius, self.radius)
        return jnp.where(mask[..., None], out, 0.0)
