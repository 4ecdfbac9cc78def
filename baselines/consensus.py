"""Distributed estimation and average consensus over directed graphs (spec §7, thesis Ch. 5).

Three algorithms, all purely broadcast (robot ``i`` uses only what its in-neighbours
broadcast, its own incoming weights ``a_ij`` and its own initial value; never its
out-neighbours or out-degree, spec §7 constraint (iv)):

* **Left-eigenvector estimation** (spec §7.3, Qu-Li-Lewis): ``Z[k+1] = P Z[k]``,
  ``Z[0] = I``; row ``i`` is robot ``i``'s estimate ``z_i`` of ``gamma^T`` and
  ``z_ii -> gamma_i`` on strongly connected graphs.
* **Finite-time strong-connectivity verification** (spec §7.4): boolean supports
  ``sigma_i`` propagated to round ``n-1``, a flag raised at ``n-1`` if ``sigma_i`` has a
  zero, flags flooded until round ``2(n-1)``, when every robot holds the same verdict.
* **Average consensus concurrent with the estimation** (spec §7.5):
  ``x[k+1] = P x[k] + (w[k+1] - w[k]) * x0`` with ``w_i = 1 / (n z_ii)``; exact average.
  Alternatives: ``"plain"`` (``x[k+1] = P x[k]``, converges to ``gamma^T x0``) and
  ``"balancing"`` (in-weights scaled by ``gamma_i``, ACC 2013 variant; exact only with the
  exact ``gamma``, *not* with the running estimate, spec §7.5).

Each algorithm exists in two forms:

* ``form="matrix"``: matrix products, vectorized over robots and over leading batch axes of
  ``A`` (shape ``(..., n, n)``); :class:`DigraphConsensus` is the same kernel as a per-round
  stateful object for policies that run the estimators through a message channel.
* ``form="message_passing"``: a slow reference in which every robot is simulated
  separately and updates only from its inbox of ``(a_ij, message_j)`` pairs. Tests check
  that both forms agree.

Numerical hygiene (spec §10.10): the support test uses booleans, never ``z > 0``. The
division by ``z_ii`` happens only while ``z_ii`` is guaranteed positive (``k <= 2(n-1)``,
``z_ii >= p_ii^k > 0``) or after a positive verdict, and is further guarded against
underflow by :data:`Z_FLOOR`. If the verdict at round ``2(n-1)`` is "not strongly
connected", the correction stops: ``w`` is frozen and ``x`` falls back to plain consensus
``x[k+1] = P x[k]`` (finite, but not the average). No NaN is produced.

Numerical caveat of the corrected method (found in testing; not stated in the spec): while
``z_ii[k] ~ p_ii^k`` (a robot without short return walks, e.g. on a sparse ring) the weight
``w_i = 1/(n z_ii)`` reaches ``1/(n p_ii^k)`` and ``x`` grows by the same factor before the
correction cancels it; the rounding committed meanwhile stays in the result. On a pure
directed ring with ``epsilon = 0.9/d_max`` (``p_ii = 0.1``) the final error is ~1e-10 for
``n = 8``, ~1e-6 for ``n = 12`` and O(10) for ``n = 20``; with ``epsilon = 0.5/d_max`` it is
below 1e-11 for ``n = 20``. The S6 graphs (ring plus chords) are unaffected (~1e-14 up to
``n = 100``). Prefer a smaller ``epsilon`` (larger ``p_ii``) on sparse graphs.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_marl.core.comm import default_epsilon, perron_matrix, validate_adjacency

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

METHODS = ("corrected", "plain", "balancing")
"""Average-consensus methods accepted by :func:`average_consensus`."""

FORMS = ("matrix", "message_passing")
"""Implementation forms accepted by the public functions."""

Z_FLOOR = 1e-150
"""Below this ``z_ii`` the weight ``w_i = 1/(n z_ii)`` is not updated (underflow guard)."""


# --------------------------------------------------------------------------- validation


def _check_int(value: object, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
    return int(value)


def _check_choice(value: object, name: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}; got {value!r}")
    return str(value)


def verification_rounds(n_bound: int) -> int:
    """Round ``2(n_bound - 1)`` at which every robot's verdict is final (spec §7.4)."""
    return 2 * (_check_int(n_bound, "n_bound", 1) - 1)


def _resolve_n_bound(n_bound: int | None, n: int) -> int:
    if n_bound is None:
        return n
    n_bound = _check_int(n_bound, "n_bound", 1)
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


def _inverse_weight(
    zii: NDArray[np.float64], n: int, w_prev: NDArray[np.float64], allowed: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """``w_i = 1/(n z_ii)`` where allowed and ``z_ii > Z_FLOOR``; else keep ``w_prev``."""
    ok = allowed & (zii > Z_FLOOR)
    return np.where(ok, 1.0 / (n * np.where(ok, zii, 1.0)), w_prev)


# --------------------------------------------------------------------------- matrix form


class DigraphConsensus:
    """Per-round state of the §7.3-§7.5 estimators, vectorized over robots and batches.

    One object runs, in lock-step, the left-eigenvector estimate ``z``, the support
    ``sigma`` and ``flag`` of the verification, and the consensus value ``x`` of the chosen
    method. Each :meth:`step` is one synchronous broadcast round over the adjacency that was
    actually delivered in that round (it may change between rounds, e.g. after
    :func:`swarm_marl.core.comm.drop_packets`; the guarantees of spec §7 then no longer
    hold, A5.1).

    Example::

        est = DigraphConsensus(method="corrected").init(x0)   # x0: (n,) or (..., n, m)
        for _ in range(rounds):
            est.step(A)                                        # A: (..., n, n), this round
        est.x, est.gamma_hat, est.verdict

    Attributes:
        z: ``(..., n, n)`` estimates, row ``i`` is robot ``i``'s ``z_i`` (Eq. §7.3).
        sigma: ``(..., n, n)`` bool supports (tracked during the verification phase, i.e. up
            to round ``2(n_bound - 1)``; on a fixed graph they are final after ``n - 1``).
        flag: ``(..., n)`` bool "some robot cannot reach someone" flags (spec §7.4).
        w: ``(..., n)`` weights ``1/(n z_ii)`` of the corrected method.
        x0: ``(..., n, m)`` initial values.
        round: number of rounds performed.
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
            method: ``"corrected"`` (spec §7.5, exact), ``"plain"`` or ``"balancing"``.
            epsilon: common step size (A5.4), checked against each round's ``A``;
                ``None`` uses ``0.9 / d_max`` of each round's ``A``.
            n_bound: known upper bound ``n_bar >= n`` for the finite-time test (§10.9);
                ``None`` uses ``n``.
            gamma: exact ``gamma`` for ``method="balancing"``; ``None`` uses the running
                estimate ``z_ii`` (not exact, spec §7.5).
        """
        self.method = _check_choice(method, "method", METHODS)
        self.epsilon = epsilon
        self._n_bound_arg = n_bound
        self._gamma_arg = gamma
        self.round = 0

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
        if n is not None and _check_int(n, "n", 1) != x0v.shape[-2]:
            raise ValueError(f"n = {n} does not match x0's robot axis of length {x0v.shape[-2]}")
        if not np.all(np.isfinite(x0v)):
            raise ValueError("x0 must be finite (no NaN or inf)")
        self.n = x0v.shape[-2]
        self.batch_shape = x0v.shape[:-2]
        self.n_bound = _resolve_n_bound(self._n_bound_arg, self.n)
        self._gamma = _check_gamma(self._gamma_arg, self.method, self.batch_shape + (self.n,))
        eye = np.eye(self.n)
        self.z = np.broadcast_to(eye, self.batch_shape + eye.shape).copy()
        self.sigma = self.z > 0
        self.flag = np.zeros(self.batch_shape + (self.n,), dtype=bool)
        self.w = np.full(self.batch_shape + (self.n,), 1.0 / self.n)
        self.x0 = x0v.copy()
        self._x = self.w[..., None] * self.x0 if self.method == "corrected" else self.x0.copy()
        self.round = 0
        self._verdict: NDArray[np.bool_] | None = None
        self._end_of_round_checks()
        return self

    @property
    def x(self) -> NDArray[np.float64]:
        """Consensus values, same layout as the ``x0`` given to :meth:`init`."""
        return self._x[..., 0] if self._scalar else self._x

    @property
    def gamma_hat(self) -> NDArray[np.float64]:
        """Own components ``z_ii``: robot ``i``'s estimate of ``gamma_i``, ``(..., n)``."""
        return np.diagonal(self.z, axis1=-2, axis2=-1).copy()

    @property
    def reaches_me(self) -> NDArray[np.bool_]:
        """``sigma_i`` all ones: every robot reaches robot ``i`` (local answer, §7.4)."""
        return self.sigma.all(axis=-1)

    @property
    def verdict(self) -> NDArray[np.bool_] | None:
        """Per-robot verdict ``True`` = strongly connected, from round ``2(n_bound-1)`` on."""
        return None if self._verdict is None else self._verdict.copy()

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
        if not hasattr(self, "z"):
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
        return self._advance(A, perron_matrix(A, eps))

    def _advance(self, A: NDArray[np.float64], P: NDArray[np.float64]) -> DigraphConsensus:
        """The round's update from a validated ``A`` and its Perron matrix ``P``."""
        z_new = P @ self.z
        if self.round < verification_rounds(self.n_bound):
            hears = (A > 0).astype(float)
            self.sigma = self.sigma | (hears @ self.sigma.astype(float) > 0)
            self.flag = self.flag | (hears @ self.flag[..., None].astype(float) > 0)[..., 0]
        self._x = self._consensus_step(P, z_new)
        self.z = z_new
        self.round += 1
        self._end_of_round_checks()
        return self

    def _consensus_step(
        self, P: NDArray[np.float64], z_new: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        Px = P @ self._x
        if self.method == "plain":
            return Px
        if self.method == "balancing":
            g = self.gamma_hat if self._gamma is None else self._gamma
            return self._x + g[..., None] * (Px - self._x)
        allowed = np.full(self.w.shape, self.round < verification_rounds(self.n_bound))
        if self._verdict is not None:
            allowed |= self._verdict
        zii_new = np.diagonal(z_new, axis1=-2, axis2=-1)
        w_new = _inverse_weight(zii_new, self.n, self.w, allowed)
        x_new = Px + (w_new - self.w)[..., None] * self.x0
        self.w = w_new
        return x_new

    def _end_of_round_checks(self) -> None:
        """Local support check at round ``n_bound-1``; verdict at ``2(n_bound-1)``."""
        if self.round == self.n_bound - 1:
            self.flag = self.flag | ~self.sigma.all(axis=-1)
        if self.round == verification_rounds(self.n_bound):
            self._verdict = ~self.flag


# --------------------------------------------------------------------------- message passing


@dataclass
class _Broadcast:
    """What robot ``j`` broadcasts in one round (spec §7.5: ``z_j, x_j, sigma_j, flag_j``)."""

    z: NDArray[np.float64]
    sigma: NDArray[np.bool_]
    flag: bool
    x: NDArray[np.float64]


@dataclass
class _LocalRobot:
    """One robot of the message-passing reference; knows only its own data (A5.3-A5.5)."""

    index: int
    n: int
    n_bound: int
    epsilon: float
    method: str
    x0: NDArray[np.float64]
    gamma_i: float | None
    z: NDArray[np.float64]
    sigma: NDArray[np.bool_]
    flag: bool
    w: float
    x: NDArray[np.float64]
    round: int = 0
    verdict: bool | None = None

    @classmethod
    def start(cls, index: int, n: int, n_bound: int, epsilon: float, method: str,
              x0: NDArray[np.float64], gamma_i: float | None) -> _LocalRobot:
        e = np.zeros(n)
        e[index] = 1.0
        x = x0 / n if method == "corrected" else x0.copy()
        robot = cls(index, n, n_bound, epsilon, method, x0.copy(), gamma_i, e, e > 0, False,
                    1.0 / n, x)
        robot._end_of_round_checks()
        return robot

    def broadcast(self) -> _Broadcast:
        return _Broadcast(self.z.copy(), self.sigma.copy(), self.flag, self.x.copy())

    def update(self, inbox: list[tuple[float, _Broadcast]]) -> None:
        """One round from the in-neighbours' messages and the own incoming weights ``a_ij``."""
        eps, i = self.epsilon, self.index
        p_ii = 1.0 - eps * sum(a for a, _ in inbox)
        z_new = p_ii * self.z + sum((eps * a * m.z for a, m in inbox), np.zeros(self.n))
        px = p_ii * self.x + sum((eps * a * m.x for a, m in inbox), np.zeros_like(self.x))
        r_final = verification_rounds(self.n_bound)
        if self.round < r_final:
            for _, m in inbox:
                self.sigma = self.sigma | m.sigma
                self.flag = self.flag or m.flag
        if self.method == "plain":
            x_new = px
        elif self.method == "balancing":
            g = self.z[i] if self.gamma_i is None else self.gamma_i
            x_new = self.x + g * (px - self.x)
        else:
            allowed = self.round < r_final or bool(self.verdict)
            ok = allowed and z_new[i] > Z_FLOOR
            w_new = 1.0 / (self.n * z_new[i]) if ok else self.w
            x_new = px + (w_new - self.w) * self.x0
            self.w = w_new
        self.z, self.x = z_new, x_new
        self.round += 1
        self._end_of_round_checks()

    def _end_of_round_checks(self) -> None:
        if self.round == self.n_bound - 1:
            self.flag = self.flag or not bool(self.sigma.all())
        if self.round == verification_rounds(self.n_bound):
            self.verdict = not self.flag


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
        _LocalRobot.start(i, n, n_bound, epsilon, method, x0v[i],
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
    perron_matrix(A, epsilon)  # validates epsilon against 1/d_max
    return A, float(default_epsilon(A) if epsilon is None else epsilon)


# --------------------------------------------------------------------------- public API


def estimate_left_eigenvector(
    A: ArrayLike, rounds: int, epsilon: ArrayLike | None = None, form: str = "matrix"
) -> NDArray[np.float64]:
    """Left-eigenvector estimates after ``rounds`` rounds (spec §7.3): ``Z = P^rounds``.

    Args:
        A: weighted adjacency ``(..., n, n)`` (batched in the matrix form).
        rounds: number of rounds ``K >= 0``.
        epsilon: step size in ``(0, 1/d_max)``; ``None`` gives ``0.9 / d_max``.
        form: ``"matrix"`` or ``"message_passing"`` (single graph only).

    Returns:
        ``Z`` of shape ``(..., n, n)``: row ``i`` is robot ``i``'s estimate of ``gamma^T``;
        rows sum to 1 and ``Z[i, i] > 0`` for every ``K`` (spec §7.3).
    """
    form = _check_choice(form, "form", FORMS)
    rounds = _check_int(rounds, "rounds", 0)
    if form == "message_passing":
        A, eps = _message_passing_inputs(A, epsilon)
        robots = _simulate_robots(A, np.zeros((A.shape[0], 1)), rounds, eps, "plain",
                                  A.shape[0], None)
        return np.stack([robot.z for robot in robots])
    A = validate_adjacency(A)
    P = perron_matrix(A, epsilon)
    Z = np.broadcast_to(np.eye(A.shape[-1]), A.shape).copy()
    for _ in range(rounds):
        Z = P @ Z
    return Z


@dataclass(frozen=True)
class VerificationHistory:
    """Per-round record of the finite-time verification (spec §7.4), for plots and tests.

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
    """Run the §7.4 verification for ``2(n_bound-1)`` rounds and record every round.

    Args:
        A: weighted adjacency ``(..., n, n)``.
        n_bound: known bound ``n_bar >= n`` (§10.9); ``None`` uses ``n``.

    Returns:
        A :class:`VerificationHistory`.
    """
    A = validate_adjacency(A)
    n = A.shape[-1]
    est = DigraphConsensus(method="plain", n_bound=n_bound).init(np.zeros(A.shape[:-1] + (1,)))
    P = perron_matrix(A)
    sigma, flag = [est.sigma.copy()], [est.flag.copy()]
    for _ in range(verification_rounds(est.n_bound)):
        est._advance(A, P)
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
    """Each robot's verdict after ``2(n_bound-1)`` rounds (spec §7.4); ``True`` = SC.

    All robots reach the same verdict, and it equals the true strong connectivity of the
    graph (reconstructed Thm 5.2.1 and the notification claim of spec §7.4).

    Args:
        A: weighted adjacency ``(..., n, n)`` (batched in the matrix form).
        n_bound: known bound ``n_bar >= n`` (§10.9); ``None`` uses ``n``.
        form: ``"matrix"`` or ``"message_passing"`` (single graph only).

    Returns:
        ``(..., n)`` bool verdicts.
    """
    form = _check_choice(form, "form", FORMS)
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
    """Consensus values after ``rounds`` rounds, run concurrently with §7.3 (spec §7.5).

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
          used from ``k = 0``, which is **not exact** (spec §7.5).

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
    method = _check_choice(method, "method", METHODS)
    form = _check_choice(form, "form", FORMS)
    rounds = _check_int(rounds, "rounds", 0)
    A = validate_adjacency(A)
    n = A.shape[-1]
    x0v, scalar = _split_values(x0, A.ndim - 2, n)
    if form == "message_passing":
        A, eps = _message_passing_inputs(A, epsilon)
        g = _check_gamma(gamma, method, (n,))
        robots = _simulate_robots(A, x0v, rounds, eps, method, _resolve_n_bound(n_bound, n), g)
        x = np.stack([robot.x for robot in robots])
    else:
        P = perron_matrix(A, epsilon)
        est = DigraphConsensus(method, epsilon, n_bound, gamma).init(x0v)
        for _ in range(rounds):
            est._advance(A, P)
        x = est.x
    return x[..., 0] if scalar else x
