"""Directed communication graphs for robot swarms: link models, step sizes, consensus rounds.

Pure numpy kernels, vectorized over leading batch axes: positions ``pos`` have shape
``(..., n, d)`` and adjacency matrices shape ``(..., n, n)``.

Convention (docs/theory.md §5.1.1, §10.8): the weighted adjacency has ``A[..., i, j] > 0`` iff robot
``i`` **receives** from robot ``j`` (``j`` is an in-neighbour of ``i``), and
``A[..., i, i] = 0``. Degrees are weighted **in**-degrees (row sums,
:func:`swarm_marl.core.graphs.degree`), the Laplacian is ``L = diag(d) - A`` (row sums zero,
:func:`swarm_marl.core.graphs.laplacian`) and the Perron matrix is ``P = I - epsilon L`` with
``0 < epsilon < 1/d_max`` (theory §5.1.3, :func:`resolve_epsilon`).

Link models (theory §11.6):

* :func:`range_adjacency`: robot ``i`` hears robot ``j`` iff ``||x_i - x_j|| <= R_j``,
  where ``R_j`` is ``j``'s own transmission range; heterogeneous ranges give one-way links.
* :func:`path_loss_adjacency`: log-distance path loss with log-normal shadowing, drawn per
  directed link (thesis §6.2, RSSI chapter); ``i`` hears ``j`` iff the received power is at
  least the receiver sensitivity. :func:`tx_power_for_range` sets a sender's power from
  the nominal range it should have.
* :func:`drop_packets`: independent per-link packet loss for one round, from a generator
  or from the counter-based :func:`link_uniforms` (a pure function of seed, round, link).

Consensus (theory §5.2-§5.3): :func:`consensus_start` and :func:`consensus_round` are the one
kernel of the left-eigenvector estimation, the finite-time strong-connectivity verification
and the corrected average consensus, run by every robot on what it heard in a round; the
matrix form, the per-robot message-passing form and the ``consensus_rendezvous`` policy of
:mod:`baselines` all call it. :func:`consensus_message_size` and
:func:`consensus_message_slices` give the float layout of one broadcast in the
``rendezvous`` scenario's message channel.

:func:`is_strongly_connected` and :func:`left_perron_vector` are exact centralised
references for metrics, tests and analysis, not something a robot could compute.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from swarm_marl.core._validate import (
    check_array,
    check_choice,
    check_generator,
    check_int,
    check_real,
)
from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.graphs import degree, laplacian

__all__ = [
    "CONSENSUS_METHODS",
    "DEFAULT_EPSILON_FRACTION",
    "EMPTY_GRAPH_EPSILON",
    "NEAR_FIELD_DISTANCE",
    "STRONG_CLOSURE_MAX_N",
    "Z_FLOOR",
    "ConsensusMessage",
    "ConsensusState",
    "consensus_message",
    "consensus_message_size",
    "consensus_message_slices",
    "consensus_round",
    "consensus_start",
    "consensus_verdict",
    "default_epsilon",
    "drop_packets",
    "is_strongly_connected",
    "left_perron_vector",
    "link_uniforms",
    "path_loss_adjacency",
    "range_adjacency",
    "resolve_epsilon",
    "ring_with_chords",
    "rssi",
    "tx_power_for_range",
    "validate_adjacency",
    "verification_rounds",
]

DEFAULT_EPSILON_FRACTION = 0.9
"""Default step size as a fraction of ``1/d_max`` (theory §5.1.3: "a practical choice")."""

EMPTY_GRAPH_EPSILON = 0.5
"""Step size used when ``d_max == 0`` (no links: ``L = 0``, ``P = I`` for any epsilon)."""

# Log-distance path-loss defaults. The thesis' fitted values (§6.2) are not recoverable
# [U]; these are typical of a 2.4 GHz IEEE 802.15.4 radio such as the SAETTA robots carry.
_TX_POWER_DBM = 0.0  # transmit power
_PATH_LOSS_EXPONENT = 3.0  # 2 = free space; 2.7-3.5 cluttered indoor / ground-level outdoor
_REFERENCE_LOSS_DB = 40.0  # free-space loss at d0 = 1 m and 2.4 GHz: 20 log10(4 pi d0 / lambda)
_SHADOWING_STD_DB = 4.0  # log-normal shadowing standard deviation
_SENSITIVITY_DBM = -85.0  # receiver sensitivity (nominal range 10**(45/30) ~ 31.6 m)

NEAR_FIELD_DISTANCE = 0.1
"""Reference distance ``d0`` (m) for links a few metres long, with each sender's power set
from its nominal range (:func:`tx_power_for_range`): robots closer than 10 cm are treated as
10 cm apart (the near field is not modelled), so a pair that close always hears each other
unless shadowing says otherwise."""

STRONG_CLOSURE_MAX_N = 64
""":func:`is_strongly_connected` tests graphs up to this size by batched boolean squaring
(matrix products), larger ones by one scipy call on the block-diagonal batch graph."""


# --------------------------------------------------------------------------- validation


def _check_positions(pos: ArrayLike) -> NDArray[np.float64]:
    pos = check_array("pos", pos)
    if pos.ndim < 2 or pos.shape[-2] < 1 or pos.shape[-1] < 1:
        raise ValueError(f"pos must have shape (..., n, d) with n, d >= 1; got shape {pos.shape}")
    return pos


def validate_adjacency(A: ArrayLike, name: str = "A") -> NDArray[np.float64]:
    """Check a weighted adjacency and return it as a float array.

    Args:
        A: weighted adjacency of shape ``(..., n, n)``, ``A[..., i, j] > 0`` iff robot ``i``
            receives from robot ``j`` (theory §5.1.1).
        name: parameter name used in error messages.

    Returns:
        ``A`` as a float64 array (not copied when it already is one).

    Raises:
        ValueError: if ``A`` is not a stack of square matrices with ``n >= 1``, has NaN or
            infinite entries, negative weights, or a non-zero diagonal.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim < 2 or A.shape[-1] != A.shape[-2] or A.shape[-1] < 1:
        raise ValueError(f"{name} must have shape (..., n, n) with n >= 1; got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if np.any(A < 0):
        raise ValueError(f"{name} must have non-negative weights (a_ij >= 0); got min {A.min()}")
    if np.any(np.diagonal(A, axis1=-2, axis2=-1) != 0):
        raise ValueError(f"{name} must have a zero diagonal (a_ii = 0, theory §5.1.1)")
    return A


def _positive(name: str, value: float) -> float:
    return check_real(name, value, low=0.0, low_open=True)


def _zero_diagonal(M: NDArray) -> NDArray:
    n = M.shape[-1]
    M[..., np.arange(n), np.arange(n)] = 0
    return M


def _broadcast(value: NDArray, shape: tuple[int, ...], message: str) -> NDArray:
    """``np.broadcast_to(value, shape)``, or a ValueError ``message.format(shape, value.shape)``."""
    try:
        return np.broadcast_to(value, shape)
    except ValueError as err:
        raise ValueError(message.format(shape, value.shape)) from err


def _apply_weights(
    hears: NDArray[np.bool_], weights: ArrayLike | None
) -> NDArray[np.float64]:
    """Adjacency ``a_ij = w_ij`` where ``i`` hears ``j`` (1.0 when ``weights`` is None)."""
    if weights is None:
        return _zero_diagonal(hears.astype(float))
    weights = _broadcast(np.asarray(weights, dtype=float), hears.shape,
                         "weights must broadcast to the adjacency shape {}; got shape {}")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError("weights must be finite and non-negative")
    return _zero_diagonal(np.where(hears, weights, 0.0))


# --------------------------------------------------------------------------- link models


def range_adjacency(
    pos: ArrayLike, ranges: ArrayLike, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Directed range graph: robot ``i`` hears robot ``j`` iff ``||x_i - x_j|| <= R_j``.

    Theory §11.6. ``R_j`` is the transmission range of the *sender* ``j``, so heterogeneous
    ranges make links one-way (a long-range robot is heard by a short-range one that it
    cannot hear).

    Args:
        pos: positions, shape ``(..., n, d)``.
        ranges: transmission ranges ``R_j > 0``, broadcastable to ``(..., n)`` (a scalar
            gives the symmetric disc graph); ``inf`` means "heard by everyone".
        weights: optional link weights ``a_ij >= 0`` broadcastable to ``(..., n, n)``;
            ``None`` gives unit weights.

    Returns:
        Weighted adjacency ``A`` of shape ``(..., n, n)``: ``A[..., i, j]`` is the weight of
        the link ``j -> i`` (0.0 if ``i`` does not hear ``j``), zero diagonal.

    Raises:
        ValueError: on non-finite positions, non-positive or NaN ranges, ranges that do not
            broadcast to ``(..., n)``, or invalid weights.
    """
    pos = _check_positions(pos)
    ranges = _broadcast(np.asarray(ranges, dtype=float), pos.shape[:-1],
                        "ranges must broadcast to (..., n) = {}; got shape {}")
    if np.any(np.isnan(ranges)) or np.any(ranges <= 0):
        raise ValueError("ranges must be > 0 (inf allowed, NaN not)")
    hears = pairwise_distances(pos) <= ranges[..., None, :]
    return _apply_weights(hears, weights)


def tx_power_for_range(
    ranges: ArrayLike,
    path_loss_exponent: float = _PATH_LOSS_EXPONENT,
    reference_loss_db: float = _REFERENCE_LOSS_DB,
    sensitivity_dbm: float = _SENSITIVITY_DBM,
    reference_distance: float = 1.0,
) -> NDArray[np.float64]:
    """Transmit power that gives each sender the nominal (unshadowed) range ``R_j``.

    Inverts the log-distance model of :func:`rssi`:
    ``P_tx,j = S + PL(d0) + 10 n log10(R_j / d0)``, so the mean RSSI at distance ``R_j``
    equals the sensitivity ``S``. With zero shadowing, :func:`path_loss_adjacency` with these
    powers is the :func:`range_adjacency` of ``ranges`` (for ``R_j >= d0``); with shadowing,
    ``PL(d0)`` and ``S`` cancel out and only ``n``, ``d0`` and the shadowing matter.

    Args:
        ranges: nominal ranges ``R_j > 0`` in metres (finite; scalar or per robot).
        path_loss_exponent: path-loss exponent ``n > 0``.
        reference_loss_db: path loss ``PL(d0)`` at the reference distance, in dB.
        sensitivity_dbm: receiver sensitivity in dBm.
        reference_distance: reference distance ``d0 > 0``.

    Returns:
        The transmit power(s) in dBm, same shape as ``ranges``.
    """
    n_exp = _positive("path_loss_exponent", path_loss_exponent)
    d0 = _positive("reference_distance", reference_distance)
    pl0 = check_real("reference_loss_db", reference_loss_db)
    sens = check_real("sensitivity_dbm", sensitivity_dbm)
    ranges = check_array("ranges", ranges)
    if np.any(ranges <= 0):
        raise ValueError(f"ranges must be finite and > 0; got min {ranges.min():g}")
    return sens + pl0 + 10.0 * n_exp * np.log10(ranges / d0)


def rssi(
    pos: ArrayLike,
    rng: np.random.Generator | None = None,
    tx_power_dbm: ArrayLike = _TX_POWER_DBM,
    path_loss_exponent: float = _PATH_LOSS_EXPONENT,
    reference_loss_db: float = _REFERENCE_LOSS_DB,
    shadowing_std_db: float = _SHADOWING_STD_DB,
    reference_distance: float = 1.0,
    shadowing: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Received signal strength of every directed link, log-distance model (thesis §6.2).

    ``RSSI_ij = P_tx,j - PL(d0) - 10 n log10(max(d_ij, d0) / d0) + X_ij`` with
    ``X_ij ~ N(0, sigma^2)`` drawn independently for every ordered pair ``(i, j)``, so the
    links ``i <- j`` and ``j <- i`` fade independently and can be asymmetric. Distances
    below ``d0`` are clamped to ``d0`` (the near field is not modelled; this also keeps
    coincident robots finite). The shadowing is drawn from ``rng``, or given as
    ``shadowing`` (e.g. drawn once per episode and kept while the robots move).

    The defaults (0 dBm, ``n = 3``, ``PL(1 m) = 40 dB``, ``sigma = 4 dB``) are typical of a
    2.4 GHz IEEE 802.15.4 radio; the thesis' fitted values are unknown [U].

    Args:
        pos: positions in metres, shape ``(..., n, d)``.
        rng: generator for the shadowing; may be ``None`` when ``shadowing_std_db == 0``
            or ``shadowing`` is given.
        tx_power_dbm: transmit power of each *sender*, scalar or broadcastable to
            ``(..., n)``.
        path_loss_exponent: ``n > 0``.
        reference_loss_db: ``PL(d0)`` in dB.
        shadowing_std_db: ``sigma >= 0`` in dB (ignored when ``shadowing`` is given).
        reference_distance: ``d0 > 0`` in metres.
        shadowing: pre-drawn ``X_ij`` in dB, broadcastable to ``(..., n, n)``, used instead
            of drawing from ``rng``.

    Returns:
        ``RSSI[..., i, j]`` in dBm: the power robot ``i`` receives from robot ``j``; the
        diagonal is ``-inf`` (a robot does not receive itself).

    Raises:
        ValueError: on invalid parameters (each message names the parameter).
        TypeError: if shadowing is requested and ``rng`` is not a ``numpy.random.Generator``.
    """
    pos = _check_positions(pos)
    n_exp = _positive("path_loss_exponent", path_loss_exponent)
    d0 = _positive("reference_distance", reference_distance)
    pl0 = check_real("reference_loss_db", reference_loss_db)
    sigma = check_real("shadowing_std_db", shadowing_std_db, low=0.0)
    tx = np.asarray(tx_power_dbm, dtype=float)
    if not np.all(np.isfinite(tx)):
        raise ValueError("tx_power_dbm must be finite")
    tx = _broadcast(tx, pos.shape[:-1], "tx_power_dbm must broadcast to (..., n) = {}; got {}")
    dist = np.maximum(pairwise_distances(pos), d0)
    power = tx[..., None, :] - pl0 - 10.0 * n_exp * np.log10(dist / d0)
    if shadowing is not None:
        shadowing = check_array("shadowing", shadowing)
        power = power + _broadcast(shadowing, power.shape,
                                   "shadowing must broadcast to (..., n, n) = {}; got {}")
    elif sigma > 0:
        power = power + check_generator("rng", rng).normal(0.0, sigma, size=power.shape)
    n = power.shape[-1]
    power[..., np.arange(n), np.arange(n)] = -np.inf
    return power


def path_loss_adjacency(
    pos: ArrayLike,
    rng: np.random.Generator | None,
    tx_power_dbm: ArrayLike = _TX_POWER_DBM,
    path_loss_exponent: float = _PATH_LOSS_EXPONENT,
    reference_loss_db: float = _REFERENCE_LOSS_DB,
    shadowing_std_db: float = _SHADOWING_STD_DB,
    sensitivity_dbm: float = _SENSITIVITY_DBM,
    reference_distance: float = 1.0,
    weights: ArrayLike | None = None,
    shadowing: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Directed graph of the links whose RSSI reaches the receiver sensitivity (theory §11.6).

    Robot ``i`` hears robot ``j`` iff ``RSSI_ij >= sensitivity_dbm`` with ``RSSI`` from
    :func:`rssi` (one shadowing draw per directed link, so links can be one-way). With the
    defaults the nominal (unshadowed) range is about 31.6 m; :func:`tx_power_for_range`
    gives the powers of chosen nominal ranges.

    Args:
        pos: positions in metres, shape ``(..., n, d)``.
        rng: generator for the shadowing (``None`` allowed when ``shadowing_std_db == 0``
            or ``shadowing`` is given).
        tx_power_dbm: sender transmit power(s) in dBm, scalar or broadcastable to
            ``(..., n)``.
        path_loss_exponent: ``n > 0``.
        reference_loss_db: ``PL(d0)`` in dB.
        shadowing_std_db: ``sigma >= 0`` in dB.
        sensitivity_dbm: receiver sensitivity in dBm.
        reference_distance: ``d0 > 0`` in metres.
        weights: optional link weights broadcastable to ``(..., n, n)``; ``None`` gives 1.0.
        shadowing: pre-drawn shadowing ``X_ij`` in dB (see :func:`rssi`).

    Returns:
        Weighted adjacency of shape ``(..., n, n)``, zero diagonal.
    """
    sens = check_real("sensitivity_dbm", sensitivity_dbm)
    power = rssi(
        pos,
        rng,
        tx_power_dbm=tx_power_dbm,
        path_loss_exponent=path_loss_exponent,
        reference_loss_db=reference_loss_db,
        shadowing_std_db=shadowing_std_db,
        reference_distance=reference_distance,
        shadowing=shadowing,
    )
    return _apply_weights(power >= sens, weights)


def drop_packets(
    A: ArrayLike,
    rng: np.random.Generator | None,
    loss_prob: ArrayLike,
    uniforms: ArrayLike | None = None,
) -> NDArray:
    """Drop each directed link independently with probability ``loss_prob`` for one round.

    Link ``j -> i`` is kept iff ``u_ij >= loss_prob`` for a uniform ``u_ij`` in ``[0, 1)``,
    drawn from ``rng`` or given as ``uniforms`` (e.g. :func:`link_uniforms`, which keeps
    a simulation step a pure function of its state).

    Args:
        A: weighted adjacency ``(..., n, n)``.
        rng: generator for the loss draws (``None`` when ``uniforms`` is given).
        loss_prob: drop probability in ``[0, 1]``, scalar or broadcastable to ``A``
            (e.g. per receiver ``(..., n, 1)``).
        uniforms: pre-drawn uniforms in ``[0, 1)`` of ``A``'s shape, used instead of ``rng``.

    Returns:
        A copy of ``A`` with the dropped links set to 0 (``loss_prob = 0`` keeps every
        link, ``loss_prob = 1`` drops every link).

    Raises:
        ValueError: on an invalid ``A``, ``loss_prob`` outside ``[0, 1]`` or ``uniforms``
            of the wrong shape.
        TypeError: if ``uniforms`` is None and ``rng`` is not a ``numpy.random.Generator``.
    """
    A = validate_adjacency(A)
    if uniforms is None:
        uniforms = check_generator("rng", rng).random(A.shape)
    else:
        uniforms = check_array("uniforms", uniforms)
        if uniforms.shape != A.shape:
            raise ValueError(f"uniforms must have A's shape {A.shape}; got {uniforms.shape}")
    loss_prob = np.asarray(loss_prob, dtype=float)
    if np.any(np.isnan(loss_prob)) or np.any(loss_prob < 0) or np.any(loss_prob > 1):
        raise ValueError("loss_prob must lie in [0, 1]")
    loss_prob = _broadcast(loss_prob, A.shape, "loss_prob must broadcast to A's shape {}; got {}")
    keep = uniforms >= loss_prob  # u is in [0, 1): p=0 keeps, p=1 drops
    return np.where(keep, A, 0.0)


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        x = x + _GOLDEN
        x = (x ^ (x >> np.uint64(30))) * _MIX1
        x = (x ^ (x >> np.uint64(27))) * _MIX2
    return x ^ (x >> np.uint64(31))


def link_uniforms(seed: ArrayLike, t: ArrayLike, n: int) -> NDArray[np.float64]:
    """Counter-based uniforms in ``[0, 1)`` per swarm, round and directed link, ``(B, n, n)``.

    ``u[b, i, j] = H(seed_b, t_b, i, j)`` with the splitmix64 mixer: no generator state, so
    a simulation step that draws its packet losses here stays a pure function of its state
    (the per-swarm ``seed`` lives in the state) and a batched step draws exactly what the
    per-swarm steps draw. Feed them to :func:`drop_packets` as ``uniforms``.

    Args:
        seed: ``(B,)`` uint64 per-swarm seeds.
        t: ``(B,)`` round indices.
        n: number of robots.
    """
    seed = np.asarray(seed, np.uint64)
    t = np.asarray(t).astype(np.uint64)
    with np.errstate(over="ignore"):
        key = _splitmix64(seed ^ _splitmix64(t))
        link = np.arange(n * n, dtype=np.uint64).reshape(n, n) * _GOLDEN
        z = _splitmix64(_splitmix64(key[:, None, None] + link))
    return (z >> np.uint64(11)).astype(np.float64) * (2.0**-53)


def ring_with_chords(
    n: int,
    rng: np.random.Generator,
    chord_prob: float = 0.15,
    weight_range: tuple[float, float] = (0.1, 1.0),
) -> NDArray[np.float64]:
    """Strongly connected test digraph of theory §8 row S6: directed ring plus random chords.

    Robot ``i`` hears robot ``i - 1 (mod n)`` (the ring makes the graph strongly connected);
    every other ordered pair ``(i, j)``, ``i != j``, is a chord ``j -> i`` with probability
    ``chord_prob``. Weights are ``U(weight_range)``.

    Args:
        n: number of robots, ``n >= 1`` (``n = 1`` gives the empty 1x1 graph).
        rng: generator for chords and weights.
        chord_prob: chord probability in ``[0, 1]``.
        weight_range: ``(low, high)`` with ``0 < low <= high``.

    Returns:
        Weighted adjacency of shape ``(n, n)``.
    """
    n = check_int("n", n, low=1)
    chord_prob = check_real("chord_prob", chord_prob, low=0.0, high=1.0)
    low, high = (float(v) for v in weight_range)
    if not (0 < low <= high and np.isfinite(high)):
        raise ValueError(f"weight_range must satisfy 0 < low <= high < inf; got {weight_range}")
    rng = check_generator("rng", rng)
    edges = rng.random((n, n)) < chord_prob
    idx = np.arange(n)
    edges[idx, (idx - 1) % n] = True
    edges[idx, idx] = False
    return np.where(edges, rng.uniform(low, high, size=(n, n)), 0.0)


# --------------------------------------------------------------------------- step size


def default_epsilon(A: ArrayLike) -> NDArray[np.float64]:
    """Default step size ``0.9 / d_max`` (theory §5.1.3), per graph of the batch.

    If a graph has no links (``d_max == 0``) then ``L = 0`` and every ``epsilon > 0`` gives
    ``P = I``; :data:`EMPTY_GRAPH_EPSILON` (0.5) is returned for it.

    Returns:
        Array of shape ``A.shape[:-2]`` (0-d for one graph).
    """
    d_max = degree(validate_adjacency(A)).max(axis=-1)
    safe = np.where(d_max > 0, d_max, 1.0)
    return np.where(d_max > 0, DEFAULT_EPSILON_FRACTION / safe, EMPTY_GRAPH_EPSILON)


def resolve_epsilon(A: ArrayLike, epsilon: ArrayLike | None = None) -> NDArray[np.float64]:
    """The step size of each graph: ``epsilon`` checked, or :func:`default_epsilon` if None.

    For ``0 < epsilon < 1/d_max`` (strict, theory §5.1.3) the Perron matrix
    ``P = I - epsilon L`` is non-negative and row-stochastic with ``p_ii = 1 - epsilon d_i > 0``;
    :func:`consensus_round` applies it row by row.

    Args:
        A: weighted adjacency ``(..., n, n)``.
        epsilon: a scalar or an array of the batch shape ``A.shape[:-2]``; ``None`` gives
            :func:`default_epsilon` (``0.9 / d_max``, or 0.5 for an empty graph).

    Returns:
        ``epsilon`` per graph, shape ``A.shape[:-2]`` (0-d for one graph).

    Raises:
        ValueError: if ``epsilon`` is not in ``(0, 1/d_max)`` (message names ``epsilon``,
            the value and the allowed range) or ``A`` is invalid.
    """
    A = validate_adjacency(A)
    if epsilon is None:
        return default_epsilon(A)
    return _check_epsilon(epsilon, degree(A).max(axis=-1))


def _check_epsilon(epsilon: ArrayLike, d_max: NDArray[np.float64]) -> NDArray[np.float64]:
    eps = _broadcast(np.asarray(epsilon, dtype=float), d_max.shape,
                     "epsilon must be a scalar or broadcast to the batch shape {}; got shape {}")
    bad = ~np.isfinite(eps) | (eps <= 0) | (eps * d_max >= 1.0)
    if np.any(bad):
        first = np.argwhere(bad)[0] if bad.ndim else ()
        value, dm = eps[tuple(first)], d_max[tuple(first)]
        bound = "inf (graph has no links)" if dm == 0 else f"1/d_max = {1.0 / dm:.6g}"
        raise ValueError(
            f"epsilon must satisfy 0 < epsilon < {bound} (strict, theory §5.1.3); got {value:.6g}"
        )
    return eps


# --------------------------------------------------------------------------- references


def is_strongly_connected(A: ArrayLike) -> bool | NDArray[np.bool_]:
    """Exact centralised test of strong connectivity of a batch of digraphs.

    With ``R = (A > 0) | I``, ``R^k[i, j] > 0`` iff there is a path ``j -> i`` of length at
    most ``k``, so a graph is strongly connected iff ``R^(n-1)`` is all positive (theory §5.2.1):
    ``ceil(log2(n - 1))`` batched boolean squarings for ``n <=``
    :data:`STRONG_CLOSURE_MAX_N`, else one scipy strong-components call on the
    block-diagonal graph of the whole batch. No Python loop over graphs either way.

    Args:
        A: weighted adjacency ``(..., n, n)``; only the support ``A > 0`` matters.

    Returns:
        A Python ``bool`` for one graph, else a bool array of shape ``A.shape[:-2]``. A
        single robot counts as strongly connected.
    """
    A = validate_adjacency(A)
    n = A.shape[-1]
    if n <= STRONG_CLOSURE_MAX_N:
        reach = ((A > 0) | np.eye(n, dtype=bool)).astype(np.float32)
        for _ in range(math.ceil(math.log2(max(n - 1, 1)))):
            reach = ((reach @ reach) > 0).astype(np.float32)
        out = np.all(reach > 0, axis=(-2, -1))
    else:
        flat = A.reshape((-1, n, n)) > 0
        b = flat.shape[0]
        g, i, j = np.nonzero(flat)
        graph = csr_matrix((np.ones(len(g), np.int8), (g * n + i, g * n + j)),
                           shape=(b * n, b * n))
        labels = connected_components(graph, directed=True, connection="strong")[1]
        labels = labels.reshape(b, n)
        out = np.all(labels == labels[:, :1], axis=1).reshape(A.shape[:-2])
    return bool(out) if out.ndim == 0 else out


def left_perron_vector(M: ArrayLike, kind: str = "adjacency") -> NDArray[np.float64]:
    """Reference left eigenvector ``gamma`` with ``gamma^T L = 0``, ``1^T gamma = 1``.

    Computed with ``numpy.linalg.eig`` of ``L^T`` (eigenvalue closest to 0) or of ``P^T``
    (eigenvalue closest to 1), normalised to sum 1 (theory §9 item 11). ``gamma`` is unique
    and positive when the graph is strongly connected; when 0 is not a simple eigenvalue of
    ``L`` (several root components) the returned null vector is one of many.

    Args:
        M: a weighted adjacency ``A`` (``kind="adjacency"``) or a row-stochastic matrix
            ``P`` (``kind="perron"``), shape ``(..., n, n)``.
        kind: ``"adjacency"`` or ``"perron"``.

    Returns:
        ``gamma`` of shape ``(..., n)``.
    """
    if kind == "adjacency":
        T, target = np.swapaxes(laplacian(validate_adjacency(M, "M")), -1, -2), 0.0
    elif kind == "perron":
        P = np.asarray(M, dtype=float)
        if P.ndim < 2 or P.shape[-1] != P.shape[-2] or not np.all(np.isfinite(P)):
            raise ValueError(f"M must be a finite (..., n, n) matrix; got shape {P.shape}")
        T, target = np.swapaxes(P, -1, -2), 1.0
    else:
        raise ValueError(f"kind must be one of 'adjacency', 'perron'; got {kind!r}")
    vals, vecs = np.linalg.eig(T)
    k = np.argmin(np.abs(vals - target), axis=-1)
    v = np.take_along_axis(vecs, k[..., None, None], axis=-1)[..., 0].real
    return v / v.sum(axis=-1, keepdims=True)


# --------------------------------------------------------------------------- consensus (theory §5.2-§5.3)

CONSENSUS_METHODS = ("corrected", "plain", "balancing")
"""Average-consensus methods of :func:`consensus_round` (theory §5.3)."""

Z_FLOOR = 1e-150
"""Below this ``z_ii`` the weight ``w_i = 1/(n z_ii)`` is not updated (underflow guard)."""


def verification_rounds(n_bound: int) -> int:
    """Round ``2(n_bound - 1)`` at which every robot's verdict is final (theory §5.2.2)."""
    return 2 * (check_int("n_bound", n_bound, low=1) - 1)


def consensus_message_size(n_agents: int, value_dim: int) -> int:
    """Floats of one :class:`ConsensusMessage` in a float32 channel: ``3n + 2m + 1``.

    Layout (:func:`consensus_message_slices`)
    ``[z_hi (n) | z_lo (n) | x_hi (m) | x_lo (m) | sigma (n) | flag (1)]``: the
    left-eigenvector estimate z_i and the consensus value x_i as float32 (hi, lo) pairs
    (``hi = fl32(v)``, ``lo = fl32(v - hi)``), the boolean support sigma_i and the flag of
    the verification (theory §5.2-§5.3). The ``rendezvous`` scenario's default message size.
    """
    return 3 * check_int("n_agents", n_agents, low=1) + 2 * check_int("value_dim", value_dim,
                                                                       low=1) + 1


def consensus_message_slices(n_agents: int, value_dim: int) -> dict[str, slice]:
    """Slices ``z_hi, z_lo, x_hi, x_lo, sigma, flag`` of the layout of
    :func:`consensus_message_size` (``n = n_agents``, ``m = value_dim``)."""
    n, m = n_agents, value_dim
    size = consensus_message_size(n, m)
    return {"z_hi": slice(0, n), "z_lo": slice(n, 2 * n), "x_hi": slice(2 * n, 2 * n + m),
            "x_lo": slice(2 * n + m, 2 * n + 2 * m), "sigma": slice(2 * n + 2 * m, size - 1),
            "flag": slice(size - 1, size)}


class ConsensusState(NamedTuple):
    """What every robot keeps between rounds of the theory §5.2-§5.3 estimators.

    Shapes: ``...`` batch axes, ``r`` robots held (usually the whole swarm, ``r = n``; one
    robot in the message-passing form), ``n`` robots in the swarm, ``m`` values per robot.

    Attributes:
        index: ``(..., r)`` int, each robot's own index ``i`` in the swarm (A5.3).
        round: ``(..., r)`` int, rounds performed (``k``).
        z: ``(..., r, n)`` left-eigenvector estimates ``z_i`` (theory §5.2).
        sigma: ``(..., r, n)`` bool supports ``sigma_i`` (theory §5.2.1).
        flag: ``(..., r)`` bool "somebody cannot reach somebody" flags (theory §5.2.2).
        w: ``(..., r)`` weights ``w_i = 1/(n z_ii)`` of the corrected method (theory §5.3).
        x0: ``(..., r, m)`` initial values ``x_i(0)``.
        x: ``(..., r, m)`` consensus values ``x_i``.
    """

    index: NDArray[np.int64]
    round: NDArray[np.int64]
    z: NDArray[np.float64]
    sigma: NDArray[np.bool_]
    flag: NDArray[np.bool_]
    w: NDArray[np.float64]
    x0: NDArray[np.float64]
    x: NDArray[np.float64]


class ConsensusMessage(NamedTuple):
    """What a robot broadcasts each round (theory §5.3): ``z_j, x_j, sigma_j, flag_j``.

    As an inbox (the ``inbox`` of :func:`consensus_round`) the fields carry a slot axis
    ``K`` before their own: ``z (..., K, n)``, ``x (..., K, m)``, ``sigma (..., K, n)``,
    ``flag (..., K)``, shared by every receiver; or, with ``per_receiver=True``, each
    receiver's own slots ``z (..., r, K, n)`` ... ``flag (..., r, K)``.
    """

    z: NDArray[np.float64]
    x: NDArray[np.float64]
    sigma: NDArray[np.bool_]
    flag: NDArray[np.bool_]


def consensus_message(state: ConsensusState) -> ConsensusMessage:
    """The broadcasts of the robots of ``state`` (the shared inbox of the whole swarm)."""
    return ConsensusMessage(state.z, state.x, state.sigma, state.flag)


def _own(M: NDArray, index: NDArray) -> NDArray:
    """``M[..., r, index_r]``: each robot's own component, shape ``(..., r)``."""
    return np.take_along_axis(M, index[..., None], axis=-1)[..., 0]


def _mix(p: NDArray[np.float64], values: NDArray, per_receiver: bool) -> NDArray[np.float64]:
    """``sum_k p[..., r, k] values[..., k, :]``: the weighted sum of each receiver's inbox."""
    values = values.astype(np.float64, copy=False)
    if per_receiver:
        return np.einsum("...k,...kc->...c", p, values)
    return p @ values


def _round_checks(state: ConsensusState, n_bound: int) -> ConsensusState:
    """End of a round: the local support check at round ``n_bound - 1`` (theory §5.2.1)."""
    check = state.round == n_bound - 1
    if not np.any(check):
        return state
    return state._replace(flag=state.flag | (check & ~state.sigma.all(axis=-1)))


def consensus_start(
    x0: ArrayLike,
    n: int | None = None,
    index: ArrayLike | None = None,
    method: str = "corrected",
    n_bound: int | None = None,
) -> ConsensusState:
    """Round 0: ``z_i = sigma_i = e_i``, ``flag_i = 0``, ``w_i = 1/n``, ``x_i = w_i x_i(0)``.

    (``x_i = x_i(0)`` for the ``"plain"`` and ``"balancing"`` methods.)

    Args:
        x0: initial values ``(..., r, m)`` of the ``r`` robots held.
        n: robots in the swarm; ``None`` gives ``r`` (every robot is held).
        index: ``(..., r)`` own indices in ``[0, n)``; ``None`` gives ``0 .. r-1``.
        method: one of :data:`CONSENSUS_METHODS`.
        n_bound: known bound ``n_bar >= n`` of the verification (theory §10.9); ``None`` gives ``n``.

    Returns:
        The :class:`ConsensusState` after the end-of-round checks of round 0.
    """
    check_choice("method", method, CONSENSUS_METHODS)
    x0 = np.array(x0, dtype=float)  # a copy: the state never aliases the caller's array
    r = x0.shape[-2]
    n = r if n is None else n
    shape = x0.shape[:-1]
    index = np.broadcast_to(np.arange(r) if index is None else np.asarray(index), shape)
    z = np.eye(n)[index]
    w = np.full(shape, 1.0 / n)
    x = w[..., None] * x0 if method == "corrected" else x0.copy()
    state = ConsensusState(index, np.zeros(shape, np.int64), z, z > 0, np.zeros(shape, bool), w,
                           x0, x)
    return _round_checks(state, n if n_bound is None else n_bound)


def consensus_verdict(
    state: ConsensusState, n_bound: int | None = None
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(decided, verdict)`` per robot: from round ``2(n_bound - 1)`` on, the verdict
    "strongly connected" is ``not flag_i`` (theory §5.2.2); ``verdict`` is False while undecided."""
    nb = state.z.shape[-1] if n_bound is None else n_bound
    decided = state.round >= 2 * (nb - 1)
    return decided, decided & ~state.flag


def consensus_round(
    state: ConsensusState,
    weights: ArrayLike,
    inbox: ConsensusMessage,
    epsilon: ArrayLike,
    method: str = "corrected",
    n_bound: int | None = None,
    gamma: ArrayLike | None = None,
    per_receiver: bool = False,
) -> ConsensusState:
    """One synchronous broadcast round of every robot held in ``state`` (theory §5.2-§5.3).

    Robot ``i`` uses only its inbox (the messages heard this round and its own incoming
    weights ``a_ik``, A5.5), its own state and its own step size ``eps_i``. With
    ``p_ik = eps_i a_ik`` and ``p_ii = 1 - eps_i sum_k a_ik`` (row ``i`` of the Perron matrix
    ``P = I - diag(eps) L``):

    1. ``z_i <- p_ii z_i + sum_k p_ik z_k`` (left-eigenvector estimate, theory §5.2);
    2. while ``k < 2(n_bar - 1)``: ``sigma_i <- sigma_i | OR_k sigma_k`` and
       ``flag_i <- flag_i | OR_k flag_k`` over the messages heard (``a_ik > 0``); at the end
       of round ``n_bar - 1`` the flag is raised if ``sigma_i`` has a zero (theory §5.2.1-§5.2.2);
    3. ``px_i = p_ii x_i + sum_k p_ik x_k`` and

       * ``"plain"``: ``x_i <- px_i``;
       * ``"balancing"``: ``x_i <- x_i + g_i (px_i - x_i)`` with ``g_i`` the exact
         ``gamma_i`` if given, else the running estimate ``z_ii`` (before this round);
       * ``"corrected"``: ``x_i <- px_i + (w_i' - w_i) x_i(0)`` with ``w_i' = 1/(n z_ii')``
         of the new ``z``; ``w`` is frozen once the verdict reads "not strongly connected"
         (or while ``z_ii' <= Z_FLOOR``), so no division by zero happens (theory §5.3, §10.10).

    The kernel does no validation of the inputs beyond ``method``; its callers check ``A``
    and ``epsilon`` (:func:`resolve_epsilon`).

    Args:
        state: the robots' state (:func:`consensus_start`).
        weights: ``(..., r, K)`` incoming weights ``a_ik >= 0`` of each receiver's ``K``
            inbox entries (0: nothing heard in that entry); the whole adjacency ``A`` with
            ``K = n`` for the matrix form.
        inbox: the messages (:class:`ConsensusMessage`), shared ``(..., K, .)`` (e.g.
            :func:`consensus_message` of the whole swarm) or per receiver.
        epsilon: step sizes ``eps_i`` broadcastable to ``(..., r)`` (a common one, A5.4, or
            node-local ones).
        method: one of :data:`CONSENSUS_METHODS`.
        n_bound: known bound ``n_bar >= n`` of the verification; ``None`` gives ``n``.
        gamma: exact ``gamma_i`` ``(..., r)`` for ``"balancing"`` (``None``: running estimate).
        per_receiver: the inbox holds each receiver's own slots ``(..., r, K, .)``.

    Returns:
        The state after the round (``round + 1``).
    """
    check_choice("method", method, CONSENSUS_METHODS)
    n = state.z.shape[-1]
    nb = n if n_bound is None else n_bound
    a = np.asarray(weights, dtype=float)
    eps = np.asarray(epsilon, dtype=float)
    pa = eps[..., None] * a
    p_self = 1.0 - eps * a.sum(axis=-1)
    z_new = p_self[..., None] * state.z + _mix(pa, inbox.z, per_receiver)
    px = p_self[..., None] * state.x + _mix(pa, inbox.x, per_receiver)
    verifying = state.round < 2 * (nb - 1)
    sigma_new, flag_new = state.sigma, state.flag
    if np.any(verifying):
        heard = (a > 0).astype(float)
        got_sigma = _mix(heard, inbox.sigma, per_receiver) > 0
        got_flag = _mix(heard, inbox.flag[..., None], per_receiver)[..., 0] > 0
        sigma_new = np.where(verifying[..., None], state.sigma | got_sigma, state.sigma)
        flag_new = np.where(verifying, state.flag | got_flag, state.flag)
    w_new = state.w
    if method == "plain":
        x_new = px
    elif method == "balancing":
        g = _own(state.z, state.index) if gamma is None else np.asarray(gamma, dtype=float)
        x_new = state.x + g[..., None] * (px - state.x)
    else:
        allowed = verifying | consensus_verdict(state, nb)[1]
        zii = _own(z_new, state.index)
        ok = allowed & (zii > Z_FLOOR)
        w_new = np.where(ok, 1.0 / (n * np.where(ok, zii, 1.0)), state.w)
        x_new = px + (w_new - state.w)[..., None] * state.x0
    new = ConsensusState(state.index, state.round + 1, z_new, sigma_new, flag_new, w_new,
                         state.x0, x_new)
    return _round_checks(new, nb)
