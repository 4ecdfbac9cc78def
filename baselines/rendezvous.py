"""``consensus_rendezvous``: the Chapter 5 estimators run through the ``rendezvous`` message channel.

A decentralized, stateful policy (docs/theory.md §5.2-§5.3, §10.8-§10.10). Every robot i keeps its own
state (z_i, sigma_i, flag_i, w_i, x_i, round) and, each round, reads **only its observation**:
the messages its in-neighbours broadcast in the last round, the weights ``a_ij`` of those
incoming links (A5.5), its own index, n (A5.3) and its own initial value x_i⁰. It then

1. updates the left-eigenvector estimate ``z_i <- p_ii z_i + Σ_j p_ij z_j`` (theory §5.2),
2. during the first 2(n̄-1) rounds ORs the in-neighbours' supports and flags into its own,
   raises its flag at round n̄-1 if its support has a zero, and at round 2(n̄-1) reads the
   verdict "strongly connected" iff its flag is down (theory §5.2.1-§5.2.2),
3. runs the corrected average consensus ``x_i <- Σ_j p_ij x_j + (w_i' - w_i) x_i⁰`` with
   ``w_i = 1/(n z_ii)`` (theory §5.3), concurrently with 1,
4. broadcasts ``(z_i, x_i, sigma_i, flag_i)`` and moves toward x_i (``target="positions"``;
   saturated by :func:`swarm_marl.core.saturation.velocity_to_action`), or reports x_i as
   its estimate (``target="measurement"``). A unicycle (``dynamics="unicycle"``) drives
   the point ℓ = k/ω_max ahead of its axle with that velocity
   (:func:`baselines.laws.unicycle_action`, theory §11.8).

with ``p_ij = eps_i a_ij`` and ``p_ii = 1 - eps_i d_i``, ``d_i = Σ_j a_ij`` over the links
heard this round. ``epsilon="local"`` (default) uses the node-local step
``eps_i = epsilon_fraction / d_i`` (theory §5.1.1 variant, no global knowledge; the correction
stays exact because it uses P's own Perron vector); a number is the common eps of A5.4, which
must satisfy ``eps d_i < 1`` at every robot. The default fraction 0.5 keeps ``p_ii = 0.5``: the
corrected method loses accuracy when ``p_ii`` is small on sparse graphs (see
:mod:`baselines.consensus`).

The update is the one consensus kernel, :func:`swarm_marl.core.comm.consensus_round`, that
:class:`baselines.consensus.DigraphConsensus` runs too, here on each robot's own inbox slots
(``per_receiver=True``), vectorized over swarms, robots and message slots; the tests check
it against the matrix form round by round. Its guards are the kernel's
(:data:`~swarm_marl.core.comm.Z_FLOOR`, the weight frozen after a negative verdict).

Message layout (S >= 3n + 2m + 1 floats;
:func:`swarm_marl.core.comm.consensus_message_slices`)::

    [ z_hi (n) | z_lo (n) | x_hi (m) | x_lo (m) | sigma (n) | flag (1) | unused ]

Reals travel as float32 pairs ``hi = fl32(v)``, ``lo = fl32(v - hi)`` because observations
are float32; the receiver uses ``hi + lo`` (relative error ~2^-48).

After a negative verdict, ``on_disconnected="stop"`` (default) freezes every estimate and
stops the robots; ``"plain"`` falls back to plain consensus (w frozen, as
:class:`~baselines.consensus.DigraphConsensus` does) and keeps moving, but restarts it from
x_i⁰: on a graph that is not strongly connected z_ii -> 0 for the robots outside the root
components, and their corrected values swell as 1/z_ii during the 2(n̄-1) verification
rounds (theory §5.2.2, "Why the test matters"), so the current value is useless (unlike
``DigraphConsensus``, which continues from it). Plain consensus then converges to the
γ-weighted average of the root components (a single root robot's own value if it hears
nobody). That swelling can exceed ``message_bound``; it is reported like any overflow.

Communication delay
-------------------
The estimators assume synchronous rounds (A5.2): the inbox of round k + 1 holds the
neighbours' values of round k. With the scenario's ``message_delay`` D > 0 it holds those of
round k - D instead, and the default ``delay="ignore"`` runs the algorithm on them unchanged,
which breaks it twice:

* the verification (theory §5.2.1) is wrong: supports now spread one hop per D + 1 rounds, so at
  round n̄-1 a support can still have zeros on a strongly connected graph; the robot raises
  its flag, the verdict reads "not strongly connected" and (``on_disconnected="stop"``) the
  robots freeze where they are;
* the corrected consensus (theory §5.3) is no longer exact: ``z`` mixes values of different rounds,
  so z_ii no longer tends to the Perron vector of P and the correction w_i = 1/(n z_ii) is
  off; the robots still agree, on a biased value.

Measured on the default graph (``rendezvous`` defaults, n = 6, seeds 0-19, 600 rounds;
error = max_i ||x_i - x̄⁰|| of the estimates, the initial radius max_i ||x_i⁰ - x̄⁰|| being
about 2.4 m):

======  ==================================  =========================================  ======
D       ``delay="ignore"`` (default)        ignore, verification stretched             hold
                                            (``n_bound = (D+1)(n-1)+1``)
======  ==================================  =========================================  ======
0       exact (< 1e-14)                     exact                                      exact
1       right verdict 8/20; robots' error   right verdict 20/20; agreement, but error  < 1e-14
        median 2.4 m (most stand still)     median 0.24 m (10 %), max 0.61 m
2       right verdict 1/20; robots' error   right verdict 20/20; error median 0.36 m   < 1e-10
        median 2.6 m                        (15 %), max 0.92 m
======  ==================================  =========================================  ======

``delay="hold"`` makes it exact again, if D is known (it is read from the scenario): every
robot updates only at the rounds that are multiples of D + 1 and rebroadcasts the same
message in between, so each update reads exactly the messages of the previous update, as
in the synchronous algorithm; the verification takes 2(n̄-1)(D+1) env rounds and the
convergence is D + 1 times slower. ``tests/test_robustness.py`` checks these statements.
"""

from __future__ import annotations

import numbers
import warnings
from typing import Any, ClassVar, Mapping

import numpy as np
from numpy.typing import NDArray

from baselines.laws import unicycle_action
from swarm_marl.core.comm import (
    CONSENSUS_METHODS,
    ConsensusMessage,
    ConsensusState,
    consensus_message_size,
    consensus_message_slices,
    consensus_round,
    consensus_start,
    consensus_verdict,
    verification_rounds,
)
from swarm_marl.core.saturation import velocity_to_action

__all__ = ["NAME", "ConsensusRendezvous"]

NAME = "consensus_rendezvous"
ON_DISCONNECTED = ("stop", "plain")
MOVES = ("after_verdict", "always")
DELAY_MODES = ("ignore", "hold")


def _split32(v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    hi = v.astype(np.float32).astype(np.float64)
    lo = (v - hi).astype(np.float32).astype(np.float64)
    return hi, lo


def _where(mask: NDArray[np.bool_], new: ConsensusState, old: ConsensusState) -> ConsensusState:
    """Per robot (``mask`` of shape ``(B, N)``) the ``new`` state where True, else ``old``."""
    def pick(a: NDArray, b: NDArray) -> NDArray:
        return np.where(mask.reshape(mask.shape + (1,) * (np.ndim(a) - mask.ndim)), a, b)

    return ConsensusState(*(pick(a, b) for a, b in zip(new, old, strict=True)))


def _state_field(name: str, doc: str) -> property:
    """The read-only ``state.<name>`` of a :class:`ConsensusRendezvous` (None before the first call)."""
    return property(lambda self: None if self.state is None else getattr(self.state, name),
                    doc=doc)


class ConsensusRendezvous:
    """The ``consensus_rendezvous`` baseline (see the module docstring).

    Args:
        env: a ``rendezvous`` :class:`~swarm_marl.envs.SwarmParallelEnv` (``obs_mode="flat"``)
            or the :class:`~swarm_marl.scenarios.rendezvous.Rendezvous` scenario itself (for
            :meth:`act_batch` on batched observations).
        method: ``"corrected"`` (theory §5.3, exact), ``"plain"`` (converges to γᵀx⁰) or
            ``"balancing"`` (running-estimate balancing, not exact), as in
            :data:`baselines.consensus.METHODS`.
        epsilon: ``"local"`` (eps_i = epsilon_fraction / d_i) or a common step size > 0
            (A5.4: must satisfy eps·d_i < 1 at every robot and round).
        epsilon_fraction: the fraction in (0, 1) of the local step.
        on_disconnected: ``"stop"`` or ``"plain"``: what to do after a negative verdict
            (freeze and stand still, or restart plain consensus from x_i⁰ and follow it).
        move: ``"after_verdict"`` (start moving at round 2(n̄-1), once the graph is known to
            be strongly connected) or ``"always"`` (follow x_i from the first round).
        gain: proportional gain of the motion ``v = gain (x_i - position)``; ``None`` means
            ``1/dt`` (reach the estimate in one step when the speed limit allows).
        n_bound: known upper bound n̄ >= n for the verification (theory §10.9); ``None`` uses n.
        delay: ``"ignore"`` (default: run the synchronous algorithm on whatever arrives; not
            exact when the scenario's ``message_delay`` D > 0) or ``"hold"`` (update once
            every D + 1 rounds, when the messages of the previous update have arrived, and
            rebroadcast the same message in between: exact again, D + 1 times slower). D is
            read from the scenario; with D = 0 both are the same. See "Communication delay".

    Attributes:
        params: the validated parameters (dict).
        info: ``round`` (update rounds: env rounds / (D + 1) with ``delay="hold"``),
            ``verdict_round``, ``verdict`` (per robot, or None before),
            ``strongly_connected`` (the common verdict, None before it or if robots disagree),
            ``stopped``, ``max_abs_message`` (largest value broadcast so far) and
            ``message_overflow`` (True if a value would have exceeded ``message_bound`` and
            been clipped by the env, which breaks exactness).
        state: every robot's :class:`~swarm_marl.core.comm.ConsensusState` ``(B, N, ...)``
            (None before the first call); ``z``, ``sigma``, ``flag``, ``w``, ``x`` and
            ``round`` read its fields.

    Raises:
        ValueError: on a scenario that is not ``rendezvous``, a ``message_size`` smaller than
            3n + 2m + 1, ``message_bound < 1``, or an unknown or invalid parameter (named in
            the message).
    """

    NAME = NAME
    name: ClassVar[str] = NAME
    #: constructor parameters and their defaults
    DEFAULTS: ClassVar[dict[str, Any]] = {
        "method": "corrected", "epsilon": "local", "epsilon_fraction": 0.5,
        "on_disconnected": "stop", "move": "after_verdict", "gain": None, "n_bound": None,
        "delay": "ignore"}

    def __init__(self, env: Any, **params: Any) -> None:
        unknown = sorted(set(params) - set(self.DEFAULTS))
        if unknown:
            raise ValueError(f"{NAME} got unknown parameter(s) {unknown}; allowed: "
                             f"{sorted(self.DEFAULTS)}")
        params = {**self.DEFAULTS, **params}
        method, epsilon = params["method"], params["epsilon"]
        epsilon_fraction, on_disconnected = params["epsilon_fraction"], params["on_disconnected"]
        move, gain, n_bound = params["move"], params["gain"], params["n_bound"]
        delay = params["delay"]
        scenario = getattr(env, "scenario", env)
        if getattr(scenario, "name", None) != "rendezvous":
            raise ValueError(f"{NAME} needs the 'rendezvous' scenario, got "
                             f"{getattr(scenario, 'name', type(scenario).__name__)!r}")
        obs_mode = getattr(env, "obs_mode", "flat")
        if obs_mode != "flat":
            raise ValueError(f"{NAME} reads flat observations; got obs_mode={obs_mode!r}")
        self.env = env
        self.scenario = scenario
        p = scenario.params
        self.env_params = p
        self.n = p.n_agents
        self.m = p.value_dim
        need = consensus_message_size(self.n, self.m)
        if p.message_size < need:
            raise ValueError(f"message_size={p.message_size} is too small for {NAME}: it needs "
                             f"3n + 2m + 1 = {need} floats (n={self.n}, m={self.m})")
        if p.message_bound < 1.0:
            raise ValueError(f"message_bound={p.message_bound:g} is too small for {NAME}: the "
                             "estimates z_i lie in [0, 1], so it needs message_bound >= 1")
        if method not in CONSENSUS_METHODS:
            raise ValueError(f"method must be one of {list(CONSENSUS_METHODS)}, got {method!r}")
        self.method = method
        if isinstance(epsilon, str):
            if epsilon != "local":
                raise ValueError(f"epsilon must be 'local' or a real number > 0, got {epsilon!r}")
        elif (isinstance(epsilon, bool) or not isinstance(epsilon, numbers.Real)
              or not np.isfinite(epsilon) or epsilon <= 0):
            raise ValueError(f"epsilon must be 'local' or a finite real number > 0 (and < 1/d_max), "
                             f"got {epsilon!r}")
        self.epsilon = epsilon if isinstance(epsilon, str) else float(epsilon)
        if (isinstance(epsilon_fraction, bool) or not isinstance(epsilon_fraction, numbers.Real)
                or not 0.0 < epsilon_fraction < 1.0):
            raise ValueError(f"epsilon_fraction must lie in (0, 1), got {epsilon_fraction!r}")
        self.epsilon_fraction = float(epsilon_fraction)
        if on_disconnected not in ON_DISCONNECTED:
            raise ValueError(f"on_disconnected must be one of {list(ON_DISCONNECTED)}, got "
                             f"{on_disconnected!r}")
        self.on_disconnected = on_disconnected
        if move not in MOVES:
            raise ValueError(f"move must be one of {list(MOVES)}, got {move!r}")
        self.move = move
        if gain is None:
            gain = 1.0 / p.dt
        elif (isinstance(gain, bool) or not isinstance(gain, numbers.Real)
              or not np.isfinite(gain) or gain <= 0):
            raise ValueError(f"gain must be None or a finite real number > 0, got {gain!r}")
        self.gain = float(gain)
        if n_bound is None:
            n_bound = self.n
        elif (isinstance(n_bound, bool) or not isinstance(n_bound, numbers.Integral)
              or n_bound < self.n):
            raise ValueError(f"n_bound must be an integer >= n_agents = {self.n}, got {n_bound!r}")
        self.n_bound = int(n_bound)
        if delay not in DELAY_MODES:
            raise ValueError(f"delay must be one of {list(DELAY_MODES)}, got {delay!r}")
        self.delay = delay
        self.message_delay = int(getattr(p, "message_delay", 0))
        #: rounds per update: D + 1 with delay="hold", else 1
        self.period = self.message_delay + 1 if delay == "hold" else 1
        self.params = {"method": self.method, "epsilon": self.epsilon,
                       "epsilon_fraction": self.epsilon_fraction,
                       "on_disconnected": self.on_disconnected, "move": self.move,
                       "gain": self.gain, "n_bound": self.n_bound, "delay": self.delay}
        self.verification_round = verification_rounds(self.n_bound)
        self.layout = scenario.layout
        self.slices = consensus_message_slices(self.n, self.m)
        self._act = scenario.action_slices()
        self._single = False
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget every robot's state (the next observation must be that of round 0)."""
        #: every robot's :class:`~swarm_marl.core.comm.ConsensusState`, ``(B, N, ...)``
        self.state: ConsensusState | None = None
        self.info: dict[str, Any] = {"round": 0, "verdict_round": self.verification_round,
                                     "verdict": None, "strongly_connected": None,
                                     "stopped": False, "max_abs_message": 0.0,
                                     "message_overflow": False}
        self._warned = False

    # the state's fields, ``(B, N, ...)`` (None before the first call)
    z = _state_field("z", "left-eigenvector estimates z_i, ``(B, N, N)``")
    sigma = _state_field("sigma", "supports sigma_i, ``(B, N, N)`` bool")
    flag = _state_field("flag", "verification flags, ``(B, N)`` bool")
    w = _state_field("w", "corrected-method weights w_i, ``(B, N)``")
    x = _state_field("x", "consensus values x_i, ``(B, N, m)``")
    round = _state_field("round", "update rounds per robot, ``(B, N)`` (-1: never started)")

    def _allocate(self, b: int) -> None:
        n, m = self.n, self.m
        self.state = ConsensusState(
            index=np.zeros((b, n), np.int64), round=np.full((b, n), -1, np.int64),
            z=np.zeros((b, n, n)), sigma=np.zeros((b, n, n), bool), flag=np.zeros((b, n), bool),
            w=np.zeros((b, n)), x0=np.zeros((b, n, m)), x=np.zeros((b, n, m)))

    def _verdicts(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """``(decided, verdict)`` per robot (theory §5.2.1-§5.2.2)."""
        return consensus_verdict(self.state, self.n_bound)

    def _init_robots(self, fresh: NDArray[np.bool_], f: Mapping[str, NDArray]) -> None:
        """Round 0 for the robots ``fresh``: z_i = sigma_i = e_i, w_i = 1/n, x_i = w_i x_i⁰."""
        start = consensus_start(f["own_value"].astype(np.float64), n=self.n,
                                index=np.argmax(f["robot_id"], axis=-1), method=self.method,
                                n_bound=self.n_bound)
        self.state = _where(fresh, start, self.state)
        self._restart_if_disconnected(fresh)

    def _restart_if_disconnected(self, rows: NDArray[np.bool_]) -> None:
        """``on_disconnected="plain"``: restart x_i = x_i⁰ at a negative verdict."""
        if self.method == "corrected" and self.on_disconnected == "plain":
            s = self.state
            restart = rows & (s.round == self.verification_round) & s.flag
            self.state = s._replace(x=np.where(restart[..., None], s.x0, s.x))

    # ---------------------------------------------------------------- one round
    def _update(self, rows: NDArray[np.bool_], f: Mapping[str, NDArray]) -> None:
        """One synchronous round for the robots ``rows`` from their inbox (theory §5.2-§5.3):
        the consensus kernel on each robot's decoded message slots."""
        sl = self.slices
        mask = f["message_mask"] > 0.5
        a = np.where(mask, f["message_weights"].astype(np.float64), 0.0)
        msg = f["messages"]
        inbox = ConsensusMessage(
            z=msg[..., sl["z_hi"]].astype(np.float64) + msg[..., sl["z_lo"]],
            x=msg[..., sl["x_hi"]].astype(np.float64) + msg[..., sl["x_lo"]],
            sigma=msg[..., sl["sigma"]] > 0.5,
            flag=msg[..., sl["flag"]][..., 0] > 0.5)
        d = a.sum(axis=-1)
        if self.epsilon == "local":
            eps = np.where(d > 0, self.epsilon_fraction / np.where(d > 0, d, 1.0), 0.0)
        else:
            eps = np.full(d.shape, self.epsilon)
            bad = rows & (eps * d >= 1.0)
            if bad.any():
                raise ValueError(f"epsilon={self.epsilon:g} violates epsilon < 1/d_i at a robot "
                                 f"with in-degree d_i = {d[bad].max():.6g} (needs epsilon < "
                                 f"{1.0 / d[bad].max():.6g}, theory §5.1.3)")
        old = self.state
        new = consensus_round(old, a, inbox, eps, method=self.method, n_bound=self.n_bound,
                              per_receiver=True)
        decided, verdict = self._verdicts()
        frozen = decided & ~verdict & (self.on_disconnected == "stop")
        # frozen robots keep their estimates; every robot of ``rows`` counts the round
        self.state = _where(rows & ~frozen, new, old)._replace(
            round=np.where(rows, new.round, old.round))
        self._restart_if_disconnected(rows)

    # ---------------------------------------------------------------- policy API
    def act_batch(self, obs: NDArray, present: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
        """Actions ``(B, N, action_size)`` (float32) for flat observations ``(B, N, obs_dim)``.

        Robots whose ``round`` observation is 0 (re)start; the others must be exactly one
        round further than at the previous call. With ``delay="hold"`` a robot updates only
        at the rounds that are multiples of D + 1 and rebroadcasts its message in between.

        Args:
            obs: flat observations of every robot of B swarms.
            present: optional ``(B, N)`` mask of the robots that were observed (e.g. alive);
                the others keep their state untouched (their action rows are meaningless).
        """
        obs = np.asarray(obs)
        if obs.ndim != 3 or obs.shape[1:] != (self.n, self.layout.size):
            raise ValueError(f"obs must have shape (B, {self.n}, {self.layout.size}), got {obs.shape}")
        b = obs.shape[0]
        present = np.ones((b, self.n), bool) if present is None else np.asarray(present, bool)
        f = self.layout.unflatten(obs)
        t = np.rint(f["round"][..., 0]).astype(np.int64)
        if self.state is None or self.state.z.shape[0] != b:
            if np.any(t[present] != 0):
                raise RuntimeError(f"{NAME} must see every episode from round 0 (got rounds "
                                   f"{sorted(set(t[present].tolist()))[:5]}); call reset()")
            self._allocate(b)
        fresh = (t == 0) & present
        # with delay="hold" a robot updates every period = D + 1 rounds, when its inbox holds
        # the messages broadcast at its previous update (update round q = t / period)
        due = (t % self.period) == 0
        rows = (t != 0) & present & due
        held = (t != 0) & present & ~due
        q = t // self.period
        if np.any(self.round[rows] + 1 != q[rows]) or np.any(self.round[held] != q[held]):
            bad = rows | held
            raise RuntimeError(f"{NAME} missed a round: a robot at update round "
                               f"{self.round[bad].min()} got an observation of round "
                               f"{t[bad].min()}; call it every step")
        if rows.any():
            self._update(rows, f)
        if fresh.any():
            self._init_robots(fresh, f)
        return self._actions(f)

    def _actions(self, f: Mapping[str, NDArray]) -> NDArray[np.float32]:
        p = self.env_params
        sl, act = self.slices, self._act
        b = self.x.shape[0]
        out = np.zeros((b, self.n, self.scenario.action_size))
        bound = p.message_bound
        peak = float(np.abs(self.x).max(initial=0.0))
        self.info["max_abs_message"] = max(self.info["max_abs_message"], peak, 1.0)
        if peak > bound:
            self.info["message_overflow"] = True
            if not self._warned:
                warnings.warn(f"{NAME}: a consensus value |x_i| = {peak:.3g} exceeds message_bound="
                              f"{bound:g}; the env clips it and the average is no longer exact "
                              "(raise message_bound or lower epsilon_fraction)", stacklevel=3)
                self._warned = True
        msg = np.zeros((b, self.n, p.message_size))
        msg[..., sl["z_hi"]], msg[..., sl["z_lo"]] = _split32(self.z)
        msg[..., sl["x_hi"]], msg[..., sl["x_lo"]] = _split32(np.clip(self.x, -bound, bound))
        msg[..., sl["sigma"]] = self.sigma
        msg[..., sl["flag"]] = self.flag[..., None]
        out[..., act["message"]] = msg
        decided, positive = self._verdicts()
        negative = decided & ~positive
        moving = positive | (negative & (self.on_disconnected == "plain"))
        if self.move == "always":
            moving = moving | ~negative
        if p.target == "positions":
            v = self.gain * (self.x - f["position"].astype(np.float64)) * moving[..., None]
            if p.dynamics == "unicycle":  # the off-axis point, ℓ = k/ω_max (theory §11.8)
                out[..., act["motion"]] = unicycle_action(
                    v, f["heading"], max_speed=p.max_speed, max_turn_rate=p.max_turn_rate,
                    saturation=p.saturation, reverse=p.reverse)
            else:
                out[..., act["motion"]] = velocity_to_action(v, p.saturation, p.max_speed)
        else:
            out[..., act["estimate"]] = np.clip(self.x, *p.measurement_range)
        self._refresh_info()
        return out.astype(np.float32)

    def _refresh_info(self) -> None:
        info = self.info
        info["round"] = int(self.round.max())
        decided, v = self._verdicts()
        info["stopped"] = bool(np.any(decided & ~v) and self.on_disconnected == "stop")
        if decided.all():
            info["verdict"] = v[0].copy() if self._single else v.copy()
            common = [bool(r[0]) if (r.all() or not r.any()) else None for r in v]
            info["strongly_connected"] = common[0] if self._single else common
        else:
            info["verdict"] = None
            info["strongly_connected"] = None

    def act(self, observations: Mapping[str, NDArray]) -> dict[str, NDArray[np.float32]]:
        """Actions ``{agent: action}`` for the observations of one env step.

        Robots without an observation (failed, or done) keep their state; actions are
        returned for the observed agents still in ``env.agents``.
        """
        agents = list(getattr(self.env, "possible_agents", []))
        unknown = sorted(set(observations) - set(agents))
        if not agents or unknown:
            raise ValueError(f"{NAME}.act needs a rendezvous env and observations keyed by its "
                             f"agents; unknown keys {unknown[:5]}")
        self._single = True
        present = np.array([a in observations for a in agents])
        obs = np.zeros((1, self.n, self.layout.size), np.float32)
        for i, a in enumerate(agents):
            if present[i]:
                obs[0, i] = observations[a]
        actions = self.act_batch(obs, present[None])[0]
        live = set(getattr(self.env, "agents", agents))
        return {a: actions[i] for i, a in enumerate(agents) if present[i] and a in live}

    def __call__(self, observations: Any) -> Any:
        """``act`` for dicts, ``act_batch`` for arrays."""
        if isinstance(observations, Mapping):
            return self.act(observations)
        return self.act_batch(observations)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params})"

    # ---------------------------------------------------------------- read-outs
    @property
    def verdict(self) -> NDArray[np.bool_] | None:
        """Per-robot verdicts (True = strongly connected) from round 2(n̄-1) on, else None.

        Shape ``(N,)`` when driven by :meth:`act`, ``(B, N)`` by :meth:`act_batch`.
        """
        if self.state is None:
            return None
        decided, v = self._verdicts()
        if not decided.all():
            return None
        return v[0].copy() if self._single else v

    @property
    def estimates(self) -> NDArray[np.float64] | None:
        """Consensus values x_i, ``(N, m)`` (``act``) or ``(B, N, m)`` (``act_batch``)."""
        if self.state is None:
            return None
        return self.x[0].copy() if self._single else self.x.copy()

    @property
    def gamma_hat(self) -> NDArray[np.float64] | None:
        """Own components z_ii, robot i's estimate of gamma_i (Perron vector of P)."""
        if self.state is None:
            return None
        g = np.take_along_axis(self.z, self.state.index[..., None], axis=-1)[..., 0]
        return g[0].copy() if self._single else g
