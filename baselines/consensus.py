"""Distributed estimation and average consensus over directed graphs (docs/theory.md §5, thesis Ch. 5).

Three algorithms, all purely broadcast (robot ``i`` uses only what its in-neighbours
broadcast, its own incoming weights ``a_ij`` and its own initial value; never its
out-neighbours or out-degree, theory §5 constraint (iv)):

* **Left-eigenvector estimation** (theory §5.2, Qu-Li-Lewis): ``Z[k+1] = P Z[k]``,
  ``Z[0] = I``; row ``i`` is robot ``i``'s estimate ``z_i`` of ``gamma^T`` and
  ``z_ii -> gamma_i`` on strongly connected graphs.
* **Finite-time strong-connectivity verification** (theory §5.2.1-§5.2.2): boolean supports
  ``sigma_i`` propagated to round ``n-1``, a flag raised at ``n-1`` if ``sigma_i`` has a
  zero, flags flooded until round ``2(n-1)``, when every robot holds the same verdict.
* **Average consensus concurrent with the estimation** (theory §5.3):
  ``x[k+1] = P x[k] + (w[k+1] - w[k]) * x0`` with ``w_i = 1 / (n z_ii)``; exact average.
  Alternatives: ``"plain"`` (``x[k+1] = P x[k]``, converges to ``gamma^T x0``) and
  ``"balancing"`` (in-weights scaled by ``gamma_i``, ACC 2013 variant; exact only with the
  exact ``gamma``, *not* with the running estimate, theory §5.3).

The round itself is one kernel, :func:`swarm_marl.core.comm.consensus_round` (what robot
``i`` does with its inbox), which every form here and the ``consensus_rendezvous`` policy
(:mod:`baselines.rendezvous`) call. Each algorithm is run in two forms:

* ``form="matrix"``: the kernel on the whole swarm at once, every robot's inbox being the
  broadcasts of all robots weighted by its row of ``A``: matrix products, vectorized over
  robots and over leading batch axes of ``A`` (shape ``(..., n, n)``);
  :class:`DigraphConsensus` runs it as a per-round stateful object.
* ``form="message_passing"``: every robot is simulated separately and runs the kernel on
  its own inbox of ``(a_ij, message_j)`` pairs, the messages of its in-neighbours only.
  Tests check that both forms agree, and the kernel against a plain-loop reference.

Numerical hygiene (theory §10.10): the support test uses booleans, never ``z > 0``. The
division by ``z_ii`` happens only while ``z_ii`` is guaranteed positive (``k <= 2(n-1)``,
``z_ii >= p_ii^k > 0``) or after a positive verdict, and is further guarded against
underflow by :data:`Z_FLOOR`. If the verdict at round ``2(n-1)`` is "not strongly
connected", the correction stops: ``w`` is frozen and ``x`` falls back to plain consensus
``x[k+1] = P x[k]`` (finite, but not the average). No NaN is produced.

Numerical caveat of the corrected method (found in testing; theory §5.3): while
``z_ii[k] ~ p_ii^k`` (a robot without short return walks, e.g. on a sparse ring) the weight
``w_i = 1/(n z_ii)`` reaches ``1/(n p_ii^k)`` and ``x`` grows by the same factor before the
correction cancels it; the rounding committed meanwhile stays in the result. On a pure
directed ring with ``epsilon = 0.9/d_max`` (``p_ii = 0.1``) the final error is ~1e-10 for
``n = 8``, ~1e-6 for ``n = 12`` and ~1e11 (useless) for ``n = 20`` (x0 ~ U(0, 10), 3000
rounds); with ``epsilon = 0.5/d_max`` it is
below 1e-11 for ``n = 20``. The S6 graphs (ring plus chords) are unaffected (~1e-14 up to
``n = 100``). Prefer a smaller ``epsilon`` (larger ``p_ii``) on sparse graphs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_marl.core._validate import check_choice, check_int
from swarm_marl.core.comm import (
    CONSENSUS_METHODS,
    Z_FLOOR,
    ConsensusMessage,
    ConsensusState,
    consensus_message,
    consensus_round,
    consensus_start,
    consensus_verdict,
    resolve_epsilon,
    validate_adjacency,
    verification_rounds,
)

__all__ = [
    "FORMS",
    "METHODS",
    "Z_FLOOR",
    "DigraphConsensus",
    "VerificationHistory",
    "average_consensus",
    "estimate_left_eigenvector",
    "strong_connectivity_history",
    "verification_rounds",
    "verify_strong_connectivity",
]

METHODS = CONSENSUS_METHODS
"""Average-consensus methods accepted by :func:`average_consensus` (``corrected``,
``plain``, ``balancing``; those of :func:`swarm_marl.core.comm.consensus_round`)."""

FORMS = ("matrix", "message_passing")
"""Implementation forms accepted by the public functions."""

# Z_FLOOR (the underflow guard of w_i = 1/(n z_ii)) and verification_rounds (the verdict
# round 2(n_bound - 1)) belong to the kernel in swarm_marl.core.comm; exported here too.


# --------------------------------------------------------------------------- validation


def _resolve_n_bound(n_bound: int | None, n: int) -> int:
    if n_bound is None:
        return n
    n_bound = check_int("n_bound", n_bound, low=1)
    if n_bound < n:
        raise ValueError(f"n_bound must be >= the number of robots n = {n}; got {n_bound}")
    return n_bound


def _check_gamma(
    gamma: ArrayLike | None, method: str, shape: tuple[int, ...]
) -> NDArray[np.float64] | None:
    if gamma is None:
        return None
    if method != "balancing":
        raise ValueError(f"gamma is only used by method='balancing'; got method={method!r}")
    gamma = np.asarray(gamma, dtype=float)
    try:
        gamma = np.broadcast_to(gamma, shape)
    except ValueError as err:
        raise ValueError(f"gamma must broadcast to {shape}; got shape {gamma.shape}") from err
    if not np.all(np.isfinite(gamma)) or np.any(gamma < 0) or np.any(gamma > 1):
        raise ValueError("gamma must be finite with entries in [0, 1]")
    return gamma


def _split_values(
    x0: ArrayLike, batch_ndim: int, n: int
) -> tuple[NDArray[np.float64], bool]:
    """Return ``x0`` as ``(..., n, m)`` and whether it held one scalar per robot."""
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim not in (batch_ndim + 1, batch_ndim + 2) or x0.shape[batch_ndim] != n:
        raise ValueError(
            f"x0 must have shape (..., n) or (..., n, m) with n = {n} robots after "
            f"{batch_ndim} batch axes; got shape {x0.shape}"
        )
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be finite (no NaN or inf)")
    scalar = x0.ndim == batch_ndim + 1
    return (x0[..., None] if scalar else x0), scalar


# --------------------------------------------------------------------------- matrix form


def _state_field(name: str, doc: str) -> property:
    """The read-only ``state.<name>`` of a :class:`DigraphConsensus`."""
    return property(lambda self: getattr(self.state, name), doc=doc)


class DigraphConsensus:
    """Per-round state of the theory §5.2-§5.3 estimators, vectorized over robots and batches.

    One object runs, in lock-step, the left-eigenvector estimate ``z``, the support
    ``sigma`` and ``flag`` of the verification, and the consensus value ``x`` of the chosen
    method. Each :meth:`step` is one synchronous broadcast round over the adjacency that was
    actually delivered in that round (it may change between rounds, e.g. after
    :func:`swarm_marl.core.comm.drop_packets`; the guarantees of theory §5 then no longer
    hold, A5.1).

    Example::

        est = DigraphConsensus(method="corrected").init(x0)   # x0: (n,) or (..., n, m)
        for _ in range(rounds):
            est.step(A)                                        # A: (..., n, n), this round
        est.x, est.gamma_hat, est.verdict

    Attributes:
        z: ``(..., n, n)`` estimates, row ``i`` is robot ``i``'s ``z_i`` (theory §5.2).
        sigma: ``(..., n, n)`` bool supports (tracked during the verification phase, i.e. up
            to round ``2(n_bound - 1)``; on a fixed graph they are final after ``n - 1``).
        flag: ``(..., n)`` bool "some robot cannot reach someone" flags (theory §5.2.2).
        w: ``(..., n)`` weights ``1/(n z_ii)`` of the corrected method.
        x0: ``(..., n, m)`` initial values.
        round: number of rounds performed.
        state: the kernel's :class:`~swarm_marl.core.comm.ConsensusState` (the attributes
            above read its fields); None before :meth:`init`.
    """

    def __init__(
        self,
        method: str = "corrected",
        epsilon: ArrayLike | None = None,
        n_bound: int | None = None,
        gamma: ArrayLike | None = None,
    ) -> None:
        """Configure the estimator (state is created by :meth:`init`).

        Args:
            method: ``"corrected"`` (theory §5.3, exact), ``"plain"`` or ``"balancing"``.
            epsilon: common step size (A5.4), checked against each round's ``A``;
                ``None`` uses ``0.9 / d_max`` of each round's ``A``.
            n_bound: known upper bound ``n_bar >= n`` for the finite-time test (theory §10.9);
                ``None`` uses ``n``.
            gamma: exact ``gamma`` for ``method="balancing"``; ``None`` uses the running
                estimate ``z_ii`` (not exact, theory §5.3).
        """
        self.method = check_choice("method", method, METHODS)
        self.epsilon = epsilon
        self._n_bound_arg = n_bound
        self._gamma_arg = gamma
        self.round = 0
        self.state: ConsensusState | None = None

    # ---------------------------------------------------------------- state
    def init(self, x0: ArrayLike, n: int | None = None) -> DigraphConsensus:
        """Start round 0: ``z_i = e_i``, ``sigma_i = e_i``, ``flag_i = 0``, ``w_i = 1/n``.

        Args:
            x0: initial values, ``(..., n, m)`` (robot axis ``-2``, e.g. positions) or a
                1-D ``(n,)`` array of one scalar per robot.
            n: number of robots, checked against ``x0`` when given.

        Returns:
            ``self``, for chaining.
        """
        x0 = np.asarray(x0, dtype=float)
        self._scalar = x0.ndim == 1
        x0v = x0[:, None] if self._scalar else x0
        if x0v.ndim < 2 or x0v.shape[-2] < 1:
            raise ValueError(f"x0 must have shape (n,) or (..., n, m); got shape {x0.shape}")
        if n is not None and check_int("n", n, low=1) != x0v.shape[-2]:
            raise ValueError(f"n = {n} does not match x0's robot axis of length {x0v.shape[-2]}")
        if not np.all(np.isfinite(x0v)):
            raise ValueError("x0 must be finite (no NaN or inf)")
        self.n = x0v.shape[-2]
        self.batch_shape = x0v.shape[:-2]
        self.n_bound = _resolve_n_bound(self._n_bound_arg, self.n)
        self._gamma = _check_gamma(self._gamma_arg, self.method, self.batch_shape + (self.n,))
        self.state = consensus_start(x0v, method=self.method, n_bound=self.n_bound)
        self.round = 0
        return self

    z = _state_field("z", "``(..., n, n)`` estimates, row ``i`` is robot ``i``'s ``z_i``.")
    sigma = _state_field("sigma", "``(..., n, n)`` bool supports ``sigma_i``.")
    flag = _state_field("flag", "``(..., n)`` bool flags ``flag_i``.")
    w = _state_field("w", "``(..., n)`` weights ``1/(n z_ii)`` of the corrected method.")
    x0 = _state_field("x0", "``(..., n, m)`` initial values.")

    @property
    def x(self) -> NDArray[np.float64]:
        """Consensus values, same layout as the ``x0`` given to :meth:`init`."""
        return self.state.x[..., 0] if self._scalar else self.state.x

    @property
    def gamma_hat(self) -> NDArray[np.float64]:
        """Own components ``z_ii``: robot ``i``'s estimate of ``gamma_i``, ``(..., n)``."""
        return np.diagonal(self.z, axis1=-2, axis2=-1).copy()

    @property
    def reaches_me(self) -> NDArray[np.bool_]:
        """``sigma_i`` all ones: every robot reaches robot ``i`` (local answer, theory §5.2.1)."""
        return self.sigma.all(axis=-1)

    @property
    def verdict(self) -> NDArray[np.bool_] | None:
        """Per-robot verdict ``True`` = strongly connected, from round ``2(n_bound-1)`` on."""
        if self.round < verification_rounds(self.n_bound):
            return None
        return consensus_verdict(self.state, self.n_bound)[1]

    # ---------------------------------------------------------------- dynamics
    def step(self, A: ArrayLike, epsilon: ArrayLike | None = None) -> DigraphConsensus:
        """One synchronous broadcast round over the delivered links ``A`` (``(..., n, n)``).

        Args:
            A: adjacency of this round, ``A[..., i, j] > 0`` iff ``i`` received ``j``'s
                message; its batch axes must broadcast to the state's batch shape.
            epsilon: step size for this round; ``None`` uses the constructor's value.

        Returns:
            ``self``, for chaining.
        """
        if self.state is None:
            raise RuntimeError("call init(x0) before step(A)")
        A = validate_adjacency(A)
        if A.shape[-1] != self.n or (
            np.broadcast_shapes(A.shape[:-2], self.batch_shape) != self.batch_shape
        ):
            raise ValueError(
                f"A must have shape {self.batch_shape + (self.n, self.n)} (batch axes may "
                f"broadcast); got shape {A.shape}"
            )
        eps = self.epsilon if epsilon is None else epsilon
        return self._advance(A, resolve_epsilon(A, eps))

    def _advance(self, A: NDArray[np.float64], eps: NDArray[np.float64]) -> DigraphConsensus:
        """The round from a validated ``A`` and its checked step size ``eps`` (per graph):
        the kernel on the whole swarm, every robot's inbox being everybody's broadcast
        weighted by its row of ``A``."""
        self.state = consensus_round(self.state, A, consensus_message(self.state),
                                     eps[..., None], method=self.method, n_bound=self.n_bound,
                                     gamma=self._gamma)
        self.round += 1
        return self


# --------------------------------------------------------------------------- message passing


class _LocalRobot:
    """One robot of the message-passing form; knows only its own data (A5.3-A5.5).

    Its state is the kernel's :class:`~swarm_marl.core.comm.ConsensusState` for one robot
    (robot axis of length 1) of a swarm of ``n``.
    """

    def __init__(self, index: int, n: int, n_bound: int, epsilon: float, method: str,
                 x0: NDArray[np.float64], gamma_i: float | None) -> None:
        self.n_bound, self.epsilon, self.method = n_bound, epsilon, method
        self.gamma = None if gamma_i is None else np.array([gamma_i])
        self.state = consensus_start(x0[None], n=n, index=[index], method=method,
                                     n_bound=n_bound)

    @property
    def z(self) -> NDArray[np.float64]:
        return self.state.z[0]

    @property
    def x(self) -> NDArray[np.float64]:
        return self.state.x[0]

    @property
    def verdict(self) -> bool | None:
        decided, verdict = consensus_verdict(self.state, self.n_bound)
        return bool(verdict[0]) if decided[0] else None

    def broadcast(self) -> ConsensusMessage:
        """This round's message ``(z_i, x_i, sigma_i, flag_i)``."""
        return ConsensusMessage(*(np.copy(field[0]) for field in consensus_message(self.state)))

    def update(self, inbox: list[tuple[float, ConsensusMessage]]) -> None:
        """One round from the in-neighbours' messages and the own incoming weights ``a_ij``."""
        n, m = self.state.z.shape[-1], self.state.x.shape[-1]
        weights = np.array([[a for a, _ in inbox]], dtype=float).reshape(1, len(inbox))
        empty = ConsensusMessage(np.zeros((0, n)), np.zeros((0, m)), np.zeros((0, n), bool),
                                 np.zeros(0, bool))
        msgs = ConsensusMessage(*(np.stack(f) for f in zip(*(msg for _, msg in inbox),
                                                           strict=True))) if inbox else empty
        self.state = consensus_round(self.state, weights, msgs, self.epsilon,
                                     method=self.method, n_bound=self.n_bound, gamma=self.gamma)


def _simulate_robots(
    A: NDArray[np.float64],
    x0v: NDArray[np.float64],
    rounds: int,
    epsilon: float,
    method: str,
    n_bound: int,
    gamma: NDArray[np.float64] | None,
) -> list[_LocalRobot]:
    """Run ``rounds`` synchronous rounds; the channel delivers ``j``'s message to ``i`` iff
    ``A[i, j] > 0`` and hands robot ``i`` only its own weight ``a_ij`` with it."""
    n = A.shape[-1]
    robots = [
        _LocalRobot(i, n, n_bound, epsilon, method, x0v[i],
                    None if gamma is None else float(gamma[i]))
        for i in range(n)
    ]
    for _ in range(rounds):
        messages = [robot.broadcast() for robot in robots]
        for i, robot in enumerate(robots):
            robot.update([(float(A[i, j]), messages[j]) for j in np.flatnonzero(A[i] > 0)])
    return robots


def _message_passing_inputs(A: ArrayLike, epsilon: ArrayLike | None) -> tuple[NDArray, float]:
    A = validate_adjacency(A)
    if A.ndim != 2:
        raise ValueError(
            f"form='message_passing' takes a single graph A of shape (n, n); got {A.shape}"
        )
    return A, float(resolve_epsilon(A, epsilon))


# --------------------------------------------------------------------------- public API


def estimate_left_eigenvector(
    A: ArrayLike, rounds: int, epsilon: ArrayLike | None = None, form: str = "matrix"
) -> NDArray[np.float64]:
    """Left-eigenvector estimates after ``rounds`` rounds (theory §5.2): ``Z = P^rounds``.

    Args:
        A: weighted adjacency ``(..., n, n)`` (batched in the matrix form).
        rounds: number of rounds ``K >= 0``.
        epsilon: step size in ``(0, 1/d_max)``; ``None`` gives ``0.9 / d_max``.
        form: ``"matrix"`` or ``"message_passing"`` (single graph only).

    Returns:
        ``Z`` of shape ``(..., n, n)``: row ``i`` is robot ``i``'s estimate of ``gamma^T``;
        rows sum to 1 and ``Z[i, i] > 0`` for every ``K`` (theory §5.2).
    """
    form = check_choice("form", form, FORMS)
    rounds = check_int("rounds", rounds, low=0)
    if form == "message_passing":
        A, eps = _message_passing_inputs(A, epsilon)
        robots = _simulate_robots(A, np.zeros((A.shape[0], 1)), rounds, eps, "plain",
                                  A.shape[0], None)
        return np.stack([robot.z for robot in robots])
    A = validate_adjacency(A)
    eps = resolve_epsilon(A, epsilon)
    est = DigraphConsensus(method="plain").init(np.zeros(A.shape[:-1] + (0,)))
    for _ in range(rounds):
        est._advance(A, eps)
    return est.z


@dataclass(frozen=True)
class VerificationHistory:
    """Per-round record of the finite-time verification (theory §5.2.1-§5.2.2), for plots and tests.

    Attributes:
        sigma: ``(R + 1, ..., n, n)`` bool supports ``sigma_i[k]``, ``R = 2(n_bound-1)``.
        flag: ``(R + 1, ..., n)`` bool flags ``flag_i[k]``.
        verdict: ``(..., n)`` bool verdicts at round ``R`` (``True`` = strongly connected).
        local_round: ``(..., n)`` int, the early-exit round: first ``k >= 1`` with
            ``sigma_i[k] == sigma_i[k-1]`` (in-eccentricity + 1), after which robot ``i``'s
            support is final (0 for a single robot).
        reaches_me: ``(..., n)`` bool local answers: final ``sigma_i`` is all ones.
    """

    sigma: NDArray[np.bool_]
    flag: NDArray[np.bool_]
    verdict: NDArray[np.bool_]
    local_round: NDArray[np.int64]
    reaches_me: NDArray[np.bool_]


def strong_connectivity_history(
    A: ArrayLike, n_bound: int | None = None
) -> VerificationHistory:
    """Run the theory §5.2.1-§5.2.2 verification for ``2(n_bound-1)`` rounds and record every round.

    Args:
        A: weighted adjacency ``(..., n, n)``.
        n_bound: known bound ``n_bar >= n`` (theory §10.9); ``None`` uses ``n``.

    Returns:
        A :class:`VerificationHistory`.
    """
    A = validate_adjacency(A)
    n = A.shape[-1]
    est = DigraphConsensus(method="plain", n_bound=n_bound).init(np.zeros(A.shape[:-1] + (0,)))
    eps = resolve_epsilon(A)
    sigma, flag = [est.sigma.copy()], [est.flag.copy()]
    for _ in range(verification_rounds(est.n_bound)):
        est._advance(A, eps)
        sigma.append(est.sigma.copy())
        flag.append(est.flag.copy())
    sig = np.stack(sigma)
    if sig.shape[0] > 1:
        same = np.all(sig[1:] == sig[:-1], axis=-1)
        local_round = np.argmax(same, axis=0) + 1
    else:
        local_round = np.zeros(A.shape[:-2] + (n,), dtype=np.int64)
    return VerificationHistory(sig, np.stack(flag), est.verdict, local_round, sig[-1].all(-1))


def verify_strong_connectivity(
    A: ArrayLike, n_bound: int | None = None, form: str = "matrix"
) -> NDArray[np.bool_]:
    """Each robot's verdict after ``2(n_bound-1)`` rounds (theory §5.2.2); ``True`` = SC.

    All robots reach the same verdict, and it equals the true strong connectivity of the
    graph (reconstructed Thm 5.2.1 and the notification claim of theory §5.2.2).

    Args:
        A: weighted adjacency ``(..., n, n)`` (batched in the matrix form).
        n_bound: known bound ``n_bar >= n`` (theory §10.9); ``None`` uses ``n``.
        form: ``"matrix"`` or ``"message_passing"`` (single graph only).

    Returns:
        ``(..., n)`` bool verdicts.
    """
    form = check_choice("form", form, FORMS)
    if form == "matrix":
        return strong_connectivity_history(A, n_bound).verdict
    A, eps = _message_passing_inputs(A, None)
    n = A.shape[0]
    nb = _resolve_n_bound(n_bound, n)
    robots = _simulate_robots(A, np.zeros((n, 1)), verification_rounds(nb), eps, "plain", nb,
                              None)
    return np.array([robot.verdict for robot in robots], dtype=bool)


def average_consensus(
    A: ArrayLike,
    x0: ArrayLike,
    rounds: int,
    epsilon: ArrayLike | None = None,
    method: str = "corrected",
    gamma: ArrayLike | None = None,
    form: str = "matrix",
    n_bound: int | None = None,
) -> NDArray[np.float64]:
    """Consensus values after ``rounds`` rounds, run concurrently with theory §5.2 (§5.3).

    Methods:
        * ``"corrected"`` (default): ``x_i[0] = x_i0 / n``,
          ``x[k+1] = P x[k] + (w[k+1] - w[k]) * x0``, ``w_i = 1/(n z_ii)``. Exact:
          ``x_i -> mean(x0)`` on strongly connected graphs. If the verdict at round
          ``2(n-1)`` is negative, ``w`` is frozen (plain consensus from then on).
        * ``"plain"``: ``x[k+1] = P x[k]``; converges to ``gamma^T x0`` (not the mean unless
          the graph is balanced).
        * ``"balancing"``: ``x[k+1] = x[k] - epsilon diag(g) L x[k]`` (robot ``i`` scales
          its own in-weights by ``g_i``, ACC 2013). With ``gamma`` given (``g = gamma``) the
          sum is preserved and the limit is the mean (slowly: the step is scaled by
          ``gamma_i ~ 1/n``). With ``gamma=None`` the running estimate ``g_i = z_ii[k]`` is
          used from ``k = 0``, which is **not exact** (theory §5.3).

    Args:
        A: weighted adjacency ``(..., n, n)`` (batched in the matrix form).
        x0: initial values ``(..., n)`` or ``(..., n, m)``, batch axes as ``A``'s.
        rounds: number of rounds ``K >= 0``.
        epsilon: step size in ``(0, 1/d_max)``; ``None`` gives ``0.9 / d_max``.
        method: one of :data:`METHODS`.
        gamma: exact left eigenvector for ``method="balancing"``, shape ``(..., n)``.
        form: ``"matrix"`` or ``"message_passing"`` (single graph only).
        n_bound: known bound ``n_bar >= n`` for the verdict round; ``None`` uses ``n``.

    Returns:
        Final values, same shape as ``x0``.

    Raises:
        ValueError: on an invalid ``A``, ``x0``, ``rounds``, ``epsilon``, ``method``,
            ``gamma`` or ``form`` (the message names the parameter).
    """
    method = check_choice("method", method, METHODS)
    form = check_choice("form", form, FORMS)
    rounds = check_int("rounds", rounds, low=0)
    A = validate_adjacency(A)
    n = A.shape[-1]
    x0v, scalar = _split_values(x0, A.ndim - 2, n)
    if form == "message_passing":
        A, eps = _message_passing_inputs(A, epsilon)
        g = _check_gamma(gamma, method, (n,))
        robots = _simulate_robots(A, x0v, rounds, eps, method, _resolve_n_bound(n_bound, n), g)
        x = np.stack([robot.x for robot in robots])
    else:
        eps = resolve_epsilon(A, epsilon)
        est = DigraphConsensus(method, epsilon, n_bound, gamma).init(x0v)
        for _ in range(rounds):
            est._advance(A, eps)
        x = est.x
    return x[..., 0] if scalar else x
