"""Faults and noise of real swarms (thesis Ch. 1 motivation, Ch. 6 hardware): pure functions.

A :class:`FaultModel` is a scenario option (``faults=...`` on every scenario) combining

* **robot failures**: scheduled (``failure_times``) or random (``failure_rate`` per robot per
  step); a failed robot stops (``failure_mode="stop"``) or drifts at a constant random velocity
  (``"drift"``), stops sensing, acting and being sensed, and leaves the PettingZoo agent list;
  ``max_failures`` caps how many can fail per swarm;
* **sensing noise**: Gaussian noise on observed relative positions (``position_noise``, metres),
  log-normal range noise from the RSSI path-loss model with shadowing (thesis 6.2:
  ``range_noise_db`` = shadowing σ in dB, ``path_loss_exponent``), and a limited field of view
  (``field_of_view`` radians centred on the robot's heading = direction of its last motion);
* **actuation noise**: Gaussian velocity noise (``actuation_noise``, a fraction of ``max_speed``)
  and a dead band (``min_speed``: slower commands do not move the robot); the applied velocity
  stays within the saturation model's bound.

Rewards and metrics are computed on the true state; noise affects only what robots sense and
how they move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_marl.core._validate import check_choice, check_int, check_real

__all__ = ["FaultModel", "make_fault_model", "sample_failures", "apply_actuation",
           "perturb_relative", "field_of_view_mask"]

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


def field_of_view_mask(pos: np.ndarray, heading: np.ndarray, fov: float) -> np.ndarray:
    """``(B, N, N)``: True where robot j lies inside robot i's sensing cone of width ``fov``."""
    rel = pos[..., None, :, :] - pos[..., :, None, :]  # x_j - x_i
    dist = np.sqrt(np.einsum("...k,...k->...", rel, rel))
    cos = np.einsum("...ijk,...ik->...ij", rel, heading) / np.maximum(dist, 1e-300)
    return cos >= math.cos(fov / 2.0) - 1e-12
