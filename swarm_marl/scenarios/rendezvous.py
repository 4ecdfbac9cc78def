"""Rendezvous by average consensus over a directed graph (thesis Ch. 5; docs/theory.md §5, §10.8-10, §11.6).

Description
-----------
``n_agents`` kinematic robots (ẋ_i = u_i) must meet at the average of their initial positions
x̄⁰ = (1/n) Σ_j x_j⁰ (``target="positions"``), or agree on the average of a per-robot
measurement drawn at reset (``target="measurement"``). They talk over a **directed, weighted
communication graph**: ``A[i, j] = a_ij > 0`` iff robot i receives from robot j (theory §5.1.1,
§10.8). Robot i hears robot j when ``||x_i - x_j|| <= R_j`` (``link_model="range"``), R_j being
j's own transmission range, so heterogeneous ranges make links one-way (theory §11.6); with
``link_model="path_loss"`` it hears j when a log-distance path-loss RSSI with log-normal
shadowing (one draw per directed link, at reset) reaches the receiver sensitivity (thesis §6.2);
robot j's transmit power is set so that its nominal (unshadowed) range is R_j. Optionally every
directed link is dropped independently each round with probability ``packet_loss``, and every
message spends ``message_delay`` extra rounds in transit.

By default the graph is fixed from the initial positions (``comm_topology="fixed"``), as
Chapter 5 assumes (A5.1: G fixed during the run), so robots may move without changing who
hears whom; ``comm_topology="position"`` recomputes it from the positions after every step
(the exactness of the consensus then no longer holds). Each step is one synchronous broadcast
round (A5.2): every robot's action carries a message that its out-neighbours read in their
next observation (D = ``message_delay`` rounds later still when D > 0), together with the
weights ``a_ij`` of the links it came over. A robot knows
only its **incoming** links (A5.5), its own index and n (A5.3). The analytic baseline
``consensus_rendezvous`` (:mod:`baselines.rendezvous`) runs the left-eigenvector estimation,
the finite-time strong-connectivity verification and the corrected average consensus of
theory §5.2-§5.3 through this channel and drives every robot to x̄⁰.

Action space
------------
``Box(low, high, (action_size,), float32)`` per agent, the concatenation of

=================  ==========  ======================  ==========================================
block              size        bounds                  meaning
=================  ==========  ======================  ==========================================
motion             d           [-1, 1]                 velocity command, scaled by ``max_speed``
                                                       and saturated by ``saturation``
estimate           m           ``measurement_range``   the robot's current estimate of the
                                                       average (only for ``target="measurement"``)
message            S           ±``message_bound``      broadcast to the out-neighbours; **not**
                                                       saturated (the env clips it to the bounds)
=================  ==========  ======================  ==========================================

With ``dynamics="unicycle"`` (``dim=2``) the motion block is ``(a_v, a_ω)``: forward speed and
turn rate (:mod:`swarm_marl.core.dynamics`), and the observation gains the world-frame
``heading`` (2,) = ``(cos θ, sin θ)`` after ``velocity``. ``body_frame`` is not offered: the
robots agree on a point of the world frame, so their observation (own position, initial value,
messages) is world-frame by nature.

with S = ``message_size`` (default :func:`swarm_marl.core.comm.consensus_message_size` =
3n + 2m + 1, the layout
the baseline uses: ``[z_hi (n) | z_lo (n) | x_hi (m) | x_lo (m) | sigma (n) | flag (1)]``; see
:mod:`baselines.rendezvous`) and m = d (positions) or ``measurement_dim``.

Observation space
-----------------
A flat ``Box`` (float32, finite bounds); ``env.observation_layout`` gives the slices
(K = ``max_neighbors``, K_in = ``max_in_neighbors``, P = ``position_bound``,
M = ``message_bound``, w̄ = the largest link weight):

=====================  ============  =================  =================================================
field                  shape         bounds             meaning
=====================  ============  =================  =================================================
``velocity``           (d,)          [-k, k]            own velocity applied in the last step
``position``           (d,)          [-P, P]            own position x_i in the world frame
``robot_id``           (n,)          [0, 1]             one-hot of the own index i (A5.3)
``own_value``          (m,)          [-P, P] or range   x_i⁰: own initial position, or own measurement
``round``              (1,)          [0, 2^24]          communication round k = steps since reset
``messages``           (K_in, S)     [-M, M]            messages broadcast in round k - 1 - D by the
                                                        in-neighbours heard (largest a_ij first, ties
                                                        by lower sender index); 0 in empty slots
``message_weights``    (K_in,)       [0, w̄]             a_ij of the links those messages came over
``message_mask``       (K_in,)       [0, 1]             1 for a filled slot, 0 for an empty one
``neighbor_count``     (1,)          [0, n-1]           number of robots within r (proximity sensing)
``neighbor_rel_pos``   (K, d)        [-r, r]            x_j - x_i of the K nearest visible robots
``neighbor_rel_vel``   (K, d)        [-2k, 2k]          v_j - v_i for the same slots
``neighbor_mask``      (K,)          [0, 1]             1 for a filled slot, 0 for an empty one
=====================  ============  =================  =================================================

At reset no message has been sent yet: the message slots are empty (and stay empty for the
first D rounds when ``message_delay`` is D). With fewer slots than
in-neighbours (K_in < in-degree) the K_in heaviest links are shown and the rest are lost for
that round. Observations are float32, so sampled initial positions, measurements and link
weights are rounded to float32 at reset: the observation carries them exactly. (Given
``initial_positions`` are kept as they are.) A float32 message slot holds 24 mantissa bits;
the baseline sends every real number as a pair ``hi = fl32(v)``, ``lo = fl32(v - hi)``.

Rewards
-------
Per robot, ``Σ_term reward_weights[term] · term`` with (defaults in brackets), where p_i is
the position (``target="positions"``) or the reported estimate (``target="measurement"``)
and ℓ the scale ``init_spread·sqrt(d)`` (positions) or ``(high - low)·sqrt(m)``:

* ``distance_to_target`` [1.0]: ``-||p_i - x̄⁰|| / ℓ``.
* ``disagreement`` [0.5]: ``-||p_i - mean_j p_j|| / ℓ`` (mean over the alive robots).
* ``effort`` [0.05]: ``-||v||² / k²``.
* ``collision`` [0.0]: minus the number of visible neighbours closer than
  ``collision_distance``. Off by default: a rendezvous brings point robots to one point.

Swarm metrics add to the common ones: ``consensus_error`` (max_i ||p_i - x̄⁰||),
``disagreement`` (max_i ||p_i - mean_j p_j||), ``strongly_connected`` (1 if the nominal
communication digraph is strongly connected, else 0), ``comm_links`` (directed links of
that digraph) and ``delivered_links`` (links delivered in the last round, after packet loss).

Safety cost and success
-----------------------
Kept out of the reward (docs/theory.md §7.7). Meeting at one point is the task, so robots
closing in on each other are **not** a violation: the **cost** per robot and step is
``arena``, 1 while the robot is outside the arena ``[-A, A]^d`` (A = ``arena_half_width``,
default twice the start box's half-side); ``env.costs``, ``env.cost_terms``. An episode
**succeeds** (``env.success``) when, over each of its last ``success_window`` steps (default:
the last tenth), the swarm paid no cost and both the consensus error and the disagreement were
at most ``consensus_tolerance``·ℓ (default 0.05 ℓ).

Starting state
--------------
Positions uniform in ``[-s, s]^d`` (``s = init_spread``, default scaled with n as in
``aggregation``), transmission ranges ``R_j ~ U(transmission_range)`` (default
``(2r/3, 4r/3)``, so the start looks the same at every visibility radius r; or
``transmission_ranges``), link weights ``a_ij ~ U(weight_range)`` per ordered pair, shadowing
``N(0, shadowing_std_db²)`` per ordered pair (``path_loss``) and measurements
``U(measurement_range)`` (``target="measurement"``), all resampled until the communication
digraph is strongly connected (``require_strongly_connected=True``; up to
``max_init_tries``, then a clear error). ``connected_start`` (the proximity graph of radius
r) is off by default. Zero velocities; no message in flight.

Episode end
-----------
No termination; truncation after ``max_cycles`` steps (default 500).

Arguments
---------
All :class:`~swarm_marl.scenarios.base.ScenarioParams` fields (``connected_start`` defaults
to False here), plus (see :class:`RendezvousParams`)

* ``target="positions"``, ``measurement_dim=1``, ``measurement_range=(0, 10)``,
  ``measurements=None``: what is averaged;
* ``comm_topology="fixed"``, ``link_model="range"``, ``transmission_range=None``
  (``(2r/3, 4r/3)``: (2, 4) at the default r = 3),
  ``transmission_ranges=None``, ``shadowing_std_db=4``, ``path_loss_exponent=3``,
  ``weight_range=(0.1, 1)``, ``adjacency=None``, ``packet_loss=0``,
  ``require_strongly_connected=True``: the communication digraph;
* ``message_delay=0``: D, rounds a message spends in transit on top of the one-round
  delivery: a message broadcast at round k is observed at round k + 1 + D, over the links and
  the packet-loss draws of that delivery round (sender alive when it broadcast, receiver
  alive at delivery). The state keeps a ring buffer of the last D + 1 broadcasts. The
  Chapter 5 estimators assume synchronous rounds (D = 0); see :mod:`baselines.rendezvous`
  for what delay does to them;
* ``message_size=None`` (3n + 2m + 1), ``message_bound=1e6``, ``max_in_neighbors=None``
  (n - 1), ``position_bound=None`` (``max(1e3, 100 · init spread)``): the message channel
  and the observation bounds.

Version history
---------------
* v0: initial release.
* v0 (additive): the safety cost, the success criterion, ``success_window``,
  ``arena_half_width`` and ``consensus_tolerance``. No default, reward or termination changed,
  so the version stays 0.
* v0 (additive): ``message_delay`` (communication delay). Its default 0 keeps the earlier
  behaviour bit for bit, so the version stays 0.
* v0 (additive): ``dynamics="unicycle"`` (actions (v, ω), the ``heading`` field,
  ``max_turn_rate``, ``reverse``; theory §11.8). The default ``dynamics="single_integrator"``
  keeps the layout and the trajectories bit for bit, so the version stays 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

from swarm_marl.core import comm, safety
from swarm_marl.core import rewards as R
from swarm_marl.core._validate import check_array, check_choice, check_int, check_real
from swarm_marl.core.context import LocalGraph
from swarm_marl.scenarios.base import ObsField, Scenario, ScenarioParams, SwarmState
from swarm_marl.scenarios.registry import register

__all__ = [
    "COMM_TOPOLOGIES",
    "LEARNER_MESSAGE_BOUND",
    "LINK_MODELS",
    "ROUND_CAP",
    "TARGETS",
    "Rendezvous",
    "RendezvousParams",
]

TARGETS = ("positions", "measurement")
COMM_TOPOLOGIES = ("fixed", "position")
LINK_MODELS = ("range", "path_loss")

#: ``message_bound`` for learners whose policies squash their actions into the action bounds
#: (a tanh-Gaussian, as BenchMARL's algorithms use): with the default bound (1e6, room for the
#: consensus law's swelling values) such a policy broadcasts messages of ~1e5-1e6, which the
#: receivers observe, and a GNN's attention overflows to NaN; with 10 the messages are on the
#: scale of the other observations, and ``consensus_rendezvous`` keeps its returns (its messages
#: stay within ±10 at n = 10, 30, 100). It is :attr:`Rendezvous.LEARNER_PARAMS`, which
#: BenchMARL's ``SwarmTask.RENDEZVOUS`` and the benchmark card apply.
LEARNER_MESSAGE_BOUND = 10.0

#: upper bound of the ``round`` observation (float32 holds every integer up to 2^24)
ROUND_CAP = float(2**24)

_FLOAT32_SAFE = 1e30
_FLOAT32_TINY = float(np.finfo(np.float32).tiny)
#: smallest distance normalisation ℓ (``target="positions"``) that keeps the rewards finite
_MIN_SCALE = 1e-9


def _default_transmission_range(visibility_radius: float) -> tuple[float, float]:
    """``transmission_range=None``: ``(2r/3, 4r/3)``, which straddles the visibility radius r
    (mean r), so that the start's density of links, like the default ``init_spread``, is the
    same at every r; ``(2, 4)`` at the default r = 3."""
    r = visibility_radius
    return (2.0 * r / 3.0, 4.0 * r / 3.0)


def _round32(x: np.ndarray) -> np.ndarray:
    """Nearest float32-representable values, as float64."""
    return np.asarray(x, np.float64).astype(np.float32).astype(np.float64)


# ---------------------------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------------------------
def _check_pair(name: str, value: Any, *, positive: bool) -> tuple[float, float]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}") from None
    if positive:
        lo = check_real(f"{name}[0]", lo, low=0.0, low_open=True)
    else:
        lo = check_real(f"{name}[0]", lo)
    hi = check_real(f"{name}[1]", hi, low=lo)
    return (lo, hi)


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {value!r}")
    return bool(value)


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RendezvousParams(ScenarioParams):
    """Parameters of ``rendezvous``: the common ones plus the communication model.

    Args:
        target: ``"positions"`` (meet at the average of the initial positions) or
            ``"measurement"`` (agree on the average of a per-robot measurement).
        measurement_dim: m, length of the measurement vector (>= 1; ``"measurement"`` only).
        measurement_range: (low, high), low < high, inside ±1e30 (float32 observations), of
            the uniform measurements; also the bounds of the ``estimate`` action and of
            ``own_value`` (theory §8 S6 uses U(0, 10)).
        measurements: fixed measurements ``(n,)`` or ``(n, m)`` instead of random draws.
        comm_topology: ``"fixed"`` (graph from the initial positions, A5.1; default) or
            ``"position"`` (recomputed after every step).
        link_model: ``"range"`` (i hears j iff ``||x_i - x_j|| <= R_j``) or ``"path_loss"``
            (log-distance RSSI with per-link shadowing, nominal range R_j).
        transmission_range: (low, high), 0 < low <= high, of the uniform ranges R_j drawn
            per robot at reset. ``None`` (default) gives ``(2r/3, 4r/3)`` for the visibility
            radius r, which straddles r: (2, 4) at the default r = 3, and the same start,
            scaled, at any r (the default ``init_spread`` scales with r too). The resolved
            pair is stored; :meth:`replace` works it out again when only
            ``visibility_radius`` changes.
        transmission_ranges: fixed ranges ``(n,)`` (each finite and > 0) instead of draws.
        shadowing_std_db: standard deviation of the log-normal shadowing in dB (>= 0).
        path_loss_exponent: path-loss exponent (> 0).
        weight_range: (low, high), 0 < low <= high, of the uniform link weights a_ij drawn
            per ordered pair at reset (theory §8 S6: U(0.1, 1)); inside [1.2e-38, 1e30] so that
            the float32 rounding keeps them positive and finite.
        adjacency: a fixed weighted adjacency ``(n, n)`` (``A[i, j] > 0`` iff i hears j,
            zero diagonal), e.g. from :func:`swarm_marl.core.comm.ring_with_chords`; overrides
            the link model and needs ``comm_topology="fixed"``. Rounded to float32.
        packet_loss: probability in [0, 1] that a directed link drops a round's message.
        message_delay: D, extra rounds a message spends in transit (integer in
            [0, max_cycles - 1]; default 0, the synchronous rounds of A5.2): a message
            broadcast at round k is observed at round k + 1 + D, over the links (and the
            packet-loss draws) of that delivery round, if its sender was alive when it
            broadcast and the receiver is alive at delivery. With ``D >= max_cycles`` nothing
            would arrive within an episode, so such values are refused.
        require_strongly_connected: resample the start until the communication digraph is
            strongly connected (set False to test the verification on other graphs).
        message_size: S, floats per broadcast message (>= 1); ``None`` gives
            :func:`swarm_marl.core.comm.consensus_message_size` (3n + 2m + 1, what the
            baseline needs).
        message_bound: M, bound of the message actions and observations (> 0, <= 1e30).
            The corrected consensus value swells while z_ii is small (theory §5.3); on the
            default graphs it stays below ~1e2, the default 1e6 leaves a wide margin.
        max_in_neighbors: K_in message slots (0 <= K_in <= n - 1); ``None`` gives n - 1.
            The observation holds K_in·S ≈ 3n·K_in message floats; for large n lower it to the
            largest in-degree expected (links beyond K_in are lost for that round, which
            breaks the exactness of the baseline if it happens).
        position_bound: P, bound of the ``position`` observation (> init spread); ``None``
            (default) gives ``max(1e3, 100 · init spread)`` (1e3 unless the start is wider
            than 20 m, e.g. with a large ``visibility_radius``). With
            ``target="positions"`` the normalisation ℓ = init spread·sqrt(d) of the distance
            rewards must be >= 1e-9.
        arena_half_width: A, half-side of the arena ``[-A, A]^d`` (> init spread) whose exit
            is the ``arena`` safety cost; ``None`` gives twice the init spread.
        consensus_tolerance: the success criterion's bound on the consensus error and the
            disagreement, as a fraction of ℓ (> 0).
    """

    connected_start: bool = False
    target: str = "positions"
    measurement_dim: int = 1
    measurement_range: tuple[float, float] = (0.0, 10.0)
    measurements: Any = None
    comm_topology: str = "fixed"
    link_model: str = "range"
    transmission_range: tuple[float, float] | None = None
    transmission_ranges: Any = None
    shadowing_std_db: float = 4.0
    path_loss_exponent: float = 3.0
    weight_range: tuple[float, float] = (0.1, 1.0)
    adjacency: Any = None
    packet_loss: float = 0.0
    message_delay: int = 0
    require_strongly_connected: bool = True
    message_size: int | None = None
    message_bound: float = 1e6
    max_in_neighbors: int | None = None
    position_bound: float | None = None
    arena_half_width: float | None = None
    consensus_tolerance: float = 0.05

    DEFAULT_REWARD_WEIGHTS = {"distance_to_target": 1.0, "disagreement": 0.5, "effort": 0.05,
                              "collision": 0.0}

    NO_BODY_FRAME: ClassVar[str] = (
        "the robots agree on a point of the world frame (their observation holds the own "
        "position, the initial value and consensus messages in world coordinates), so it has "
        "no rotation-invariant form; use body_frame=False (the heading field then gives the "
        "world-frame heading)")

    def __post_init__(self) -> None:
        super().__post_init__()
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        n = self.n_agents
        check_choice("target", self.target, TARGETS)
        check_choice("comm_topology", self.comm_topology, COMM_TOPOLOGIES)
        check_choice("link_model", self.link_model, LINK_MODELS)
        s("measurement_dim", check_int("measurement_dim", self.measurement_dim, low=1))
        lo, hi = _check_pair("measurement_range", self.measurement_range, positive=False)
        if max(abs(lo), abs(hi)) > _FLOAT32_SAFE:
            raise ValueError(f"measurement_range must lie inside [-{_FLOAT32_SAFE:g}, "
                             f"{_FLOAT32_SAFE:g}] (observations are float32), got "
                             f"{self.measurement_range!r}")
        if not hi > lo:
            raise ValueError(f"measurement_range must have low < high, got {self.measurement_range!r}")
        s("measurement_range", (lo, hi))
        if self.measurements is not None:
            m = self.measurement_dim
            vals = check_array("measurements", self.measurements)
            if vals.shape == (n,) and m == 1:
                vals = vals[:, None]
            if vals.shape != (n, m):
                raise ValueError(f"measurements must have shape ({n}, {m}) (or ({n},) when "
                                 f"measurement_dim=1), got {vals.shape}")
            if vals.min() < lo or vals.max() > hi:
                raise ValueError(f"measurements must lie inside measurement_range={(lo, hi)}, got "
                                 f"values in [{vals.min():g}, {vals.max():g}]")
            s("measurements", tuple(tuple(float(v) for v in row) for row in _round32(vals)))
        if self.transmission_range is None:
            s("transmission_range", self._derived("transmission_range"))
        s("transmission_range", _check_pair("transmission_range", self.transmission_range,
                                            positive=True))
        if self.transmission_ranges is not None:
            rr = check_array("transmission_ranges", self.transmission_ranges, shape=(n,))
            if np.any(rr <= 0):
                raise ValueError(f"transmission_ranges must all be > 0 (finite), got min {rr.min():g}")
            s("transmission_ranges", tuple(float(v) for v in rr))
        s("shadowing_std_db", check_real("shadowing_std_db", self.shadowing_std_db, low=0.0))
        s("path_loss_exponent", check_real("path_loss_exponent", self.path_loss_exponent,
                                           low=0.0, low_open=True))
        wlo, whi = _check_pair("weight_range", self.weight_range, positive=True)
        if wlo < _FLOAT32_TINY or whi > _FLOAT32_SAFE:
            raise ValueError(f"weight_range must lie inside [{_FLOAT32_TINY:.4g}, "
                             f"{_FLOAT32_SAFE:g}] (link weights are rounded to float32, where a "
                             f"smaller weight would vanish and a larger one overflow), got "
                             f"{self.weight_range!r}")
        s("weight_range", (wlo, whi))
        if self.adjacency is not None:
            adj = check_array("adjacency", self.adjacency, shape=(n, n))
            try:
                adj = comm.validate_adjacency(_round32(adj), "adjacency")
            except ValueError as err:
                raise ValueError(str(err)) from None
            if self.comm_topology != "fixed":
                raise ValueError("adjacency (a given graph) needs comm_topology='fixed', got "
                                 f"{self.comm_topology!r}")
            s("adjacency", tuple(tuple(float(v) for v in row) for row in adj))
        s("packet_loss", check_real("packet_loss", self.packet_loss, low=0.0, high=1.0))
        s("message_delay", check_int("message_delay", self.message_delay, low=0,
                                     high=self.max_cycles - 1))
        s("require_strongly_connected", _check_bool("require_strongly_connected",
                                                    self.require_strongly_connected))
        if self.adjacency is not None and self.require_strongly_connected and \
                not comm.is_strongly_connected(np.asarray(self.adjacency)):
            raise ValueError("adjacency is not strongly connected while "
                             "require_strongly_connected=True (set it to False to run on it)")
        if self.message_size is None:
            s("message_size", comm.consensus_message_size(n, self.value_dim))
        else:
            s("message_size", check_int("message_size", self.message_size, low=1))
        s("message_bound", check_real("message_bound", self.message_bound, low=0.0,
                                      high=_FLOAT32_SAFE, low_open=True))
        if self.max_in_neighbors is None:
            s("max_in_neighbors", max(n - 1, 0))
        else:
            s("max_in_neighbors", check_int("max_in_neighbors", self.max_in_neighbors, low=0,
                                            high=max(n - 1, 0)))
        for name in ("position_bound", "arena_half_width"):  # both must hold the start box
            if getattr(self, name) is None:
                s(name, self._derived(name))
            s(name, check_real(name, getattr(self, name), low=0.0, high=_FLOAT32_SAFE,
                               low_open=True))
            if getattr(self, name) <= self.spread:
                raise ValueError(f"{name} must exceed the init spread {self.spread:.4g}, got "
                                 f"{getattr(self, name):g}")
        s("consensus_tolerance", check_real("consensus_tolerance", self.consensus_tolerance,
                                            low=0.0, low_open=True))
        if self.target == "positions" and not self.value_scale >= _MIN_SCALE:
            raise ValueError(f"the distance rewards are normalised by init spread·sqrt(dim) = "
                             f"{self.value_scale:.4g}, which must be >= {_MIN_SCALE:g}: set "
                             f"init_spread (its default scales with visibility_radius="
                             f"{self.visibility_radius:g})")

    #: fields whose ``None`` default is derived from other fields, and those fields
    DERIVED: ClassVar[dict[str, tuple[str, ...]]] = {
        "transmission_range": ("visibility_radius",),
        "position_bound": ("n_agents", "dim", "visibility_radius", "init_spread"),
        "arena_half_width": ("n_agents", "dim", "visibility_radius", "init_spread"),
    }

    def _derived(self, name: str) -> Any:
        """The value a ``None`` of the derived field ``name`` resolves to."""
        if name == "transmission_range":
            return _default_transmission_range(self.visibility_radius)
        if name == "arena_half_width":
            return 2.0 * self.spread
        return max(1e3, 100.0 * self.spread)

    def is_derived(self, name: str) -> bool:
        """Whether the field ``name`` holds its derived default (see :data:`DERIVED`)."""
        return getattr(self, name) == self._derived(name)

    def replace(self, **changes: Any) -> "RendezvousParams":
        """A copy with some fields changed (validated again); a derived default
        (``transmission_range``, ``position_bound``) is worked out again when a field it
        derives from changes (unless it is given too)."""
        for name, sources in self.DERIVED.items():
            if name not in changes and any(k in changes for k in sources) and \
                    self.is_derived(name):
                changes = dict(changes, **{name: None})
        return super().replace(**changes)

    @property
    def value_dim(self) -> int:
        """m: length of the averaged value (``dim`` for positions, ``measurement_dim`` otherwise)."""
        return self.dim if self.target == "positions" else self.measurement_dim

    @property
    def max_weight(self) -> float:
        """Largest possible link weight (bound of ``message_weights``)."""
        if self.adjacency is not None:
            return max(max(max(row) for row in self.adjacency), 1.0)
        return self.weight_range[1]

    @property
    def value_bounds(self) -> tuple[float, float]:
        """Bounds of ``own_value`` (and of the ``estimate`` action)."""
        if self.target == "positions":
            return (-self.position_bound, self.position_bound)
        return self.measurement_range

    @property
    def value_scale(self) -> float:
        """ℓ, the normalisation of the distance terms."""
        if self.target == "positions":
            return self.spread * math.sqrt(self.dim)
        lo, hi = self.measurement_range
        return (hi - lo) * math.sqrt(self.measurement_dim)


# ---------------------------------------------------------------------------------------------
# the scenario
# ---------------------------------------------------------------------------------------------
@register
class Rendezvous(Scenario):
    """Rendezvous by consensus over a directed communication graph (see the module docstring)."""

    name = "rendezvous"
    version = 0
    Params = RendezvousParams
    REFERENCE_LAW = "consensus_rendezvous"
    LEARNER_PARAMS = {"message_bound": LEARNER_MESSAGE_BOUND}
    # meeting at one point is the task: robots closing in on each other are not a violation
    COST_COMPONENTS = {
        "arena": "1 while the robot is outside the arena ``[-A, A]^d`` (A = ``arena_half_width``)"}
    SUCCESS_DOC = ("over the last ``success_window`` steps zero cost, and the consensus error "
                   "max_i ||p_i - x̄⁰|| and the disagreement max_i ||p_i - mean_j p_j|| at most "
                   "``consensus_tolerance``·ℓ")

    def cost_terms(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        p = self.params
        out = safety.outside_box(state.pos, np.zeros(p.dim), p.arena_half_width, state.alive)
        return {"arena": out.astype(float)}

    def task_done(self, state: SwarmState, graph: LocalGraph) -> np.ndarray:
        err, dis = self._errors(state)
        alive = state.alive
        tol = self.params.consensus_tolerance * self.params.value_scale
        return (~(alive & ((err > tol) | (dis > tol))).any(axis=-1)) & alive.any(axis=-1)

    # -- actions --------------------------------------------------------------------------
    @property
    def action_size(self) -> int:
        p = self.params
        est = p.measurement_dim if p.target == "measurement" else 0
        return p.dim + est + p.message_size

    def action_slices(self) -> dict[str, slice]:
        """Slices of one action: ``motion``, ``estimate`` (measurement only), ``message``."""
        p = self.params
        d = p.dim
        out = {"motion": slice(0, d)}
        if p.target == "measurement":
            out["estimate"] = slice(d, d + p.measurement_dim)
        start = out.get("estimate", out["motion"]).stop
        out["message"] = slice(start, start + p.message_size)
        return out

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        lo = np.empty(self.action_size, np.float32)
        hi = np.empty(self.action_size, np.float32)
        sl = self.action_slices()
        lo[sl["motion"]], hi[sl["motion"]] = -1.0, 1.0
        if "estimate" in sl:
            lo[sl["estimate"]], hi[sl["estimate"]] = p.measurement_range
        lo[sl["message"]], hi[sl["message"]] = -p.message_bound, p.message_bound
        return lo, hi

    def split_actions(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``(motion, [estimate | message])``. At the scenario level a motion-only action
        (``dim`` components) is also accepted: a silent round (no message sent, the estimate
        kept); the env adapter always requires the full ``action_size``."""
        d = self.params.dim
        size = actions.shape[-1]
        if size == d:
            return actions, None
        if size != self.action_size:
            raise ValueError(f"rendezvous actions must have {self.action_size} components "
                             f"(motion {d} + estimate + message) or {d} (motion only), got "
                             f"{size}")
        return actions[..., :d], actions[..., d:]

    # -- observation layout ---------------------------------------------------------------
    def extra_fields(self) -> list[ObsField]:
        p = self.params
        n, d, m, k, s = p.n_agents, p.dim, p.value_dim, p.max_in_neighbors, p.message_size
        pb, mb = p.position_bound, p.message_bound
        vlo, vhi = p.value_bounds
        own = ("own initial position x_i^0" if p.target == "positions"
               else "own measurement x_i^0")
        return [
            ObsField("position", (d,), -pb, pb, "own position x_i in the world frame"),
            ObsField("robot_id", (n,), 0.0, 1.0, "one-hot of the own index i (A5.3)"),
            ObsField("own_value", (m,), vlo, vhi, own),
            ObsField("round", (1,), 0.0, ROUND_CAP, "communication round k = steps since reset"),
            ObsField("messages", (k, s), -mb, mb,
                     "messages of the in-neighbours heard in the last round, heaviest link first"),
            ObsField("message_weights", (k,), 0.0, p.max_weight,
                     "a_ij of the links those messages came over"),
            ObsField("message_mask", (k,), 0.0, 1.0, "1 for a filled slot, 0 for an empty one"),
        ]

    # -- communication graph ---------------------------------------------------------------
    def _draw_links(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        """Per-swarm ranges, link weights and shadowing (drawn at reset)."""
        p = self.params
        n = p.n_agents
        if p.transmission_ranges is not None:
            ranges = np.broadcast_to(np.asarray(p.transmission_ranges), (batch, n)).copy()
        else:
            ranges = rng.uniform(*p.transmission_range, size=(batch, n))
        weights = _round32(rng.uniform(*p.weight_range, size=(batch, n, n)))
        weights[:, np.arange(n), np.arange(n)] = 0.0
        if p.link_model == "path_loss" and p.shadowing_std_db > 0:
            shadowing = rng.normal(0.0, p.shadowing_std_db, size=(batch, n, n))
        else:
            shadowing = np.zeros((batch, n, n))
        return {"ranges": ranges, "link_weights": weights, "shadowing": shadowing}

    def comm_adjacency(self, pos: np.ndarray, links: Mapping[str, np.ndarray]) -> np.ndarray:
        """Nominal weighted adjacency ``(B, N, N)`` of the positions ``pos`` (theory §11.6).

        Args:
            pos: positions ``(B, N, d)``.
            links: ``ranges (B, N)``, ``link_weights (B, N, N)``, ``shadowing (B, N, N)``.
        """
        p = self.params
        if p.adjacency is not None:
            return np.broadcast_to(np.asarray(p.adjacency), pos.shape[:1] + (p.n_agents,) * 2).copy()
        ranges, weights = links["ranges"], links["link_weights"]
        if p.link_model == "range":
            return comm.range_adjacency(pos, ranges, weights)
        # each sender's power gives it the nominal range R_j; the shadowing drawn at reset
        # stays with its link for the episode
        d0 = comm.NEAR_FIELD_DISTANCE
        tx = comm.tx_power_for_range(ranges, p.path_loss_exponent, reference_distance=d0)
        return comm.path_loss_adjacency(pos, None, tx_power_dbm=tx,
                                        path_loss_exponent=p.path_loss_exponent,
                                        reference_distance=d0, weights=weights,
                                        shadowing=links["shadowing"])

    def _start_scales(self) -> str:
        """The ranges and the spread of the start, saying which ones were derived."""
        p = self.params
        r = p.visibility_radius
        if p.transmission_ranges is not None:
            ranges = f"transmission_ranges in [{min(p.transmission_ranges):.3g}, " \
                     f"{max(p.transmission_ranges):.3g}]"
        else:
            lo, hi = p.transmission_range
            ranges = f"transmission_range=({lo:.3g}, {hi:.3g})"
            if p.is_derived("transmission_range"):
                ranges += f" (derived: 2r/3, 4r/3 for visibility_radius={r:g})"
        spread = f"init_spread={p.spread:.3g}"
        if p.init_spread is None:
            spread += f" (derived from n_agents={p.n_agents}, visibility_radius={r:g})"
        shadow = (f", shadowing_std_db={p.shadowing_std_db:g}" if p.link_model == "path_loss"
                  else "")
        return f"{ranges}, {spread}{shadow}"

    def _deterministic_graph(self, positions_given: bool) -> bool:
        p = self.params
        if p.adjacency is not None:
            return True
        random_links = (p.transmission_ranges is None
                        or (p.link_model == "path_loss" and p.shadowing_std_db > 0))
        return positions_given and not random_links

    # -- hooks ----------------------------------------------------------------------------
    def sample_positions(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        """Base uniform start, rounded to float32 (so ``own_value`` carries it exactly)."""
        return _round32(super().sample_positions(rng, batch))

    def initial_state(self, rng: np.random.Generator, batch: int,
                      options: Mapping[str, Any] | None = None) -> SwarmState:
        """Base start plus the communication draws, resampled until strongly connected."""
        p = self.params
        n = p.n_agents
        state = super().initial_state(rng, batch, options)
        given = (options or {}).get("initial_positions") is not None
        links = self._draw_links(rng, batch)
        adj = self.comm_adjacency(state.pos, links)
        sc = comm.is_strongly_connected(adj)
        if p.require_strongly_connected and not sc.all():
            if self._deterministic_graph(given):
                raise ValueError("the communication digraph of the given start is not strongly "
                                 "connected while require_strongly_connected=True: change "
                                 "initial_positions or transmission_ranges, or set "
                                 "require_strongly_connected=False")
            for _ in range(p.max_init_tries):
                bad = ~sc
                if not bad.any():
                    break
                nb = int(bad.sum())
                if not given:
                    state.pos[bad] = self.sample_positions(rng, nb)
                fresh = self._draw_links(rng, nb)
                for key, value in fresh.items():
                    links[key][bad] = value
                adj[bad] = self.comm_adjacency(state.pos[bad], fresh)
                sc[bad] = comm.is_strongly_connected(adj[bad])
            if not sc.all():
                raise ValueError(
                    f"could not sample a strongly connected communication digraph in "
                    f"max_init_tries={p.max_init_tries} tries with {self._start_scales()}: "
                    "raise the ranges, lower init_spread, raise max_init_tries, or set "
                    "require_strongly_connected=False")
        extras = dict(state.extras)
        extras.update(links)
        m = p.value_dim
        if p.target == "positions":
            values = state.pos.copy()
        elif p.measurements is not None:
            values = np.broadcast_to(np.asarray(p.measurements), (batch, n, m)).copy()
        else:
            values = _round32(rng.uniform(*p.measurement_range, size=(batch, n, m)))
        extras["initial_values"] = values
        extras["target"] = values.mean(axis=1)
        if p.target == "measurement":
            extras["estimate"] = values.copy()
        extras["adjacency"] = adj
        extras["strongly_connected"] = sc
        extras["delivered"] = np.zeros((batch, n, n))
        extras["outbox"] = np.zeros((batch, n, p.message_size))
        if p.message_delay > 0:
            # ring of the last D + 1 broadcasts: round k's in slot k % (D + 1), which is read
            # (delivered) at round k + 1 + D and overwritten by that round's broadcast
            ring = p.message_delay + 1
            extras["message_ring"] = np.zeros((batch, ring, n, p.message_size))
            extras["sent_ring"] = np.zeros((batch, ring, n), bool)
        extras["link_seed"] = rng.integers(0, 2**63, size=batch, dtype=np.int64).astype(np.uint64)
        state.extras = extras
        return state

    def advance(self, state: SwarmState, vel: np.ndarray) -> SwarmState:
        """x' = u; with ``comm_topology="position"`` the digraph follows the new positions.

        The message buffers are cleared: :meth:`apply_extra_actions` fills them with this
        round's broadcasts. With ``message_delay`` D > 0 the messages broadcast D rounds
        before this one are delivered here (so they arrive in a silent round too) and this
        round's ring slot is cleared.
        """
        p = self.params
        new = super().advance(state, vel)
        extras = dict(state.extras)
        if p.comm_topology == "position":
            adj = self.comm_adjacency(new.pos, extras)
            extras["adjacency"] = adj
            extras["strongly_connected"] = comm.is_strongly_connected(adj)
        extras["outbox"] = np.zeros_like(extras["outbox"])
        if p.message_delay == 0:
            extras["delivered"] = np.zeros_like(extras["delivered"])
            return SwarmState(new.pos, new.vel, new.alive, new.t, extras)
        ring = p.message_delay + 1
        rows = np.arange(new.t.shape[0])
        # the broadcasts of round t - 1 - D (slot t % ring; never written before round D)
        sent = extras["sent_ring"][rows, new.t % ring]
        extras["delivered"] = self._deliver(extras, sent, new.alive, new.t)
        # this round's broadcasts (round t - 1) go to slot (t - 1) % ring
        slot = (new.t - 1) % ring
        msgs = extras["message_ring"].copy()
        sent_ring = extras["sent_ring"].copy()
        msgs[rows, slot] = 0.0
        sent_ring[rows, slot] = False
        extras["message_ring"], extras["sent_ring"] = msgs, sent_ring
        return SwarmState(new.pos, new.vel, new.alive, new.t, extras)

    def _deliver(self, extras: Mapping[str, np.ndarray], sent: np.ndarray, alive: np.ndarray,
                 t: np.ndarray) -> np.ndarray:
        """Weights ``(B, N, N)`` of the links that deliver at round ``t``: the link exists,
        the sender sent (``sent[b, j]``), the receiver is alive, the link is not dropped."""
        p = self.params
        delivered = extras["adjacency"] * (alive[..., :, None] & sent[..., None, :])
        if p.packet_loss > 0:
            u = comm.link_uniforms(extras["link_seed"], t, p.n_agents)
            delivered = comm.drop_packets(delivered, None, p.packet_loss, uniforms=u)
        return delivered

    def apply_extra_actions(self, state: SwarmState, extra: np.ndarray) -> SwarmState:
        """Broadcast this round's messages and deliver them over the digraph (A5.2).

        ``extra`` is ``[estimate (m, measurement only) | message (S)]`` per robot. A link
        ``j -> i`` delivers iff it exists, both robots are alive and it is not dropped
        (packet loss). With ``message_delay`` D > 0 the messages go into the ring buffer
        instead (sender alive now); :meth:`advance` delivers them D rounds later.
        """
        p = self.params
        extras = dict(state.extras)
        if p.target == "measurement":
            m = p.measurement_dim
            extras["estimate"] = np.clip(extra[..., :m], *p.measurement_range)
            extra = extra[..., m:]
        extras["outbox"] = np.clip(np.asarray(extra, np.float64), -p.message_bound, p.message_bound)
        alive = state.alive
        if p.message_delay > 0:
            rows = np.arange(state.t.shape[0])
            slot = (state.t - 1) % (p.message_delay + 1)
            msgs = extras["message_ring"].copy()
            sent_ring = extras["sent_ring"].copy()
            msgs[rows, slot] = extras["outbox"]
            sent_ring[rows, slot] = alive
            extras["message_ring"], extras["sent_ring"] = msgs, sent_ring
            return SwarmState(state.pos, state.vel, state.alive, state.t, extras)
        extras["delivered"] = self._deliver(extras, alive, alive, state.t)
        return SwarmState(state.pos, state.vel, state.alive, state.t, extras)

    def observe_extra(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        p = self.params
        b, n = state.alive.shape
        k, pb = p.max_in_neighbors, p.position_bound
        dl = state.extras["delivered"]
        order = np.argsort(np.where(dl > 0, -dl, np.inf), axis=-1, kind="stable")[..., :k]
        weights = np.take_along_axis(dl, order, axis=-1)
        mask = weights > 0
        # empty slots point at an appended all-zero message
        if p.message_delay == 0:
            outbox = state.extras["outbox"]
        else:  # the broadcasts of round t - 1 - D
            outbox = state.extras["message_ring"][np.arange(b), state.t % (p.message_delay + 1)]
        padded = np.concatenate([outbox, np.zeros((b, 1, outbox.shape[-1]))], axis=1)
        msgs = padded[np.arange(b)[:, None, None], np.where(mask, order, n)]
        vlo, vhi = p.value_bounds
        return {
            "position": np.clip(state.pos, -pb, pb),
            "robot_id": np.broadcast_to(np.eye(n), (b, n, n)),
            "own_value": np.clip(state.extras["initial_values"], vlo, vhi),
            "round": np.minimum(state.t, ROUND_CAP).astype(float)[:, None, None] * np.ones((1, n, 1)),
            "messages": msgs,
            "message_weights": weights,
            "message_mask": mask.astype(float),
        }

    def _reported(self, state: SwarmState) -> np.ndarray:
        """p_i: positions, or the reported estimates (measurement target)."""
        return state.pos if self.params.target == "positions" else state.extras["estimate"]

    def _errors(self, state: SwarmState) -> tuple[np.ndarray, np.ndarray]:
        """``||p_i - x̄⁰||`` and ``||p_i - mean_j p_j||``, each ``(B, N)``."""
        val = self._reported(state)
        alive = state.alive
        cnt = np.maximum(alive.sum(axis=-1), 1)[:, None]
        mean = (val * alive[..., None]).sum(axis=1) / cnt
        err = np.linalg.norm(val - state.extras["target"][:, None, :], axis=-1)
        dis = np.linalg.norm(val - mean[:, None, :], axis=-1)
        return err, dis

    def reward_terms(self, state: SwarmState, graph: LocalGraph,
                     vel: np.ndarray) -> dict[str, np.ndarray]:
        p = self.params
        err, dis = self._errors(state)
        scale = p.value_scale
        return {
            "distance_to_target": -err / scale,
            "disagreement": -dis / scale,
            "effort": R.effort_term(vel, p.max_speed),
            "collision": R.collision_term(graph.nb_dist, graph.nb_mask, p.collision_distance),
        }

    def extra_metrics(self, state: SwarmState, graph: LocalGraph) -> dict[str, np.ndarray]:
        err, dis = self._errors(state)
        alive = state.alive
        ex = state.extras
        links = ex["adjacency"] * (alive[..., :, None] & alive[..., None, :]) > 0
        return {
            "consensus_error": np.where(alive, err, 0.0).max(axis=-1, initial=0.0),
            "disagreement": np.where(alive, dis, 0.0).max(axis=-1, initial=0.0),
            "strongly_connected": ex["strongly_connected"].astype(np.int64),
            "comm_links": links.sum(axis=(-2, -1)),
            "delivered_links": (ex["delivered"] > 0).sum(axis=(-2, -1)),
        }

    # -- rendering ------------------------------------------------------------------------
    def render_overlay(self, ax, state: SwarmState, index: int) -> None:
        """Directed communication links (arrow j -> i when i hears j) and the target."""
        p = self.params
        pos = state.pos[index][:, :2]
        adj = state.extras["adjacency"][index]
        i, j = np.nonzero(adj > 0)
        if len(i):
            start, delta = pos[j], pos[i] - pos[j]
            ax.quiver(start[:, 0], start[:, 1], delta[:, 0], delta[:, 1], angles="xy",
                      scale_units="xy", scale=1.0, width=0.0025, color="tab:purple",
                      alpha=0.35, zorder=2)
        tgt = state.extras["target"][index]
        if p.target == "positions":
            ax.plot(tgt[0], tgt[1], marker="*", color="tab:red", markersize=12, zorder=5)
        else:
            text = ", ".join(f"{v:.3g}" for v in tgt[:3])
            ax.text(0.02, 0.98, f"target = ({text})", transform=ax.transAxes, va="top",
                    fontsize=8)
