"""Directed communication graphs for robot swarms: link models, Laplacians, Perron matrices.

Pure numpy kernels, vectorized over leading batch axes: positions ``pos`` have shape
``(..., n, d)`` and adjacency matrices shape ``(..., n, n)``.

Convention (spec §7.1, §10.8): the weighted adjacency has ``A[..., i, j] > 0`` iff robot
``i`` **receives** from robot ``j`` (``j`` is an in-neighbour of ``i``), and
``A[..., i, i] = 0``. Degrees are weighted **in**-degrees (row sums), the Laplacian is
``L = diag(d) - A`` (row sums zero) and the Perron matrix is ``P = I - epsilon L`` with
``0 < epsilon < 1/d_max`` (spec §7.6).

Link models (spec §11.6):

* :func:`range_adjacency`: robot ``i`` hears robot ``j`` iff ``||x_i - x_j|| <= R_j``,
  where ``R_j`` is ``j``'s own transmission range; heterogeneous ranges give one-way links.
* :func:`path_loss_adjacency`: log-distance path loss with log-normal shadowing, drawn per
  directed link (thesis §6.2, RSSI chapter); ``i`` hears ``j`` iff the received power is at
  least the receiver sensitivity.
* :func:`drop_packets`: independent per-link packet loss for one round.

:func:`is_strongly_connected` and :func:`left_perron_vector` are exact centralised
references for tests and analysis, not something a robot could compute.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components

__all__ = [
    "DEFAULT_EPSILON_FRACTION",
    "EMPTY_GRAPH_EPSILON",
    "default_epsilon",
    "drop_packets",
    "in_degree",
    "is_strongly_connected",
    "laplacian",
    "left_perron_vector",
    "max_in_degree",
    "nominal_range",
    "path_loss_adjacency",
    "perron_matrix",
    "range_adjacency",
    "ring_with_chords",
    "rssi",
    "validate_adjacency",
]

DEFAULT_EPSILON_FRACTION = 0.9
"""Default step size as a fraction of ``1/d_max`` (spec §7.6: "a practical choice")."""

EMPTY_GRAPH_EPSILON = 0.5
"""Step size used when ``d_max == 0`` (no links: ``L = 0``, ``P = I`` for any epsilon)."""

# Log-distance path-loss defaults. The thesis' fitted values (§6.2) are not recoverable
# [U]; these are typical of a 2.4 GHz IEEE 802.15.4 radio such as the SAETTA robots carry.
_TX_POWER_DBM = 0.0  # transmit power
_PATH_LOSS_EXPONENT = 3.0  # 2 = free space; 2.7-3.5 cluttered indoor / ground-level outdoor
_REFERENCE_LOSS_DB = 40.0  # free-space loss at d0 = 1 m and 2.4 GHz: 20 log10(4 pi d0 / lambda)
_SHADOWING_STD_DB = 4.0  # log-normal shadowing standard deviation
_SENSITIVITY_DBM = -85.0  # receiver sensitivity (nominal range 10**(45/30) ~ 31.6 m)


# --------------------------------------------------------------------------- validation


def _check_positions(pos: ArrayLike) -> NDArray[np.float64]:
    pos = np.asarray(pos, dtype=float)
    if pos.ndim < 2 or pos.shape[-2] < 1 or pos.shape[-1] < 1:
        raise ValueError(f"pos must have shape (..., n, d) with n, d >= 1; got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("pos must be finite (no NaN or inf)")
    return pos


def validate_adjacency(A: ArrayLike, name: str = "A") -> NDArray[np.float64]:
    """Check a weighted adjacency and return it as a float array.

    Args:
        A: weighted adjacency of shape ``(..., n, n)``, ``A[..., i, j] > 0`` iff robot ``i``
            receives from robot ``j`` (spec §7.1).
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
        raise ValueError(f"{name} must have a zero diagonal (a_ii = 0, spec §7.1)")
    return A


def _check_finite_scalar(value: float, name: str) -> float:
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite; got {value}")
    return value


def _check_positive_scalar(value: float, name: str) -> float:
    value = _check_finite_scalar(value, name)
    if value <= 0:
        raise ValueError(f"{name} must be > 0; got {value}")
    return value


def _check_generator(rng: object, name: str = "rng") -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"{name} must be a numpy.random.Generator; got {type(rng).__name__}")
    return rng


def _pairwise_distance(pos: NDArray[np.float64]) -> NDArray[np.float64]:
    """``dist[..., i, j] = ||x_i - x_j||`` for ``pos`` of shape ``(..., n, d)``."""
    diff = pos[..., :, None, :] - pos[..., None, :, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def _zero_diagonal(M: NDArray) -> NDArray:
    n = M.shape[-1]
    M[..., np.arange(n), np.arange(n)] = 0
    return M


def _apply_weights(
    hears: NDArray[np.bool_], weights: ArrayLike | None
) -> NDArray[np.float64]:
    """Adjacency ``a_ij = w_ij`` where ``i`` hears ``j`` (1.0 when ``weights`` is None)."""
    if weights is None:
        return _zero_diagonal(hears.astype(float))
    weights = np.asarray(weights, dtype=float)
    try:
        weights = np.broadcast_to(weights, hears.shape)
    except ValueError as err:
        raise ValueError(
            f"weights must broadcast to the adjacency shape {hears.shape}; "
            f"got shape {weights.shape}"
        ) from err
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError("weights must be finite and non-negative")
    return _zero_diagonal(np.where(hears, weights, 0.0))


# --------------------------------------------------------------------------- link models


def range_adjacency(
    pos: ArrayLike, ranges: ArrayLike, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Directed range graph: robot ``i`` hears robot ``j`` iff ``||x_i - x_j|| <= R_j``.

    Spec §11.6. ``R_j`` is the transmission range of the *sender* ``j``, so heterogeneous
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
    ranges = np.asarray(ranges, dtype=float)
    try:
        ranges = np.broadcast_to(ranges, pos.shape[:-1])
    except ValueError as err:
        raise ValueError(
            f"ranges must broadcast to (..., n) = {pos.shape[:-1]}; got shape {ranges.shape}"
        ) from err
    if np.any(np.isnan(ranges)) or np.any(ranges <= 0):
        raise ValueError("ranges must be > 0 (inf allowed, NaN not)")
    hears = _pairwise_distance(pos) <= ranges[..., None, :]
    return _apply_weights(hears, weights)


def nominal_range(
    tx_power_dbm: ArrayLike = _TX_POWER_DBM,
    path_loss_exponent: float = _PATH_LOSS_EXPONENT,
    reference_loss_db: float = _REFERENCE_LOSS_DB,
    sensitivity_dbm: float = _SENSITIVITY_DBM,
    reference_distance: float = 1.0,
) -> NDArray[np.float64]:
    """Distance at which the mean (unshadowed) RSSI equals the receiver sensitivity.

    Inverts the log-distance model of :func:`rssi`:
    ``d = d0 * 10 ** ((P_tx - PL(d0) - S) / (10 n))``. With zero shadowing,
    :func:`path_loss_adjacency` is the :func:`range_adjacency` of these ranges (for
    ``d >= d0``).

    Args:
        tx_power_dbm: transmit power(s) in dBm (scalar or per robot).
        path_loss_exponent: path-loss exponent ``n > 0``.
        reference_loss_db: path loss ``PL(d0)`` at the reference distance, in dB.
        sensitivity_dbm: receiver sensitivity in dBm.
        reference_distance: reference distance ``d0 > 0``.

    Returns:
        The nominal range(s), same shape as ``tx_power_dbm``.
    """
    n_exp = _check_positive_scalar(path_loss_exponent, "path_loss_exponent")
    d0 = _check_positive_scalar(reference_distance, "reference_distance")
    pl0 = _check_finite_scalar(reference_loss_db, "reference_loss_db")
    sens = _check_finite_scalar(sensitivity_dbm, "sensitivity_dbm")
    tx = np.asarray(tx_power_dbm, dtype=float)
    if not np.all(np.isfinite(tx)):
        raise ValueError("tx_power_dbm must be finite")
    return d0 * 10.0 ** ((tx - pl0 - sens) / (10.0 * n_exp))


def rssi(
    pos: ArrayLike,
    rng: np.random.Generator | None = None,
    tx_power_dbm: ArrayLike = _TX_POWER_DBM,
    path_loss_exponent: float = _PATH_LOSS_EXPONENT,
    reference_loss_db: float = _REFERENCE_LOSS_DB,
    shadowing_std_db: float = _SHADOWING_STD_DB,
    reference_distance: float = 1.0,
) -> NDArray[np.float64]:
    """Received signal strength of every directed link, log-distance model (thesis §6.2).

    ``RSSI_ij = P_tx,j - PL(d0) - 10 n log10(max(d_ij, d0) / d0) + X_ij`` with
    ``X_ij ~ N(0, sigma^2)`` drawn independently for every ordered pair ``(i, j)``, so the
    links ``i <- j`` and ``j <- i`` fade independently and can be asymmetric. Distances
    below ``d0`` are clamped to ``d0`` (the near field is not modelled; this also keeps
    coincident robots finite).

    The defaults (0 dBm, ``n = 3``, ``PL(1 m) = 40 dB``, ``sigma = 4 dB``) are typical of a
    2.4 GHz IEEE 802.15.4 radio; the thesis' fitted values are unknown [U].

    Args:
        pos: positions in metres, shape ``(..., n, d)``.
        rng: generator for the shadowing; may be ``None`` only when
            ``shadowing_std_db == 0``.
        tx_power_dbm: transmit power of each *sender*, scalar or broadcastable to
            ``(..., n)``.
        path_loss_exponent: ``n > 0``.
        reference_loss_db: ``PL(d0)`` in dB.
        shadowing_std_db: ``sigma >= 0`` in dB.
        reference_distance: ``d0 > 0`` in metres.

    Returns:
        ``RSSI[..., i, j]`` in dBm: the power robot ``i`` receives from robot ``j``; the
        diagonal is ``-inf`` (a robot does not receive itself).

    Raises:
        ValueError: on invalid parameters (each message names the parameter).
        TypeError: if shadowing is requested and ``rng`` is not a ``numpy.random.Generator``.
    """
    pos = _check_positions(pos)
    n_exp = _check_positive_scalar(path_loss_exponent, "path_loss_exponent")
    d0 = _check_positive_scalar(reference_distance, "reference_distance")
    pl0 = _check_finite_scalar(reference_loss_db, "reference_loss_db")
    sigma = _check_finite_scalar(shadowing_std_db, "shadowing_std_db")
    if sigma < 0:
        raise ValueError(f"shadowing_std_db must be >= 0; got {sigma}")
    tx = np.asarray(tx_power_dbm, dtype=float)
    if not np.all(np.isfinite(tx)):
        raise ValueError("tx_power_dbm must be finite")
    try:
        tx = np.broadcast_to(tx, pos.shape[:-1])
    except ValueError as err:
        raise ValueError(
            f"tx_power_dbm must broadcast to (..., n) = {pos.shape[:-1]}; got {tx.shape}"
        ) from err
    dist = np.maximum(_pairwise_distance(pos), d0)
    power = tx[..., None, :] - pl0 - 10.0 * n_exp * np.log10(dist / d0)
    if sigma > 0:
        power = power + _check_generator(rng).normal(0.0, sigma, size=power.shape)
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
) -> NDArray[np.float64]:
    """Directed graph of the links whose RSSI reaches the receiver sensitivity (spec §11.6).

    Robot ``i`` hears robot ``j`` iff ``RSSI_ij >= sensitivity_dbm`` with ``RSSI`` from
    :func:`rssi` (one shadowing draw per directed link, so links can be one-way). With the
    defaults the nominal (unshadowed) range is about 31.6 m (:func:`nominal_range`).

    Args:
        pos: positions in metres, shape ``(..., n, d)``.
        rng: generator for the shadowing (``None`` allowed when ``shadowing_std_db == 0``).
        tx_power_dbm: sender transmit power(s) in dBm, scalar or broadcastable to
            ``(..., n)``.
        path_loss_exponent: ``n > 0``.
        reference_loss_db: ``PL(d0)`` in dB.
        shadowing_std_db: ``sigma >= 0`` in dB.
        sensitivity_dbm: receiver sensitivity in dBm.
        reference_distance: ``d0 > 0`` in metres.
        weights: optional link weights broadcastable to ``(..., n, n)``; ``None`` gives 1.0.

    Returns:
        Weighted adjacency of shape ``(..., n, n)``, zero diagonal.
    """
    sens = _check_finite_scalar(sensitivity_dbm, "sensitivity_dbm")
    power = rssi(
        pos,
        rng,
        tx_power_dbm=tx_power_dbm,
        path_loss_exponent=path_loss_exponent,
        reference_loss_db=reference_loss_db,
        shadowing_std_db=shadowing_std_db,
        reference_distance=reference_distance,
    )
    return _apply_weights(power >= sens, weights)


def drop_packets(A: ArrayLike, rng: np.random.Generator, loss_prob: ArrayLike) -> NDArray:
    """Drop each directed link independently with probability ``loss_prob`` for one round.

    Args:
        A: weighted adjacency ``(..., n, n)``.
        rng: generator for the loss draws.
        loss_prob: drop probability in ``[0, 1]``, scalar or broadcastable to ``A``
            (e.g. per receiver ``(..., n, 1)``).

    Returns:
        A copy of ``A`` with the dropped links set to 0 (``loss_prob = 0`` keeps every
        link, ``loss_prob = 1`` drops every link).

    Raises:
        ValueError: on an invalid ``A`` or ``loss_prob`` outside ``[0, 1]``.
        TypeError: if ``rng`` is not a ``numpy.random.Generator``.
    """
    A = validate_adjacency(A)
    rng = _check_generator(rng)
    loss_prob = np.asarray(loss_prob, dtype=float)
    if np.any(np.isnan(loss_prob)) or np.any(loss_prob < 0) or np.any(loss_prob > 1):
        raise ValueError("loss_prob must lie in [0, 1]")
    try:
        loss_prob = np.broadcast_to(loss_prob, A.shape)
    except ValueError as err:
        raise ValueError(
            f"loss_prob must broadcast to A's shape {A.shape}; got {loss_prob.shape}"
        ) from err
    keep = rng.random(A.shape) >= loss_prob  # random() is in [0, 1): p=0 keeps, p=1 drops
    return np.where(keep, A, 0.0)


def ring_with_chords(
    n: int,
    rng: np.random.Generator,
    chord_prob: float = 0.15,
    weight_range: tuple[float, float] = (0.1, 1.0),
) -> NDArray[np.float64]:
    """Strongly connected test digraph of spec §8 row S6: directed ring plus random chords.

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
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1; got {n!r}")
    if not 0.0 <= float(chord_prob) <= 1.0:
        raise ValueError(f"chord_prob must lie in [0, 1]; got {chord_prob}")
    low, high = (float(v) for v in weight_range)
    if not (0 < low <= high and np.isfinite(high)):
        raise ValueError(f"weight_range must satisfy 0 < low <= high < inf; got {weight_range}")
    rng = _check_generator(rng)
    edges = rng.random((n, n)) < chord_prob
    idx = np.arange(n)
    edges[idx, (idx - 1) % n] = True
    edges[idx, idx] = False
    return np.where(edges, rng.uniform(low, high, size=(n, n)), 0.0)


# --------------------------------------------------------------------------- Laplacian & Perron


def in_degree(A: ArrayLike) -> NDArray[np.float64]:
    """Weighted in-degrees ``d_i = sum_j a_ij`` (row sums, spec §7.1), shape ``(..., n)``."""
    return validate_adjacency(A).sum(axis=-1)


def max_in_degree(A: ArrayLike) -> NDArray[np.float64]:
    """``d_max = max_i d_i``, shape ``A.shape[:-2]`` (a 0-d array for one graph)."""
    return in_degree(A).max(axis=-1)


def laplacian(A: ArrayLike) -> NDArray[np.float64]:
    """In-degree Laplacian ``L = diag(d) - A`` (spec §7.1): row sums are zero, ``L 1 = 0``."""
    A = validate_adjacency(A)
    n = A.shape[-1]
    L = -A.copy()
    L[..., np.arange(n), np.arange(n)] = A.sum(axis=-1)
    return L


def default_epsilon(A: ArrayLike) -> NDArray[np.float64]:
    """Default step size ``0.9 / d_max`` (spec §7.6), per graph of the batch.

    If a graph has no links (``d_max == 0``) then ``L = 0`` and every ``epsilon > 0`` gives
    ``P = I``; :data:`EMPTY_GRAPH_EPSILON` (0.5) is returned for it.

    Returns:
        Array of shape ``A.shape[:-2]`` (0-d for one graph).
    """
    d_max = max_in_degree(A)
    safe = np.where(d_max > 0, d_max, 1.0)
    return np.where(d_max > 0, DEFAULT_EPSILON_FRACTION / safe, EMPTY_GRAPH_EPSILON)


def _check_epsilon(epsilon: ArrayLike, d_max: NDArray[np.float64]) -> NDArray[np.float64]:
    eps = np.asarray(epsilon, dtype=float)
    try:
        eps = np.broadcast_to(eps, d_max.shape)
    except ValueError as err:
        raise ValueError(
            f"epsilon must be a scalar or broadcast to the batch shape {d_max.shape}; "
            f"got shape {eps.shape}"
        ) from err
    bad = ~np.isfinite(eps) | (eps <= 0) | (eps * d_max >= 1.0)
    if np.any(bad):
        first = np.argwhere(bad)[0] if bad.ndim else ()
        value, dm = eps[tuple(first)], d_max[tuple(first)]
        bound = "inf (graph has no links)" if dm == 0 else f"1/d_max = {1.0 / dm:.6g}"
        raise ValueError(
            f"epsilon must satisfy 0 < epsilon < {bound} (strict, spec §7.6); got {value:.6g}"
        )
    return eps


def perron_matrix(A: ArrayLike, epsilon: ArrayLike | None = None) -> NDArray[np.float64]:
    """Perron matrix ``P = I - epsilon L`` (spec §7.1).

    For ``0 < epsilon < 1/d_max`` (strict) ``P`` is non-negative and row-stochastic with
    ``p_ii = 1 - epsilon d_i > 0``; its left Perron vector is ``gamma`` (``gamma^T L = 0``).

    Args:
        A: weighted adjacency ``(..., n, n)``.
        epsilon: step size, a scalar or an array of the batch shape ``A.shape[:-2]``;
            ``None`` gives :func:`default_epsilon` (``0.9 / d_max``, or 0.5 for an empty
            graph).

    Returns:
        ``P`` of shape ``(..., n, n)``.

    Raises:
        ValueError: if ``epsilon`` is not in ``(0, 1/d_max)`` (message names ``epsilon``,
            the value and the allowed range) or ``A`` is invalid.
    """
    A = validate_adjacency(A)
    d = A.sum(axis=-1)
    eps = default_epsilon(A) if epsilon is None else _check_epsilon(epsilon, d.max(axis=-1))
    n = A.shape[-1]
    P = eps[..., None, None] * A
    P[..., np.arange(n), np.arange(n)] = 1.0 - eps[..., None] * d
    return P


# --------------------------------------------------------------------------- references


def is_strongly_connected(A: ArrayLike) -> bool | NDArray[np.bool_]:
    """Exact centralised test of strong connectivity (scipy, one call per graph).

    Args:
        A: weighted adjacency ``(..., n, n)``; only the support ``A > 0`` matters.

    Returns:
        A Python ``bool`` for one graph, else a bool array of shape ``A.shape[:-2]``. A
        single robot counts as strongly connected.
    """
    A = validate_adjacency(A)
    flat = A.reshape((-1,) + A.shape[-2:])
    out = np.array(
        [connected_components(a > 0, directed=True, connection="strong")[0] == 1 for a in flat],
        dtype=bool,
    ).reshape(A.shape[:-2])
    return bool(out) if out.ndim == 0 else out


def left_perron_vector(M: ArrayLike, kind: str = "adjacency") -> NDArray[np.float64]:
    """Reference left eigenvector ``gamma`` with ``gamma^T L = 0``, ``1^T gamma = 1``.

    Computed with ``numpy.linalg.eig`` of ``L^T`` (eigenvalue closest to 0) or of ``P^T``
    (eigenvalue closest to 1), normalised to sum 1 (spec §9 item 11). ``gamma`` is unique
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
        T, target = np.swapaxes(laplacian(M), -1, -2), 0.0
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
