"""The scenario extension point: a validated params dataclass plus whole-population hooks.

A scenario is one file that defines

* a frozen ``Params`` dataclass (subclass of :class:`ScenarioParams`) whose ``__post_init__``
  validates every field and fails with a message naming it and its allowed range;
* a :class:`Scenario` subclass, registered with :func:`swarm_marl.scenarios.register`,
  overriding the hooks it needs:

  ========================  ==========================================================  ========
  hook                      computes, for all B swarms and N robots at once               required
  ========================  ==========================================================  ========
  ``initial_state``         the starting :class:`SwarmState`                            no
  ``extra_fields``          scenario observation fields beyond the common ones          no
  ``observe_extra``         their values ``{name: (B, N, *shape)}``                     no
  ``reward_terms``          ``{term: (B, N)}``, each signed as a reward                 no
  ``terminations``          ``(B, N)`` booleans                                          no
  ``command``               applied velocities (and unicycle turn rates) of actions     no
  ``advance``               the next state from applied velocities (dynamics)           no
  ``advance_heading``       the unicycle headings after the step                        no
  ``extra_metrics``         ``{name: (B,)}`` swarm metrics beyond the common ones       no
  ========================  ==========================================================  ========

The base class composes them into :meth:`Scenario.step`, a pure function of (state, actions):
saturate (:meth:`Scenario.command`) → ``faults.before_dynamics`` → ``advance`` →
``advance_heading`` (unicycle only) → ``apply_extra_actions`` → ``faults.after_dynamics`` →
``perceive`` (the :class:`~swarm_marl.core.LocalGraph`, built once) → observations, rewards,
terminations and metrics. ``faults`` is the scenario's fault layer
(:class:`~swarm_marl.core.faults.FaultLayer`, or :class:`~swarm_marl.core.faults.NoFaults`
whose hooks change nothing), built from ``params.faults``. Perception and observations run on
the backend chosen by ``params.backend``, resolved once when the scenario is built. Time limits,
auto-reset and agent dicts belong to the adapters in :mod:`swarm_marl.envs`, not here.

Dynamics (:mod:`swarm_marl.core.dynamics`, docs/theory.md §11.8): ``dynamics="single_integrator"``
(default, ẋ = u) or ``"unicycle"`` (planar scenarios: ẋ = v (cos θ, sin θ), θ̇ = ω, actions
``(v, ω)``). The unicycle's chord velocity is what ``advance`` integrates, so a scenario's
``advance`` override works for both; the heading θ turns in ``advance_heading``, after it, and
is kept in ``state.extras[HEADING_KEY]``. With ``body_frame=True`` the fields named in
:attr:`Scenario.vector_fields` are rotated into each robot's own frame after ``observe_extra``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from swarm_marl.core import accel, safety
from swarm_marl.core import rewards as R
from swarm_marl.core._validate import check_choice, check_int, check_real
from swarm_marl.core.context import LocalGraph
from swarm_marl.core.dynamics import (
    DYNAMICS,
    HEADING_KEY,
    chord_velocity,
    heading_vectors,
    to_body_frame,
    unicycle_commands,
    wrap_heading,
)
from swarm_marl.core.faults import make_fault_layer, make_fault_model
from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.graphs import connected_components, proximity_adjacency
from swarm_marl.core.interactions import make_interaction
from swarm_marl.core.metrics import cohesion_metrics
from swarm_marl.core.neighbors import gather_relative
from swarm_marl.core.saturation import SATURATIONS, integrate, saturate

__all__ = [
    "MAX_NEIGHBORS_CAP",
    "ObsField",
    "ObsFields",
    "ObservationLayout",
    "Scenario",
    "LazyMetrics",
    "ScenarioParams",
    "StepResult",
    "SwarmState",
]

#: default number of neighbour slots is ``min(n_agents - 1, MAX_NEIGHBORS_CAP)``.
MAX_NEIGHBORS_CAP = 16

#: keys of the success counters in ``SwarmState.extras`` (per swarm ``(B,)``): the streak of
#: steps meeting the task criterion at zero cost, and whether an episode constraint was broken
SUCCESS_STREAK_KEY = "success_streak"
SUCCESS_VIOLATED_KEY = "success_violated"

#: allowed range of the physical scales (visibility_radius, max_speed; dt, distances ≤ SCALE_MAX)
SCALE_MIN, SCALE_MAX = 1e-9, 1e9


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScenarioParams:
    """Parameters every scenario accepts (defaults: docs/theory.md §11.3, the thesis' plotted set).

    Args:
        n_agents: number of robots n (>= 1).
        dim: workspace dimension d (2 or 3).
        visibility_radius: sensing radius r (> 0); a robot sees exactly the robots within r.
        max_speed: maximum speed k (> 0); actions in [-1, 1] are scaled by it.
        dt: control period in seconds (> 0); velocities are held constant over it.
        max_cycles: episode length in steps (>= 1), enforced by the adapters as truncation.
        max_neighbors: neighbour slots K in the observation (0 <= K <= n - 1);
            ``None`` means ``min(n - 1, MAX_NEIGHBORS_CAP)``.
        saturation: actuator model, ``"norm"``, ``"box"`` or ``"smooth"`` (Eq. 4.1.1).
        interaction: the law g used by the cohesion reward (and the baselines): an
            :class:`~swarm_marl.core.Interaction`, a dict of its fields or a family name.
        reward_weights: weights of the reward terms; missing terms keep their defaults.
        collision_distance: two robots closer than this collide (> 0): the robots' contact
            distance (twice their body radius), used by the ``collision`` reward term and the
            ``proximity`` safety cost; ``None`` means min(δ, r/3)/4 (δ the interaction law's
            comfort distance, r ``visibility_radius``; 0.25 at the defaults, docs/theory.md
            §7.7), the default of the ``*_v1`` scenarios.
        success_window: steps W at the end of an episode over which a scenario's success
            criterion must hold (>= 1; docs/theory.md §7.7); ``None`` means
            ``max(1, max_cycles // 10)``, the last tenth of the episode.
        init_spread: half-side of the box the robots start in; ``None`` scales it with n so
            the initial graph has a mean degree of about ``min(n - 1, 2 ln n + 4)``.
        connected_start: resample starting positions until the proximity graph is connected
            (up to ``max_init_tries`` times, then a clear error).
        separated_start: also resample starting positions until no two robots are closer
            than ``collision_distance`` (robots cannot start inside each other; the ``*_v1``
            scenarios' default, off in v0).
        max_init_tries: resampling budget for ``connected_start`` and ``separated_start``
            (>= 1).
        compute_lambda2: report λ2 in every step's metrics (an eigen-decomposition per step:
            dense up to 400 robots, sparse Lanczos above). Off by default (``None`` is the
            same as ``False``): a step then costs no eigen-decomposition, and λ2 of the current
            graph is computed on request (``env.lambda2()``, ``LocalGraph.lambda2``); the
            connectivity reward uses the connected components, not λ2.
        faults: robot failures, sensing and actuation noise: a
            :class:`~swarm_marl.core.faults.FaultModel`, a dict of its fields, or ``None``.
        backend: perception kernels: ``"numba"`` (compiled, the ``fast`` extra), ``"numpy"``
            (the dense reference) or ``"auto"`` (numba when installed, unless the environment
            variable ``SWARM_MARL_BACKEND`` names another); resolved when the scenario is
            built. Both give identical trajectories.
        dynamics: ``"single_integrator"`` (ẋ = u, the thesis; default) or ``"unicycle"``
            (ẋ = v (cos θ, sin θ), θ̇ = ω; needs ``dim=2``): the motion actions are then
            ``(v, ω)``, scaled by ``max_speed`` and ``max_turn_rate``, the observation gains the
            ``heading`` field and the state a heading per robot (docs/theory.md §11.8).
        max_turn_rate: ω_max in rad/s (> 0; unicycle only), the turn rate of ``a_ω = 1``.
            Default π (half a turn per second; with k = 1 the off-axis baselines' ℓ = k/ω_max
            ≈ 0.32 is about 0.1·r at the default r = 3).
        reverse: whether a unicycle may drive backwards; ``False`` clips ``a_v`` at 0 before the
            actuator model (unicycle only).
        body_frame: express every relative vector of the observation (own velocity, neighbours,
            obstacle points, goal, guidance) in the robot's own frame, x-axis along its
            heading, so that a policy is rotation invariant (unicycle only; not offered by a
            scenario that observes world-frame positions, e.g. ``rendezvous``).
    """

    n_agents: int = 10
    dim: int = 2
    visibility_radius: float = 3.0
    max_speed: float = 1.0
    dt: float = 0.05
    max_cycles: int = 500
    max_neighbors: int | None = None
    saturation: str = "norm"
    interaction: Any = None
    reward_weights: Mapping[str, float] | None = None
    collision_distance: float | None = 0.25
    success_window: int | None = None
    init_spread: float | None = None
    connected_start: bool = True
    separated_start: bool = False
    max_init_tries: int = 100
    compute_lambda2: bool | None = False
    faults: Any = None
    backend: str = "auto"
    dynamics: str = "single_integrator"
    max_turn_rate: float = math.pi
    reverse: bool = True
    body_frame: bool = False

    #: why this scenario offers no ``body_frame`` ("" when it does)
    NO_BODY_FRAME: ClassVar[str] = ""

    #: reward terms of the scenario and their default weights
    DEFAULT_REWARD_WEIGHTS: ClassVar[dict[str, float]] = {
        "cohesion": 1.0, "collision": 1.0, "connectivity": 1.0, "effort": 0.05}

    def __post_init__(self) -> None:
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        s("n_agents", check_int("n_agents", self.n_agents, low=1))
        s("dim", check_int("dim", self.dim, low=2, high=3))
        # physical scales stay far inside float32 (observations are float32) and float64 range
        s("visibility_radius", check_real("visibility_radius", self.visibility_radius,
                                          low=SCALE_MIN, high=SCALE_MAX))
        s("max_speed", check_real("max_speed", self.max_speed, low=SCALE_MIN, high=SCALE_MAX))
        s("dt", check_real("dt", self.dt, low=0.0, low_open=True, high=SCALE_MAX))
        s("max_cycles", check_int("max_cycles", self.max_cycles, low=1))
        if self.max_speed * self.dt * self.max_cycles > SCALE_MAX:
            raise ValueError(f"dt must keep max_speed·dt·max_cycles <= {SCALE_MAX:g} (the farthest a "
                             f"robot can travel), got dt={self.dt:g} with max_speed={self.max_speed:g}, "
                             f"max_cycles={self.max_cycles}")
        n = self.n_agents
        if self.max_neighbors is None:
            s("max_neighbors", min(n - 1, MAX_NEIGHBORS_CAP))
        else:
            s("max_neighbors", check_int("max_neighbors", self.max_neighbors, low=0, high=n - 1))
        check_choice("saturation", self.saturation, SATURATIONS)
        s("interaction", make_interaction(self.interaction))
        if self.collision_distance is None:
            s("collision_distance",
              min(self.interaction.delta, self.visibility_radius / 3.0) / 4.0)
            self._mark_derived("collision_distance")
        s("collision_distance", check_real("collision_distance", self.collision_distance,
                                           low=0.0, low_open=True, high=SCALE_MAX))
        if self.success_window is None:
            s("success_window", max(1, self.max_cycles // 10))
            self._mark_derived("success_window")
        s("success_window", check_int("success_window", self.success_window, low=1,
                                      high=self.max_cycles))
        if self.init_spread is not None:
            s("init_spread", check_real("init_spread", self.init_spread, low=0.0, low_open=True,
                                        high=SCALE_MAX))
        for name in ("connected_start", "separated_start"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        s("max_init_tries", check_int("max_init_tries", self.max_init_tries, low=1))
        if self.compute_lambda2 is None:
            s("compute_lambda2", False)
        elif not isinstance(self.compute_lambda2, (bool, np.bool_)):
            raise ValueError(f"compute_lambda2 must be a bool or None, got {self.compute_lambda2!r}")
        s("faults", make_fault_model(self.faults))
        if self.faults is not None:
            self.faults.check_n(n)
        check_choice("backend", self.backend, accel.BACKENDS)
        self._check_dynamics()
        weights = dict(self.DEFAULT_REWARD_WEIGHTS)
        if self.reward_weights is not None:
            if not isinstance(self.reward_weights, Mapping):
                raise ValueError("reward_weights must be a dict {term: weight}, got "
                                 f"{type(self.reward_weights).__name__}")
            for key, w in self.reward_weights.items():
                if key not in weights:
                    raise ValueError(f"reward_weights has unknown term {key!r}; terms of this "
                                     f"scenario: {sorted(weights)}")
                weights[key] = check_real(f"reward_weights[{key!r}]", w)
        s("reward_weights", weights)

    def _mark_derived(self, name: str) -> None:
        """Record that the common field ``name`` holds its derived default (``replace``
        derives it again from the new values unless it is given)."""
        object.__setattr__(self, "_base_derived",
                           getattr(self, "_base_derived", frozenset()) | {name})

    def _check_dynamics(self) -> None:
        """Validate ``dynamics``, ``max_turn_rate``, ``reverse`` and ``body_frame``."""
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        check_choice("dynamics", self.dynamics, DYNAMICS)
        unicycle = self.dynamics == "unicycle"
        if unicycle and self.dim != 2:
            raise ValueError(f"dynamics='unicycle' is planar: it needs dim=2, got dim={self.dim} "
                             "(use dynamics='single_integrator' in 3-D)")
        s("max_turn_rate", check_real("max_turn_rate", self.max_turn_rate, low=0.0,
                                      low_open=True, high=SCALE_MAX))
        for name in ("reverse", "body_frame"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
            s(name, bool(getattr(self, name)))
        if not self.reverse and not unicycle:
            raise ValueError("reverse=False needs dynamics='unicycle' (a single integrator has "
                             f"no forward direction), got dynamics={self.dynamics!r}")
        if self.body_frame and not unicycle:
            raise ValueError("body_frame=True needs dynamics='unicycle' (the body frame is the "
                             f"frame of the robot's heading), got dynamics={self.dynamics!r}")
        if self.body_frame and self.NO_BODY_FRAME:
            raise ValueError(f"body_frame=True is not available in {type(self).__name__}: "
                             f"{self.NO_BODY_FRAME}")

    @property
    def spread(self) -> float:
        """Half-side of the starting box (``init_spread`` or the density-based default)."""
        if self.init_spread is not None:
            return self.init_spread
        n, d, r = self.n_agents, self.dim, self.visibility_radius
        if n == 1:
            return r / 2
        m = min(n - 1.0, max(2.0 * math.log(n) + 4.0, 1.0))
        # mean degree ≈ n · vol(ball r) / (2s)^d
        unit_ball = math.pi if d == 2 else 4.0 / 3.0 * math.pi  # r factored out: no underflow
        return 0.5 * r * (n * unit_ball / m) ** (1.0 / d)

    def replace(self, **changes: Any) -> "ScenarioParams":
        """A copy with some fields changed (validated again).

        A ``max_neighbors`` that was the default ``min(n - 1, MAX_NEIGHBORS_CAP)`` is worked out
        again when ``n_agents`` changes (unless ``max_neighbors`` is given too); so are a derived
        ``collision_distance`` and ``success_window``.
        """
        if ("n_agents" in changes and "max_neighbors" not in changes
                and self.max_neighbors == min(self.n_agents - 1, MAX_NEIGHBORS_CAP)):
            changes = dict(changes, max_neighbors=None)
        again = {k: None for k in getattr(self, "_base_derived", ()) if k not in changes}
        return dataclasses.replace(self, **again, **changes)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "ScenarioParams":
        """Build validated params; an unknown keyword fails naming it and the allowed ones."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown} for {cls.__name__}; allowed: {names}")
        return cls(**kwargs)


# ---------------------------------------------------------------------------------------------
# state and observation layout
# ---------------------------------------------------------------------------------------------
@dataclass
class SwarmState:
    """State of B swarms as a struct of arrays.

    Attributes:
        pos: positions ``(B, N, d)`` (float64).
        vel: velocities applied in the last step ``(B, N, d)``.
        alive: robots still operating ``(B, N)``.
        t: steps taken since reset ``(B,)``.
        extras: scenario-specific per-swarm arrays, each with leading axis B. With faults, the
            fault layer's state is the entry ``extras["faults"]``
            (:data:`~swarm_marl.core.faults.FAULT_STATE_KEY`), read
            and written through :class:`~swarm_marl.core.faults.FaultState`. With
            ``dynamics="unicycle"`` the headings θ ``(B, N)`` are ``extras[HEADING_KEY]``
            (:attr:`heading`).
    """

    pos: np.ndarray
    vel: np.ndarray
    alive: np.ndarray
    t: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def heading(self) -> np.ndarray | None:
        """Unicycle headings θ ``(B, N)`` in radians, ``[-π, π)`` (the live array); ``None``
        under the single integrator."""
        return self.extras.get(HEADING_KEY)

    def copy(self) -> "SwarmState":
        return SwarmState(self.pos.copy(), self.vel.copy(), self.alive.copy(), self.t.copy(),
                          {k: v.copy() for k, v in self.extras.items()})

    def select(self, index) -> "SwarmState":
        """The sub-batch ``index`` (a slice, mask or index array), as a copy."""
        return SwarmState(self.pos[index].copy(), self.vel[index].copy(), self.alive[index].copy(),
                          self.t[index].copy(), {k: v[index].copy() for k, v in self.extras.items()})

    def assign(self, index, other: "SwarmState") -> None:
        """Overwrite the swarms ``index`` with ``other`` (used by auto-reset)."""
        self.pos[index] = other.pos
        self.vel[index] = other.vel
        self.alive[index] = other.alive
        self.t[index] = other.t
        for k, v in other.extras.items():
            self.extras[k][index] = v


@dataclass(frozen=True)
class ObsField:
    """One named block of the observation vector, with finite bounds."""

    name: str
    shape: tuple[int, ...]
    low: float
    high: float
    doc: str = ""
    vector: bool = False
    """each ``(d,)`` row is a vector in the world frame (it rotates with the frame and ignores
    where the origin is, as ``x_j - x_i`` or a velocity): what ``train.jax_ppo --model
    equivariant`` rotates; False for scalars, one-hots, path-frame or body-frame values"""

    @property
    def size(self) -> int:
        return _prod(self.shape)


def _prod(shape: tuple[int, ...]) -> int:
    out = 1
    for s in shape:
        out *= int(s)
    return out


class ObservationLayout:
    """The flat observation vector as an ordered list of named fields (no magic indices).

    ``layout.slices[name]`` is the slice of the flat vector holding field ``name``, whose
    per-agent shape is ``layout.shapes[name]``.
    """

    def __init__(self, fields: list[ObsField]) -> None:
        self.fields = list(fields)
        self.slices: dict[str, slice] = {}
        self.shapes: dict[str, tuple[int, ...]] = {}
        start = 0
        for f in self.fields:
            self.slices[f.name] = slice(start, start + f.size)
            self.shapes[f.name] = f.shape
            start += f.size
        self.size = start
        self.low = np.concatenate([np.full(f.size, f.low, np.float32) for f in self.fields]) \
            if self.fields else np.zeros(0, np.float32)
        self.high = np.concatenate([np.full(f.size, f.high, np.float32) for f in self.fields]) \
            if self.fields else np.zeros(0, np.float32)

    def flatten(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """Pack ``{name: (B, N, *shape)}`` into a new float32 array ``(B, N, size)``.

        An :class:`ObsFields` that is already packed returns its packed array (no copy).
        """
        packed = getattr(values, "flat", None)
        if packed is not None:
            return packed
        first = next(iter(values.values()))
        lead = first.shape[:2]
        out = np.empty(lead + (self.size,), np.float32)
        for f in self.fields:
            # a view of the output slice shaped like the field: one casting copy, no temporary
            out[..., self.slices[f.name]].reshape(lead + f.shape)[...] = values[f.name]
        return out

    def unflatten(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """Views of a flat observation ``(..., size)`` as ``{name: (..., *shape)}``."""
        lead = flat.shape[:-1]
        return {f.name: flat[..., self.slices[f.name]].reshape(lead + f.shape) for f in self.fields}

    def table(self) -> str:
        """A Markdown table of the layout (for docs)."""
        rows = ["| field | slice | shape | bounds | meaning |", "|---|---|---|---|---|"]
        for f in self.fields:
            sl = self.slices[f.name]
            rows.append(f"| `{f.name}` | {sl.start}:{sl.stop} | {f.shape} | [{f.low:g}, {f.high:g}] "
                        f"| {f.doc} |")
        return "\n".join(rows)


class ObsFields(dict):
    """Observation fields that are views of one packed float32 array, kept in ``.flat``."""

    flat: np.ndarray | None = None


class LazyMetrics(Mapping):
    """Swarm metrics ``{name: (B,)}`` computed on first read, then kept.

    A step hands out its metrics this way, so a route that never reads them (an SB3 or TorchRL
    training loop with lean infos) pays nothing for them. It is a read-only ``Mapping``;
    pickling or ``dict(...)`` computes it.
    """

    __slots__ = ("_compute", "_values")

    def __init__(self, compute) -> None:
        self._compute = compute
        self._values: dict[str, np.ndarray] | None = None

    def _get(self) -> dict[str, np.ndarray]:
        if self._values is None:
            self._values = self._compute()
            self._compute = None
        return self._values

    def __getitem__(self, key: str) -> np.ndarray:
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())

    def __reduce__(self):
        return (dict, (self._get(),))

    def __repr__(self) -> str:
        return f"LazyMetrics({self._get()!r})"


@dataclass
class StepResult:
    """Outputs of one batched step (arrays with leading axes ``(B, N)`` or ``(B,)``)."""

    state: SwarmState
    obs: ObsFields
    reward: np.ndarray
    terms: dict[str, np.ndarray]
    terminated: np.ndarray
    metrics: Mapping[str, np.ndarray]  # a LazyMetrics: computed when first read
    saturated: np.ndarray
    graph: LocalGraph
    cost: np.ndarray | None = None  # (B, N): Σ of the cost components (not in the reward)
    cost_terms: dict[str, np.ndarray] = field(default_factory=dict)  # {component: (B, N)}
    success: np.ndarray | None = None  # (B,) bool: the success criterion after this step


# ---------------------------------------------------------------------------------------------
# the scenario
# ---------------------------------------------------------------------------------------------
class Scenario:
    """Base class of all scenarios; subclasses override hooks (see the module docstring).

    Attributes:
        params: the validated parameters.
        layout: the :class:`ObservationLayout`.
        backend: ``"numba"`` or ``"numpy"``, resolved from ``params.backend`` at construction
            (an ``ImportError`` naming the parameter and the ``fast`` extra when numba is asked
            for but not installed).
        faults: the fault layer built from ``params.faults``
            (:func:`~swarm_marl.core.faults.make_fault_layer`).
        unicycle: whether ``params.dynamics == "unicycle"``.
    """

    name: ClassVar[str] = ""
    version: ClassVar[int] = 0
    Params: ClassVar[type[ScenarioParams]] = ScenarioParams
    #: reset options of this scenario beyond ``initial_positions`` (see :attr:`reset_options`)
    RESET_OPTIONS: ClassVar[tuple[str, ...]] = ()
    #: parameters set on top of the defaults for learners whose policies squash their actions
    #: into the action bounds (BenchMARL's tasks and the benchmark card read them); a user's
    #: own value always wins
    LEARNER_PARAMS: ClassVar[Mapping[str, Any]] = {}
    #: observation fields whose last axis is a world-frame planar vector: ``body_frame=True``
    #: rotates them into the robot's frame. The names are the vocabulary the scenarios share
    #: (a field absent from a layout is skipped); a scenario adding a vector field under
    #: another name extends this tuple.
    vector_fields: ClassVar[tuple[str, ...]] = (
        "velocity", "neighbor_rel_pos", "neighbor_rel_vel", "obstacle_rel_pos",
        "goal_direction", "guidance_velocity")
    #: the safety-cost components of :meth:`cost_terms`, each a per-robot indicator in {0, 1}
    #: (docs/theory.md §7.7); the docs list them from here
    COST_COMPONENTS: ClassVar[dict[str, str]] = {
        "proximity": "1 while another robot is closer than ``collision_distance`` (the robots' "
                     "bodies touch)"}
    #: components that must stay 0 over the whole episode for the episode to succeed
    EPISODE_CONSTRAINTS: ClassVar[tuple[str, ...]] = ()
    #: the success criterion in words (docs/theory.md §7.7); the docs show it from here
    SUCCESS_DOC: ClassVar[str] = ""
    #: the analytic law (a ``baselines`` name) the scenario's scoring is checked against: it
    #: succeeds safely at the defaults, where ``random`` and ``zero`` do not
    REFERENCE_LAW: ClassVar[str] = ""

    def __init__(self, params: ScenarioParams | None = None, **kwargs: Any) -> None:
        if params is None:
            params = self.Params.from_kwargs(**kwargs)
        elif kwargs:
            params = params.replace(**kwargs)
        if not isinstance(params, self.Params):
            raise ValueError(f"{type(self).__name__} needs {self.Params.__name__}, got "
                             f"{type(params).__name__}")
        self.params = params
        self.backend = accel.resolve_backend(params.backend)
        self.unicycle = params.dynamics == "unicycle"
        # a unicycle's applied (chord) velocity has ||c|| <= k under every actuator model, so
        # actuation noise keeps it inside the norm bound
        self.faults = make_fault_layer(params.faults, params.max_speed,
                                       "norm" if self.unicycle else params.saturation,
                                       params.visibility_radius)
        self.layout = ObservationLayout(self.observation_fields())
        self._cohesion_scale = R.cohesion_scale(params.interaction, params.visibility_radius)

    # -- observation layout -------------------------------------------------------------
    def observation_fields(self) -> list[ObsField]:
        """Common fields (own velocity, neighbour count, neighbour slots) around the extras."""
        p = self.params
        d, k, r, v = p.dim, p.max_neighbors, p.visibility_radius, p.max_speed
        world = self.world_vectors
        own = [ObsField("velocity", (d,), -v, v, "own velocity applied in the last step",
                        vector=world)]
        if self.unicycle:
            own.append(ObsField("heading", (2,), -1.0, 1.0,
                                "(cos θ, sin θ) of the own heading; (1, 0) with body_frame"))
        return [
            *own,
            *self.extra_fields(),
            ObsField("neighbor_count", (1,), 0.0, float(max(p.n_agents - 1, 0)),
                     "number of robots within r (all of them, not only the K slots)"),
            ObsField("neighbor_rel_pos", (k, d), -r, r,
                     "x_j - x_i of the K nearest visible robots, nearest first; 0 in empty slots",
                     vector=world),
            ObsField("neighbor_rel_vel", (k, d), -2 * v, 2 * v, "v_j - v_i for the same slots",
                     vector=world),
            ObsField("neighbor_mask", (k,), 0.0, 1.0, "1 for a filled slot, 0 for an empty one"),
        ]

    @property
    def world_vectors(self) -> bool:
        """Whether the observation's vectors are in the world frame (``ObsField.vector``): all
        but with the unicycle's ``body_frame``, where they turn with the robot."""
        return not (self.unicycle and self.params.body_frame)

    def extra_fields(self) -> list[ObsField]:
        """Scenario-specific observation fields (placed after ``velocity``)."""
        return []

    @property
    def reset_options(self) -> tuple[str, ...]:
        """Reset options this scenario reads beyond ``initial_positions`` (the engine warns
        about others): :data:`RESET_OPTIONS`, plus ``initial_headings`` with the unicycle."""
        return self.RESET_OPTIONS + (("initial_headings",) if self.unicycle else ())

    # -- hooks ----------------------------------------------------------------------------
    def initial_state(self, rng: np.random.Generator, batch: int,
                      options: Mapping[str, Any] | None = None) -> SwarmState:
        """Starting state of ``batch`` swarms.

        ``options["initial_positions"]`` (``(n, d)`` or ``(batch, n, d)``) fixes the start;
        otherwise positions are uniform in ``[-s, s]^d`` (``s = params.spread``), resampled
        until the proximity graph is connected when ``params.connected_start``. With the
        unicycle, ``options["initial_headings"]`` (``(n,)`` or ``(batch, n)``, radians) fixes
        the headings; otherwise they are uniform in ``[-π, π)``, drawn after everything else.
        """
        return self._initial_state(rng, batch, options, None)

    def initial_states(self, rngs: Sequence[np.random.Generator],
                       options: Sequence[Mapping[str, Any] | None]) -> list[SwarmState]:
        """One starting state per swarm: swarm ``b`` drawn from ``rngs[b]`` with ``options[b]``,
        exactly ``initial_state(rngs[b], 1, options[b])`` for each ``b`` (the same draws from
        each generator, in the same order).

        Where a scenario keeps the base start (it overrides neither :meth:`initial_state` nor
        :meth:`sample_positions`), the connected-start resampling runs over all the swarms at
        once: one proximity check of every swarm per try instead of one call per swarm.
        """
        cls = type(self)
        if (len(rngs) < 2 or cls.initial_state is not Scenario.initial_state
                or cls.sample_positions is not Scenario.sample_positions):
            return [self.initial_state(r, 1, o) for r, o in zip(rngs, options)]
        todo = [i for i, o in enumerate(options) if (o or {}).get("initial_positions") is None]
        sampled = dict(zip(todo, self._sample_positions_each([rngs[i] for i in todo])))
        return [self._initial_state(r, 1, o, None if i not in sampled else sampled[i][None])
                for i, (r, o) in enumerate(zip(rngs, options))]

    def _initial_state(self, rng: np.random.Generator, batch: int,
                       options: Mapping[str, Any] | None, sampled: np.ndarray | None
                       ) -> SwarmState:
        """:meth:`initial_state`, with ``sampled`` the start positions already drawn from
        ``rng`` (``None``: draw them here)."""
        p = self.params
        n, d = p.n_agents, p.dim
        options = dict(options or {})
        given = options.get("initial_positions")
        if given is not None:
            pos = np.asarray(given, dtype=float)
            if pos.shape == (n, d):
                pos = np.broadcast_to(pos, (batch, n, d)).copy()
            elif pos.shape != (batch, n, d):
                raise ValueError(f"options['initial_positions'] must have shape ({n}, {d}) or "
                                 f"({batch}, {n}, {d}), got {pos.shape}")
            if not np.all(np.isfinite(pos)):
                raise ValueError("options['initial_positions'] must be finite")
        elif sampled is not None:
            pos = sampled
        else:
            pos = self.sample_positions(rng, batch)
        zeros = np.zeros((batch, n, d))
        extras = self.initial_extras(rng, batch, pos)
        extras.update(self.faults.initial_extras(batch, n, d))
        if self.unicycle:
            extras[HEADING_KEY] = self.initial_headings(rng, batch, options.get("initial_headings"))
        extras[SUCCESS_STREAK_KEY] = np.zeros(batch, np.int64)
        extras[SUCCESS_VIOLATED_KEY] = np.zeros(batch, bool)
        return SwarmState(pos=pos.copy(), vel=zeros, alive=np.ones((batch, n), bool),
                          t=np.zeros(batch, np.int64), extras=extras)

    def initial_headings(self, rng: np.random.Generator, batch: int,
                         given: Any = None) -> np.ndarray:
        """Unicycle headings at reset ``(batch, n)``: ``given`` (``(n,)`` or ``(batch, n)``,
        wrapped into ``[-π, π)``), or uniform in ``[-π, π)``."""
        n = self.params.n_agents
        if given is None:
            return rng.uniform(-math.pi, math.pi, size=(batch, n))
        theta = np.asarray(given, dtype=float)
        if theta.shape == (n,):
            theta = np.broadcast_to(theta, (batch, n))
        elif theta.shape != (batch, n):
            raise ValueError(f"options['initial_headings'] must have shape ({n},) or "
                             f"({batch}, {n}), got {theta.shape}")
        if not np.all(np.isfinite(theta)):
            raise ValueError("options['initial_headings'] must be finite")
        return wrap_heading(theta)

    def sample_positions(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        """Uniform positions in the starting box, resampling disconnected swarms (vectorized);
        with ``separated_start`` a robot closer than ``collision_distance`` to a lower-indexed
        one is redrawn first."""
        p = self.params
        n, d, s = p.n_agents, p.dim, p.spread
        pos = rng.uniform(-s, s, size=(batch, n, d))

        def redraw(bad: np.ndarray) -> None:
            pos[bad] = rng.uniform(-s, s, size=(int(bad.sum()), n, d))

        def redraw_robots(close: np.ndarray) -> None:
            pos[close] = rng.uniform(-s, s, size=(int(close.sum()), d))

        return self._resample_disconnected(pos, redraw, redraw_robots)

    def _sample_positions_each(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """``sample_positions(rngs[b], 1)`` for every ``b``, stacked ``(len(rngs), n, d)``: the
        same draws from each generator, with one proximity check of all the swarms per try."""
        p = self.params
        n, d, s = p.n_agents, p.dim, p.spread
        pos = np.stack([r.uniform(-s, s, size=(n, d)) for r in rngs]) if rngs else \
            np.empty((0, n, d))

        def redraw(bad: np.ndarray) -> None:
            for b in np.flatnonzero(bad):
                pos[b] = rngs[b].uniform(-s, s, size=(n, d))

        def redraw_robots(close: np.ndarray) -> None:
            for b in np.flatnonzero(close.any(axis=-1)):
                pos[b, close[b]] = rngs[b].uniform(-s, s, size=(int(close[b].sum()), d))

        return self._resample_disconnected(pos, redraw, redraw_robots)

    def _resample_disconnected(self, pos: np.ndarray, redraw, redraw_robots=None) -> np.ndarray:
        """``pos`` once every swarm's proximity graph is connected (``redraw(bad)`` redraws
        the swarms of the mask ``bad`` in place) and, with ``separated_start``, no two robots
        are closer than ``collision_distance`` (``redraw_robots(close)`` redraws the robots of
        the ``(B, N)`` mask ``close`` before each connectivity check); an error after
        ``max_init_tries`` tries of either."""
        p = self.params
        if not (p.connected_start or p.separated_start) or p.n_agents == 1 or not len(pos):
            return pos
        for _ in range(p.max_init_tries):
            if p.separated_start:
                for _ in range(p.max_init_tries):
                    close = self._too_close(pos)
                    if not close.any():
                        break
                    redraw_robots(close)
                else:
                    self._start_error()
            if not p.connected_start:
                return pos
            bad = self._component_counts(pos) != 1
            if not bad.any():
                return pos
            redraw(bad)
        self._start_error()

    def _start_error(self):
        p = self.params
        what = " and ".join(w for w, on in (("connected", p.connected_start),
                                             ("separated", p.separated_start)) if on)
        raise ValueError(
            f"could not sample a {what} start in max_init_tries={p.max_init_tries} tries "
            f"with init_spread={p.spread:.3g}, visibility_radius={p.visibility_radius:g} and "
            f"collision_distance={p.collision_distance:g}: change init_spread, raise "
            "visibility_radius or max_init_tries, or set connected_start=False / "
            "separated_start=False")

    def _too_close(self, pos: np.ndarray) -> np.ndarray:
        """``(B, N)``: robots closer than ``collision_distance`` to a lower-indexed robot."""
        dist = pairwise_distances(pos)
        n = pos.shape[1]
        lower = np.tri(n, k=-1, dtype=bool)  # j < i
        return ((dist < self.params.collision_distance) & lower).any(axis=-1)

    def _component_counts(self, pos: np.ndarray) -> np.ndarray:
        """Connected components of the proximity graph of ``pos`` ``(B,)`` (no O(N²) memory
        on the compiled path)."""
        r = self.params.visibility_radius
        if self.backend == "numba":
            alive = np.ones(pos.shape[:2], bool)
            return accel.perceive(pos, alive, r, 0, 0.0)["components"]
        return connected_components(proximity_adjacency(pairwise_distances(pos), r))[0]

    def initial_extras(self, rng: np.random.Generator, batch: int, pos: np.ndarray) -> dict[str, np.ndarray]:
        """Scenario-specific state at reset (e.g. goals, path progress); the key
        :data:`~swarm_marl.core.faults.FAULT_STATE_KEY` is the fault layer's."""
        return {}

    def observe_extra(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        """Values of :meth:`extra_fields`, ``{name: (B, N, *shape)}``."""
        return {}

    def command(self, state: SwarmState, motion: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """The saturate stage: applied velocities of the motion actions ``(B, N, d)``.

        Returns ``(vel (B, N, d), turn_rate (B, N) or None, saturated (B, N))``. Single
        integrator: ``vel`` is the saturated command (:func:`~swarm_marl.core.saturation.saturate`)
        and there is no turn rate. Unicycle: the actions are ``(a_v, a_ω)``
        (:func:`~swarm_marl.core.dynamics.unicycle_commands`) and ``vel`` is the chord velocity
        of the arc driven from the current heading
        (:func:`~swarm_marl.core.dynamics.chord_velocity`).
        """
        p = self.params
        if not self.unicycle:
            vel, saturated = saturate(motion, p.saturation, p.max_speed)
            return vel, None, saturated
        v, omega, saturated = unicycle_commands(motion, p.saturation, p.max_speed,
                                                p.max_turn_rate, p.reverse)
        return chord_velocity(state.extras[HEADING_KEY], v, omega, p.dt), omega, saturated

    def advance(self, state: SwarmState, vel: np.ndarray) -> SwarmState:
        """Dynamics: the next state when robots apply ``vel`` for one period (x' = u; for the
        unicycle ``vel`` is the chord velocity, so this is its exact arc end point too)."""
        return SwarmState(integrate(state.pos, vel, self.params.dt), vel, state.alive,
                          state.t + 1, state.extras)

    def advance_heading(self, state: SwarmState, new: SwarmState,
                        turn_rate: np.ndarray) -> SwarmState:
        """Unicycle only: ``new`` with headings ``θ + ω·dt`` (wrapped into ``[-π, π)``) for
        the robots alive in ``state`` (after this step's failures); the others keep theirs."""
        theta = state.extras[HEADING_KEY]
        turned = wrap_heading(theta + self.params.dt * np.where(state.alive, turn_rate, 0.0))
        return dataclasses.replace(new, extras={**new.extras, HEADING_KEY: turned})

    def reward_terms(self, state: SwarmState, graph: LocalGraph, vel: np.ndarray) -> dict[str, np.ndarray]:
        """The common terms: cohesion, collision, connectivity, effort (each ``(B, N)``)."""
        p = self.params
        nd, nm = graph.nb_dist, graph.nb_mask
        n_alive = p.n_agents if graph.alive_or_none is None else state.alive.sum(axis=-1)
        if graph.compiled and nd.shape[-1] <= accel.COMMON_TERMS_MAX_K:
            # one compiled pass over the slots, bit for bit the numpy terms below
            cohesion, collision, isolation = accel.common_terms(
                p.interaction.potential(nd), nd, nm, self._cohesion_scale, R.COHESION_CLIP,
                p.collision_distance)
        else:
            cohesion = R.cohesion_term(nd, nm, p.interaction, p.visibility_radius,
                                       self._cohesion_scale)
            collision = R.collision_term(nd, nm, p.collision_distance)
            isolation = R.isolation_term(nm)
        return {
            "cohesion": cohesion,
            "collision": collision,
            "connectivity": isolation + R.components_term(graph.components, n_alive, p.n_agents),
            "effort": R.effort_term(vel, p.max_speed),
        }

    def terminations(self, state: SwarmState, graph: LocalGraph) -> np.ndarray:
        """Per-robot termination ``(B, N)``; the base scenarios never terminate."""
        return np.zeros(state.alive.shape, bool)

    # -- safety cost and success (docs/theory.md §7.7) -----------------------------------
    def cost_terms(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        """The safety-cost components ``{name: (B, N)}`` (floats in {0, 1}, 0 for robots not
        alive), on the true state; never part of the reward. The base: ``proximity``."""
        return {"proximity": safety.proximity_violation(
            graph, self.params.collision_distance).astype(float)}

    def task_done(self, state: SwarmState, graph: LocalGraph) -> np.ndarray:
        """``(B,)``: whether the state meets the scenario's task criterion now (the success
        criterion, without its cost and duration parts); each scenario defines its own."""
        raise NotImplementedError(f"{type(self).__name__} defines no success criterion "
                                  "(override Scenario.task_done)")

    def track_success(self, state: SwarmState, graph: LocalGraph,
                      cost_terms: Mapping[str, np.ndarray]) -> SwarmState:
        """``state`` with the success counters updated after a step: the streak of steps in
        which :meth:`task_done` held at zero swarm cost, and whether an
        :attr:`EPISODE_CONSTRAINTS` component was ever violated."""
        ex = state.extras
        cost_free = np.ones(state.alive.shape[0], bool)
        violated = ex[SUCCESS_VIOLATED_KEY]
        for name, value in cost_terms.items():
            hit = (value > 0).any(axis=-1)
            cost_free &= ~hit
            if name in self.EPISODE_CONSTRAINTS:
                violated = violated | hit
        ok = cost_free & self.task_done(state, graph)
        streak = np.where(ok, ex[SUCCESS_STREAK_KEY] + 1, 0)
        return dataclasses.replace(state, extras={**ex, SUCCESS_STREAK_KEY: streak,
                                                  SUCCESS_VIOLATED_KEY: violated})

    def success(self, state: SwarmState) -> np.ndarray:
        """``(B,)`` bool: the criterion held, at zero cost, over the last ``success_window``
        steps, and no :attr:`EPISODE_CONSTRAINTS` component was violated this episode."""
        ex = state.extras
        return (ex[SUCCESS_STREAK_KEY] >= self.params.success_window) & ~ex[SUCCESS_VIOLATED_KEY]

    def extra_metrics(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        """Scenario-specific swarm metrics ``{name: (B,)}``."""
        return {}

    @property
    def action_size(self) -> int:
        """Length of one agent's action: ``dim`` motion components, then scenario extras
        (e.g. a broadcast message), see :meth:`split_actions`."""
        return self.params.dim

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-component ``(low, high)`` of one agent's action (motion part is ``[-1, 1]``)."""
        return (np.full(self.action_size, -1.0, np.float32), np.full(self.action_size, 1.0, np.float32))

    def split_actions(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``(motion (B, N, d), extra (B, N, action_size - d) or None)``; with the unicycle the
        motion part is ``(a_v, a_ω)``."""
        d = self.params.dim
        if actions.shape[-1] == d:
            return actions, None
        return actions[..., :d], actions[..., d:]

    def apply_extra_actions(self, state: SwarmState, extra: np.ndarray) -> SwarmState:
        """Hook for the non-motion part of the actions (called after :meth:`advance`)."""
        return state

    # -- composition ----------------------------------------------------------------------
    def perceive(self, state: SwarmState) -> LocalGraph:
        """Build the step's :class:`LocalGraph` (computed once, shared by everything after)."""
        p = self.params
        return LocalGraph(state.pos, state.alive, p.visibility_radius, p.max_neighbors,
                          self.faults.visibility(state), p.collision_distance, self.backend)

    def observe(self, state: SwarmState, graph: LocalGraph,
                rng: np.random.Generator | None = None) -> ObsFields:
        """All observation fields ``{name: (B, N, *shape)}``, packed.

        The fields are views of one float32 array ``(B, N, layout.size)`` kept in ``.flat``
        (an :class:`ObsFields`, which :meth:`ObservationLayout.flatten` returns without
        copying), on both backends. With sensing noise the fault layer perturbs the relative
        positions with ``rng``. On the compiled path without sensing noise the common fields are
        written straight into the packed array; the values are the same.
        """
        lay = self.layout
        flat = np.empty(state.pos.shape[:2] + (lay.size,), np.float32)
        obs = ObsFields(lay.unflatten(flat))
        obs.flat = flat
        if graph.compiled and self.faults.exact_sensing:
            sl = lay.slices
            accel.fill_common_obs(state.pos, state.vel, graph.nb_idx, graph.nb_mask, graph.degree,
                                  flat, sl["velocity"].start, sl["neighbor_count"].start,
                                  sl["neighbor_rel_pos"].start, sl["neighbor_rel_vel"].start,
                                  sl["neighbor_mask"].start)
        else:
            gather = accel.gather_relative if graph.compiled else gather_relative
            rel = gather(np.concatenate([state.pos, state.vel], axis=-1), graph.nb_idx,
                         graph.nb_mask)
            d = self.params.dim
            obs["velocity"][...] = state.vel
            obs["neighbor_count"][...] = graph.degree[..., None].astype(float)
            obs["neighbor_rel_pos"][...] = self.faults.sensing(rel[..., :d], graph.nb_mask, rng)
            obs["neighbor_rel_vel"][...] = rel[..., d:]
            obs["neighbor_mask"][...] = graph.nb_mask
        for name, value in self.observe_extra(state, graph).items():
            obs[name][...] = value
        if self.unicycle:
            self._observe_heading(state, obs)
        return obs

    def _observe_heading(self, state: SwarmState, obs: ObsFields) -> None:
        """Fill ``heading``; with ``body_frame`` rotate the :attr:`vector_fields` in place
        (clipped to their bounds, which a rotated clipped vector may leave)."""
        h = heading_vectors(state.extras[HEADING_KEY])  # (B, N, 2)
        if not self.params.body_frame:
            obs["heading"][...] = h
            return
        obs["heading"][...] = (1.0, 0.0)
        lay = self.layout
        for f in lay.fields:
            if f.name not in self.vector_fields:
                continue
            view = obs[f.name]
            axes = h.reshape(h.shape[:2] + (1,) * (view.ndim - 3) + (2,))
            view[...] = np.clip(to_body_frame(view.astype(np.float64), axes), f.low, f.high)

    def metrics(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        """Swarm metrics ``{name: (B,)}``: cohesion radii, min distance, collisions, graph."""
        p = self.params
        alive = graph.alive_or_none
        out = cohesion_metrics(state.pos, alive)
        out["min_distance"] = graph.min_distance
        out["collisions"] = graph.collisions
        out["components"] = graph.components
        if p.compute_lambda2:
            out["lambda2"] = graph.lambda2
        out["alive"] = state.alive.sum(axis=-1)
        out.update(self.extra_metrics(state, graph))
        return out

    def weighted_reward(self, terms: Mapping[str, np.ndarray]) -> np.ndarray:
        """``Σ_term weight·term`` per robot ``(B, N)``."""
        w = self.params.reward_weights
        total = None
        for key, value in terms.items():
            part = w[key] * value
            total = part if total is None else total + part
        return total

    def reset(self, rng: np.random.Generator, batch: int,
              options: Mapping[str, Any] | None = None) -> tuple[SwarmState, LocalGraph, dict]:
        """Initial state, its graph and its observation fields."""
        state = self.initial_state(rng, batch, options)
        graph = self.perceive(state)
        return state, graph, self.observe(state, graph, rng)

    def step(self, state: SwarmState, actions: np.ndarray,
             rng: np.random.Generator | None = None) -> StepResult:
        """One synchronous step of all swarms: a pure function of ``(state, actions, rng)``.

        Args:
            state: current state (not modified).
            actions: actions ``(B, N, action_size)`` (motion part normalised to ``[-1, 1]``),
                already checked finite and inside :meth:`action_bounds` by the adapter.
            rng: generator for stochastic fault options (failures, noise); unused otherwise.
        """
        motion, extra = self.split_actions(actions)
        vel, turn_rate, saturated = self.command(state, motion)
        state, vel = self.faults.before_dynamics(state, vel, rng)
        saturated &= state.alive
        new = self.advance(state, vel)
        if turn_rate is not None:
            new = self.advance_heading(state, new, turn_rate)
        if extra is not None:
            new = self.apply_extra_actions(new, extra)
        new = self.faults.after_dynamics(state, new, vel)
        graph = self.perceive(new)
        terms = self.reward_terms(new, graph, vel)
        cost_terms = self.cost_terms(new, graph)
        new = self.track_success(new, graph, cost_terms)
        cost = sum(cost_terms.values()) if cost_terms else np.zeros(new.alive.shape)

        def metrics():
            out = self.metrics(new, graph)
            out["saturation_fraction"] = (saturated.sum(axis=-1)
                                          / np.maximum(new.alive.sum(axis=-1), 1))
            return out

        return StepResult(state=new, obs=self.observe(new, graph, rng),
                          reward=self.weighted_reward(terms), terms=terms,
                          terminated=self.terminations(new, graph),
                          metrics=LazyMetrics(metrics), saturated=saturated, graph=graph,
                          cost=cost, cost_terms=cost_terms, success=self.success(new))
