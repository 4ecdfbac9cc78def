"""Faults and noise of real swarms (thesis Ch. 1 motivation, Ch. 6 hardware): kernels and a layer.

A :class:`FaultModel` is a scenario option (``faults=...`` on every scenario) combining

* **robot failures**: scheduled (``failure_times``) or random (``failure_rate`` per robot per
  step); a failed robot stops (``failure_mode="stop"``) or drifts at a constant random velocity
  (``"drift"``), stops sensing, acting and being sensed, and leaves the PettingZoo agent list;
  ``max_failures`` caps how many can fail per swarm;
* **sensing noise**: Gaussian noise on observed relative positions (``position_noise``, metres),
  log-normal range noise from the RSSI path-loss model with shadowing (thesis 6.2:
  ``range_noise_db`` = shadowing σ in dB, ``path_loss_exponent``), and a limited field of view
  (``field_of_view`` radians centred on the robot's heading = direction of its last motion,
  or with ``dynamics="unicycle"`` the unicycle's heading θ);
* **actuation noise**: Gaussian velocity noise (``actuation_noise``, a fraction of ``max_speed``)
  and a dead band (``min_speed``: slower commands do not move the robot); the applied velocity
  stays within the saturation model's bound.

Rewards and metrics are computed on the true state; noise affects only what robots sense and
how they move.

The options are pure functions of arrays (:func:`sample_failures`, :func:`apply_actuation`,
:func:`perturb_relative`, :func:`field_of_view_mask`), composed by one object a scenario calls
at fixed points of its step, :class:`FaultLayer` (:func:`make_fault_layer` builds it from the
model; a scenario without faults gets :class:`NoFaults`, whose hooks change nothing)::

    vel, saturated = saturate(actions)
    state, vel = faults.before_dynamics(state, vel, rng)   # failures, dead band, noise, drift
    new = advance(state, vel)                              # (and the extra actions)
    new = faults.after_dynamics(state, new, vel)           # heading of the last motion
    graph = LocalGraph(new.pos, ..., visible=faults.visibility(new))   # field of view
    rel_pos = faults.sensing(rel_pos, mask, rng)           # position / RSSI range noise

The layer's per-robot state is a :class:`FaultState` (heading, drift velocity), kept in the
swarm state as the one extras entry ``extras[FAULT_STATE_KEY]`` (so that copying, slicing,
stacking and auto-resetting swarm states carry it like any other entry) and read and written
only through :meth:`FaultState.read` / :meth:`FaultState.write`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from swarm_marl.core._validate import check_choice, check_int, check_real
from swarm_marl.core.dynamics import HEADING_KEY, heading_vectors

__all__ = ["FAULT_STATE_KEY", "FaultLayer", "FaultModel", "FaultState", "FieldOfView", "NoFaults",
           "apply_actuation", "field_of_view_mask", "make_fault_layer", "make_fault_model",
           "need_rng", "perturb_relative", "sample_failures"]

FAILURE_MODES = ("stop", "drift")


@dataclass(frozen=True)
class FaultModel:
    """Failure, sensing and actuation fault options (see the module docstring).

    Args:
        failure_rate: probability per robot per step of failing, in [0, 1).
        failure_times: optional per-robot step of failure (``-1`` = never), length n.
        failure_mode: ``"stop"`` or ``"drift"``.
        drift_speed: speed of drifting failed robots, fraction of ``max_speed``, in [0, 1].
        max_failures: at most this many robots fail per swarm (``None``: n - 1, one survives).
        position_noise: std of Gaussian noise on observed relative positions (>= 0, metres).
        range_noise_db: RSSI shadowing std in dB, in [0, 60], for log-normal range noise.
        path_loss_exponent: path-loss exponent of the range-noise model, in [0.5, 10].
        field_of_view: angular width of the sensing cone in radians, in (0, 2π].
        actuation_noise: std of Gaussian velocity noise, fraction of ``max_speed`` (>= 0).
        min_speed: dead band, fraction of ``max_speed`` in [0, 1): slower commands give 0.
    """

    failure_rate: float = 0.0
    failure_times: Any = None
    failure_mode: str = "stop"
    drift_speed: float = 0.2
    max_failures: int | None = None
    position_noise: float = 0.0
    range_noise_db: float = 0.0
    path_loss_exponent: float = 2.0
    field_of_view: float = 2 * math.pi
    actuation_noise: float = 0.0
    min_speed: float = 0.0

    def __post_init__(self) -> None:
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        s("failure_rate", check_real("faults.failure_rate", self.failure_rate, low=0.0, high=1.0,
                                     high_open=True))
        if self.failure_times is not None:
            ft = np.asarray(self.failure_times)
            if ft.ndim != 1 or not np.issubdtype(ft.dtype, np.integer) or np.any(ft < -1):
                raise ValueError("faults.failure_times must be a 1-D sequence of integer steps "
                                 f">= -1 (-1 = never), got {self.failure_times!r}")
            s("failure_times", tuple(int(v) for v in ft))
        check_choice("faults.failure_mode", self.failure_mode, FAILURE_MODES)
        s("drift_speed", check_real("faults.drift_speed", self.drift_speed, low=0.0, high=1.0))
        if self.max_failures is not None:
            s("max_failures", check_int("faults.max_failures", self.max_failures, low=0))
        s("position_noise", check_real("faults.position_noise", self.position_noise, low=0.0))
        s("range_noise_db", check_real("faults.range_noise_db", self.range_noise_db, low=0.0,
                                       high=60.0))
        s("path_loss_exponent", check_real("faults.path_loss_exponent", self.path_loss_exponent,
                                           low=0.5, high=10.0))
        s("field_of_view", check_real("faults.field_of_view", self.field_of_view, low=0.0,
                                      high=2 * math.pi, low_open=True))
        s("actuation_noise", check_real("faults.actuation_noise", self.actuation_noise, low=0.0))
        s("min_speed", check_real("faults.min_speed", self.min_speed, low=0.0, high=1.0,
                                  high_open=True))

    @property
    def failures(self) -> bool:
        return self.failure_rate > 0 or self.failure_times is not None

    @property
    def sensing(self) -> bool:
        return self.position_noise > 0 or self.range_noise_db > 0

    @property
    def limited_fov(self) -> bool:
        return self.field_of_view < 2 * math.pi

    @property
    def actuation(self) -> bool:
        return self.actuation_noise > 0 or self.min_speed > 0

    @property
    def stochastic(self) -> bool:
        """True when stepping needs random numbers."""
        return (self.failure_rate > 0 or self.sensing or self.actuation_noise > 0
                or (self.failures and self.failure_mode == "drift"))

    @property
    def active(self) -> bool:
        return self.failures or self.sensing or self.limited_fov or self.actuation

    def check_n(self, n: int) -> None:
        """Validate the per-robot options against the swarm size."""
        if self.failure_times is not None and len(self.failure_times) != n:
            raise ValueError(f"faults.failure_times must have length n_agents={n}, got "
                             f"{len(self.failure_times)}")
        if self.max_failures is not None and self.max_failures > n:
            raise ValueError(f"faults.max_failures must be <= n_agents={n}, got {self.max_failures}")


def make_fault_model(spec: FaultModel | dict | None) -> FaultModel | None:
    """A :class:`FaultModel` from an instance, a dict of its fields, or ``None``."""
    if spec is None or isinstance(spec, FaultModel):
        return spec
    if isinstance(spec, dict):
        names = set(FaultModel.__dataclass_fields__)
        unknown = sorted(set(spec) - names)
        if unknown:
            raise ValueError(f"faults got unknown keys {unknown}; allowed: {sorted(names)}")
        return FaultModel(**spec)
    raise ValueError(f"faults must be a FaultModel, a dict or None, got {type(spec).__name__}")


def sample_failures(model: FaultModel, alive: np.ndarray, t: np.ndarray,
                    rng: np.random.Generator | None) -> np.ndarray:
    """Alive mask after this step's failures ``(B, N)``.

    Args:
        model: the fault model.
        alive: current alive mask ``(B, N)``.
        t: the step index about to be completed ``(B,)`` (failures scheduled at ``t`` happen now).
        rng: generator for random failures.
    """
    b, n = alive.shape
    fail = np.zeros((b, n), bool)
    if model.failure_times is not None:
        fail |= np.asarray(model.failure_times)[None, :] == t[:, None]
    if model.failure_rate > 0:
        fail |= rng.random((b, n)) < model.failure_rate
    fail &= alive
    if not fail.any():
        return alive
    cap = n - 1 if model.max_failures is None else model.max_failures
    already = n - alive.sum(axis=-1)
    budget = np.maximum(cap - already, 0)
    # keep the lowest-index failures within each swarm's budget
    order = np.cumsum(fail, axis=-1)
    fail &= order <= budget[:, None]
    return alive & ~fail


def apply_actuation(model: FaultModel, vel: np.ndarray, max_speed: float, saturation: str,
                    rng: np.random.Generator | None) -> np.ndarray:
    """Applied velocities with the dead band and actuation noise, kept inside the speed bound."""
    out = vel
    if model.min_speed > 0:
        speed = np.sqrt(np.einsum("...k,...k->...", vel, vel))
        out = np.where((speed < model.min_speed * max_speed)[..., None], 0.0, out)
    if model.actuation_noise > 0:
        out = out + rng.normal(0.0, model.actuation_noise * max_speed, size=vel.shape)
        if saturation == "box":
            out = np.clip(out, -max_speed, max_speed)
        else:
            speed = np.sqrt(np.einsum("...k,...k->...", out, out))
            out = out * np.minimum(1.0, max_speed / np.maximum(speed, 1e-300))[..., None]
    return out


def perturb_relative(model: FaultModel, rel: np.ndarray, mask: np.ndarray, radius: float,
                     rng: np.random.Generator | None) -> np.ndarray:
    """Sensed relative positions ``(B, N, K, d)``: range noise, then Gaussian noise, clipped to r."""
    out = rel
    if model.range_noise_db > 0:
        x = rng.normal(0.0, model.range_noise_db, size=rel.shape[:-1])
        expo = np.clip(x / (10.0 * model.path_loss_exponent), -30.0, 30.0)
        out = out * (10.0 ** expo)[..., None]
    if model.position_noise > 0:
        out = out + rng.normal(0.0, model.position_noise, size=rel.shape)
    out = np.clip(out, -radius, radius)
    return np.where(mask[..., None], out, 0.0)


def cone_cos_min(fov: float) -> float:
    """Smallest cosine of the angle to the heading that a cone of width ``fov`` admits
    (with a 1e-12 slack, so a robot exactly on the cone's edge is seen)."""
    return math.cos(fov / 2.0) - 1e-12


def field_of_view_mask(pos: np.ndarray, heading: np.ndarray, fov: float) -> np.ndarray:
    """``(B, N, N)``: True where robot j lies inside robot i's sensing cone of width ``fov``.

    The dense reference of the cone test in the compiled kernels
    (:func:`swarm_marl.core.accel.perceive`), which repeat these operations exactly.
    """
    rel = pos[..., None, :, :] - pos[..., :, None, :]  # x_j - x_i
    dist = np.sqrt(np.einsum("...k,...k->...", rel, rel))
    cos = np.einsum("...ijk,...ik->...ij", rel, heading) / np.maximum(dist, 1e-300)
    return cos >= cone_cos_min(fov)


def need_rng(rng: np.random.Generator | None) -> np.random.Generator:
    """``rng``, or a ``ValueError`` saying that a stochastic fault model needs one."""
    if rng is None:
        raise ValueError("this scenario's fault model is stochastic: pass rng= to Scenario.step "
                         "(the environments pass their own seeded generator)")
    return rng


# ---------------------------------------------------------------------------------------------
# the fault layer: its state, the field of view it restricts sensing to, and its hooks
# ---------------------------------------------------------------------------------------------
#: the one ``SwarmState.extras`` entry holding the packed :class:`FaultState`
FAULT_STATE_KEY = "faults"


@dataclass(frozen=True)
class FaultState:
    """Per-robot state of the fault layer.

    Stored in a swarm state as ``extras[FAULT_STATE_KEY]``, one float array ``(B, N, 2, d)``
    (``[..., 0, :]`` heading, ``[..., 1, :]`` drift velocity); use :meth:`read` and
    :meth:`write` rather than indexing it.

    Attributes:
        heading: ``(B, N, d)`` unit direction of each robot's last motion, the axis of its
            field of view (``e_1`` until it first moves).
        drift_vel: ``(B, N, d)`` constant velocity of each drifting failed robot (0 for the
            others), drawn when it fails.
    """

    heading: np.ndarray
    drift_vel: np.ndarray

    @classmethod
    def initial(cls, batch: int, n: int, d: int) -> "FaultState":
        """The state at reset: heading ``e_1``, no drift."""
        heading = np.zeros((batch, n, d))
        heading[..., 0] = 1.0
        return cls(heading, np.zeros((batch, n, d)))

    @classmethod
    def read(cls, extras: Mapping[str, np.ndarray]) -> "FaultState | None":
        """The fault state held in ``extras`` (copies), or ``None`` if there is none."""
        packed = extras.get(FAULT_STATE_KEY)
        if packed is None:
            return None
        return cls(packed[..., 0, :].copy(), packed[..., 1, :].copy())

    def write(self, extras: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A copy of ``extras`` holding this fault state."""
        return {**extras, FAULT_STATE_KEY: np.stack([self.heading, self.drift_vel], axis=-2)}


@dataclass(frozen=True)
class FieldOfView:
    """A limited field of view: robot i senses robot j only if j lies in the cone of angular
    width ``width`` centred on i's heading (the proximity graph itself is unchanged).

    Attributes:
        heading: ``(B, N, d)`` unit cone axes.
        width: angular width of every cone in radians, in (0, 2π).
    """

    heading: np.ndarray
    width: float

    @property
    def cos_min(self) -> float:
        """Robot j is inside i's cone iff ``cos∠(x_j - x_i, heading_i) >= cos_min``."""
        return cone_cos_min(self.width)

    def mask(self, pos: np.ndarray) -> np.ndarray:
        """The dense ``(B, N, N)`` cone mask (:func:`field_of_view_mask`)."""
        return field_of_view_mask(pos, self.heading, self.width)


class NoFaults:
    """The fault layer of a scenario without faults: its hooks leave everything as it is.

    The state arguments are :class:`~swarm_marl.scenarios.SwarmState` objects (``pos, vel,
    alive, t, extras``); see :class:`FaultLayer` for what each hook does with faults.
    """

    #: False when :meth:`sensing` may change the sensed relative positions
    exact_sensing: bool = True

    def __repr__(self) -> str:
        return "NoFaults()"

    def initial_extras(self, batch: int, n: int, d: int) -> dict[str, np.ndarray]:
        """Extras entries the layer keeps in the state from reset on (none)."""
        return {}

    def before_dynamics(self, state: Any, vel: np.ndarray,
                        rng: np.random.Generator | None) -> tuple[Any, np.ndarray]:
        """``(state, applied velocities)``: robots that are not alive apply none."""
        if state.alive.all():  # vel * 1.0 == vel bit for bit; a copy is cheaper
            return state, np.array(vel, dtype=np.result_type(vel.dtype, np.bool_))
        return state, vel * state.alive[..., None]

    def after_dynamics(self, state: Any, new: Any, vel: np.ndarray) -> Any:
        """The next state ``new`` (unchanged)."""
        return new

    def visibility(self, state: Any) -> FieldOfView | None:
        """What restricts sensing beyond the radius (nothing: ``None``)."""
        return None

    def sensing(self, rel_pos: np.ndarray, mask: np.ndarray,
                rng: np.random.Generator | None) -> np.ndarray:
        """Sensed relative positions (the true ones)."""
        return rel_pos


class FaultLayer(NoFaults):
    """The hooks through which a :class:`FaultModel` acts on a scenario's step.

    Args:
        model: the fault options (active ones; an inactive model gets :class:`NoFaults`
            from :func:`make_fault_layer`).
        max_speed: the scenario's maximum speed k (noise and drift are fractions of it).
        saturation: the scenario's actuator model (noisy velocities stay inside its bound).
        radius: the visibility radius r (noisy relative positions are clipped to it).
    """

    def __init__(self, model: FaultModel, max_speed: float, saturation: str, radius: float) -> None:
        self.model = model
        self.max_speed = max_speed
        self.saturation = saturation
        self.radius = radius
        self.exact_sensing = not model.sensing

    def __repr__(self) -> str:
        return f"FaultLayer({self.model!r})"

    def initial_extras(self, batch: int, n: int, d: int) -> dict[str, np.ndarray]:
        """``{FAULT_STATE_KEY: packed FaultState.initial}``."""
        return FaultState.initial(batch, n, d).write({})

    def before_dynamics(self, state: Any, vel: np.ndarray,
                        rng: np.random.Generator | None) -> tuple[Any, np.ndarray]:
        """This step's failures, then the applied velocities.

        Robots fail (:func:`sample_failures`; newly failed drifting robots draw their drift
        velocity), the dead band and actuation noise act on the commands
        (:func:`apply_actuation`), failed robots apply none, drifting ones their drift.

        Returns:
            ``(state with the new alive mask and fault state, applied velocities (B, N, d))``.
        """
        fm = self.model
        if fm.stochastic:
            rng = need_rng(rng)
        if fm.failures:
            alive = sample_failures(fm, state.alive, state.t, rng)
            if alive is not state.alive:
                state = dataclasses.replace(state, alive=alive,
                                            extras=self._after_failures(state, alive, rng))
        if fm.actuation:
            vel = apply_actuation(fm, vel, self.max_speed, self.saturation, rng)
        vel = vel * state.alive[..., None]
        if fm.failure_mode == "drift":
            vel = vel + FaultState.read(state.extras).drift_vel * ~state.alive[..., None]
        return state, vel

    def _after_failures(self, state: Any, alive: np.ndarray,
                        rng: np.random.Generator | None) -> dict[str, np.ndarray]:
        """Extras after failures: newly failed drifting robots get a random constant velocity."""
        fm = self.model
        extras = dict(state.extras)
        if fm.failure_mode == "drift":
            new_fail = state.alive & ~alive
            direction = need_rng(rng).normal(size=state.pos.shape)
            direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-300)
            drift = direction * fm.drift_speed * self.max_speed
            fs = FaultState.read(extras)
            extras = FaultState(fs.heading, np.where(new_fail[..., None], drift, fs.drift_vel)
                                ).write(extras)
        return extras

    def after_dynamics(self, state: Any, new: Any, vel: np.ndarray) -> Any:
        """``new`` with each moving robot's heading set to the direction of ``vel``.

        Args:
            state: the state the step started from (after :meth:`before_dynamics`).
            new: the state after the dynamics.
            vel: the applied velocities ``(B, N, d)``.
        """
        fs = FaultState.read(state.extras)
        speed = np.sqrt(np.einsum("...k,...k->...", vel, vel))
        moving = (speed > 0)[..., None]
        heading = np.where(moving, vel / np.where(moving, speed[..., None], 1.0), fs.heading)
        return dataclasses.replace(new, extras=FaultState(heading, fs.drift_vel).write(new.extras))

    def visibility(self, state: Any) -> FieldOfView | None:
        """The :class:`FieldOfView` around each robot's heading (``None`` without one): the
        direction of its last motion, or a unicycle's heading θ (``extras[HEADING_KEY]``)."""
        if not self.model.limited_fov:
            return None
        theta = state.extras.get(HEADING_KEY)
        axis = FaultState.read(state.extras).heading if theta is None else heading_vectors(theta)
        return FieldOfView(axis, self.model.field_of_view)

    def sensing(self, rel_pos: np.ndarray, mask: np.ndarray,
                rng: np.random.Generator | None) -> np.ndarray:
        """Sensed relative positions ``(B, N, K, d)`` (:func:`perturb_relative`)."""
        if self.exact_sensing:
            return rel_pos
        return perturb_relative(self.model, rel_pos, mask, self.radius, need_rng(rng))


def make_fault_layer(model: FaultModel | None, max_speed: float, saturation: str,
                     radius: float) -> NoFaults:
    """The layer for ``model``: a :class:`FaultLayer`, or :class:`NoFaults` when ``model`` is
    ``None`` or sets no fault."""
    if model is None or not model.active:
        return NoFaults()
    return FaultLayer(model, max_speed, saturation, radius)
