"""Directed communication graphs of one swarm in JAX (docs/theory.md §5.1.1, §10.8, §11.6;
:mod:`swarm_marl.core.comm`): the range and path-loss link models, strong connectivity, and
the counter-based packet-loss uniforms.

:func:`link_uniforms` reproduces :func:`swarm_marl.core.comm.link_uniforms` bit for bit (the
splitmix64 mixer on 64-bit words, emulated with pairs of uint32 since JAX runs without x64),
so the packet losses of a round are the numpy engine's own, a pure function of the swarm's
seed, the round and the link. A uint64 seed is held as ``(2,)`` uint32 ``[high, low]``.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from swarm_marl.jax.core.geometry import pairwise_distances

__all__ = ["link_uniforms", "path_loss_adjacency", "range_adjacency", "seed_from_u64",
           "seed_to_u64", "strongly_connected"]

_M16 = 0xFFFF


def _u32(x: int) -> jnp.ndarray:
    return jnp.uint32(x & 0xFFFFFFFF)


def _const(x: int):
    return _u32(x >> 32), _u32(x)


def _mulhi32(a, b):
    """High 32 bits of the 64-bit product of two uint32 arrays."""
    a0, a1 = a & _M16, a >> 16
    b0, b1 = b & _M16, b >> 16
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> 16) + (p01 & _M16) + (p10 & _M16)
    return p11 + (p01 >> 16) + (p10 >> 16) + (mid >> 16)


def _mul(x, y):
    (xh, xl), (yh, yl) = x, y
    return _mulhi32(xl, yl) + xl * yh + xh * yl, xl * yl


def _add(x, y):
    (xh, xl), (yh, yl) = x, y
    lo = xl + yl
    return xh + yh + (lo < xl).astype(jnp.uint32), lo


def _xor(x, y):
    return x[0] ^ y[0], x[1] ^ y[1]


def _shr(x, s: int):
    h, l = x
    return h >> s, (l >> s) | (h << (32 - s))


_GOLDEN = _const(0x9E3779B97F4A7C15)
_MIX1 = _const(0xBF58476D1CE4E5B9)
_MIX2 = _const(0x94D049BB133111EB)


def _splitmix64(x):
    x = _add(x, _GOLDEN)
    x = _mul(_xor(x, _shr(x, 30)), _MIX1)
    x = _mul(_xor(x, _shr(x, 27)), _MIX2)
    return _xor(x, _shr(x, 31))


def seed_from_u64(seed) -> np.ndarray:
    """A numpy uint64 seed as the ``(2,)`` uint32 ``[high, low]`` the JAX state holds."""
    v = int(np.uint64(seed))
    return np.array([v >> 32, v & 0xFFFFFFFF], np.uint32)


def seed_to_u64(pair) -> np.uint64:
    """The inverse of :func:`seed_from_u64`."""
    hi, lo = (int(v) for v in np.asarray(pair, np.uint64))
    return np.uint64((hi << 32) | lo)


def link_uniforms(seed, t, n: int) -> jnp.ndarray:
    """Uniforms in ``[0, 1)`` per directed link ``(n, n)`` of round ``t``: the top 24 bits of
    the numpy engine's 53-bit uniforms (so a drop ``u < p`` agrees with it except in a
    window of width ``2^-24`` around ``p``)."""
    key = _xor((seed[0], seed[1]), _splitmix64((jnp.uint32(0), jnp.asarray(t).astype(jnp.uint32))))
    key = _splitmix64(key)
    idx = jnp.arange(n * n, dtype=jnp.uint32).reshape(n, n)
    link = _mul((jnp.zeros_like(idx), idx), _GOLDEN)
    z = _splitmix64(_splitmix64(_add((key[0], key[1]), link)))
    return (z[0] >> 8).astype(jnp.float32) * (2.0 ** -24)


def range_adjacency(pos, ranges, weights):
    """``A[i, j] = w_ij`` iff ``||x_i - x_j|| <= R_j`` (the sender's range), zero diagonal."""
    n = pos.shape[0]
    hears = pairwise_distances(pos) <= ranges[None, :]
    return jnp.where(hears & ~jnp.eye(n, dtype=bool), weights, 0.0)


def path_loss_adjacency(pos, ranges, weights, shadowing, path_loss_exponent: float,
                        reference_distance: float):
    """Links whose log-distance RSSI with the per-link ``shadowing`` (dB) reaches the
    sensitivity, each sender's power giving it the nominal range ``R_j``
    (:func:`swarm_marl.core.comm.path_loss_adjacency` with :func:`tx_power_for_range`; the
    reference loss and the sensitivity cancel)."""
    n = pos.shape[0]
    d0, ne = reference_distance, path_loss_exponent
    margin = 10.0 * ne * jnp.log10(ranges / d0)            # P_tx,j - S - PL(d0)
    dist = jnp.maximum(pairwise_distances(pos), d0)
    rssi_over_s = margin[None, :] - 10.0 * ne * jnp.log10(dist / d0) + shadowing
    hears = (rssi_over_s >= 0.0) & ~jnp.eye(n, dtype=bool)
    return jnp.where(hears, weights, 0.0)


def strongly_connected(adj) -> jnp.ndarray:
    """Whether the digraph ``A > 0`` is strongly connected (boolean closure, ``R^(n-1) > 0``
    everywhere; :func:`swarm_marl.core.comm.is_strongly_connected`)."""
    n = adj.shape[-1]
    reach = ((adj > 0) | jnp.eye(n, dtype=bool)).astype(jnp.float32)
    for _ in range(math.ceil(math.log2(max(n - 1, 1)))):
        reach = (reach @ reach > 0).astype(jnp.float32)
    return jnp.all(reach > 0)
