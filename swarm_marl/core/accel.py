"""Compiled perception kernels (numba), used when the optional ``fast`` extra is installed.

:func:`perceive` computes, for B swarms at once and without any ``(B, N, N)`` array, exactly
what the numpy reference path (:mod:`swarm_marl.core.neighbors`, :mod:`~swarm_marl.core.graphs`,
:mod:`~swarm_marl.core.metrics`) computes from the dense distance matrix: the K nearest visible
neighbours (sorted by distance, ties by index), degrees, connected components (lowest member
index as label), the minimum pairwise distance and the number of colliding pairs. With a field of
view (a heading per robot and the cosine of the cone's half-width) each robot's neighbour slots
and degree hold only the robots inside its cone, exactly as
:func:`swarm_marl.core.faults.field_of_view_mask` defines it; components, minimum distance and
collisions stay those of the true, symmetric proximity graph. Distances are
evaluated with the same floating-point operations as :func:`~swarm_marl.core.geometry.pairwise_distances`
(``Σ_m (x_im - x_jm)²`` in coordinate order, then ``sqrt``), so results are bit-identical; the
tests compare both paths.

Two strategies: all pairs (swarms of up to ``CELL_LIST_MIN_N`` robots, parallel over swarms)
and a cell list with cell size r (larger swarms, parallel over robots), whose time and memory
are O(N·K) instead of O(N²). When no pair is within r (a fully fragmented swarm), the
closest pair may sit in cells that are not neighbours; the minimum distance is then completed by
a sweep along the widest axis, so it is exact in every case.

Which path runs is chosen once per scenario, by its ``backend`` parameter, and resolved by
:func:`resolve_backend`: ``"numba"`` (these kernels), ``"numpy"`` (the reference) or ``"auto"``
(numba when installed). The environment variable ``SWARM_MARL_BACKEND`` (``numpy``, ``numba``
or ``auto``) overrides what ``"auto"`` picks, e.g. ``SWARM_MARL_BACKEND=numpy`` forces the
reference path for every scenario left at the default.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["AVAILABLE", "BACKENDS", "BACKEND_ENV", "resolve_backend", "perceive",
           "gather_relative", "fill_common_obs", "edges", "common_terms", "CELL_LIST_MIN_N",
           "COMMON_TERMS_MAX_K"]

#: swarms with at least this many robots use the cell list
CELL_LIST_MIN_N = 512
#: the all-pairs kernel ranks up to this many visible candidates of a robot directly (beyond:
#: insertion into the top-K list; both give the same sorted slots)
RANK_MAX = 32
#: :func:`common_terms` replicates numpy's summation up to this many neighbour slots (numpy's
#: pairwise block size); beyond it the numpy terms are used
COMMON_TERMS_MAX_K = 128

#: all-pairs batches with at least this many ordered pairs (B·N²) run in parallel over swarms
#: (measured on 2 cores with the work-queue layer: below about 10^6 pairs the thread hand-off
#: costs more than it saves, e.g. a TorchRL rollout at (256, 10) ran 13 % faster serial)
PARALLEL_MIN_PAIRS = 1 << 20

try:  # the optional compiled backend
    import numba
    from numba import njit, prange

    # numba's default threading layer is OpenMP; beside torch, which ships its own OpenMP
    # runtime, two spinning thread pools would fight for the cores after every parallel kernel
    # (the TorchRL route interleaves both). The work-queue layer sleeps between jobs.
    # NUMBA_THREADING_LAYER set by the user wins.
    if "NUMBA_THREADING_LAYER" not in os.environ:
        numba.config.THREADING_LAYER = "workqueue"

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised when the extra is missing
    AVAILABLE = False


#: the values of a scenario's ``backend`` parameter
BACKENDS = ("auto", "numba", "numpy")

#: environment variable overriding what ``backend="auto"`` resolves to
BACKEND_ENV = "SWARM_MARL_BACKEND"


def resolve_backend(backend: str = "auto", name: str = "backend") -> str:
    """The perception path a ``backend`` choice stands for: ``"numba"`` or ``"numpy"``.

    Args:
        backend: ``"numba"`` (the compiled kernels, the ``fast`` extra), ``"numpy"`` (the dense
            reference path) or ``"auto"``: what :data:`BACKEND_ENV` says if it is set, else
            numba when it is installed.
        name: the parameter named in error messages.

    Raises:
        ValueError: an unknown choice (or value of :data:`BACKEND_ENV`).
        ImportError: ``"numba"`` asked for (here or through :data:`BACKEND_ENV`) without numba.
    """
    if backend not in BACKENDS:
        raise ValueError(f"{name} must be one of {list(BACKENDS)}, got {backend!r}")
    if backend == "auto":
        env = os.environ.get(BACKEND_ENV, "auto") or "auto"
        if env not in BACKENDS:
            raise ValueError(f"the environment variable {BACKEND_ENV} must be one of "
                             f"{list(BACKENDS)}, got {env!r}")
        if env == "auto":
            return "numba" if AVAILABLE else "numpy"
        backend, name = env, f"the environment variable {BACKEND_ENV}"
    if backend == "numba" and not AVAILABLE:
        raise ImportError(f"{name}='numba' needs numba, which is not installed: install the "
                          "'fast' extra (pip install 'swarm-marl[fast]') or use "
                          f"{name}='auto' or 'numpy'")
    return backend


if AVAILABLE:

    @njit(cache=True, inline="always")
    def _insert(kd, ki, c, k, d, j):
        # insert (d, j) into the sorted top-k list (kd, ki) holding c entries; return new count
        if c == k:
            last = k - 1
            if d > kd[last] or (d == kd[last] and j > ki[last]):
                return c
            p = last
        else:
            p = c
            c += 1
        while p > 0 and (d < kd[p - 1] or (d == kd[p - 1] and j < ki[p - 1])):
            kd[p] = kd[p - 1]
            ki[p] = ki[p - 1]
            p -= 1
        kd[p] = d
        ki[p] = j
        return c

    @njit(cache=True, inline="always")
    def _find(parent, i):
        root = i
        while parent[root] != root:
            root = parent[root]
        while parent[i] != root:
            nxt = parent[i]
            parent[i] = root
            i = nxt
        return root

    @njit(cache=True, inline="always")
    def _union(parent, i, j):
        ri = _find(parent, i)
        rj = _find(parent, j)
        if ri < rj:
            parent[rj] = ri
        elif rj < ri:
            parent[ri] = rj

    @njit(cache=True, inline="always")
    def _dist(pos, b, i, j):
        d = pos.shape[2]
        diff = pos[b, i, 0] - pos[b, j, 0]
        s = diff * diff
        for m in range(1, d):
            diff = pos[b, i, m] - pos[b, j, m]
            s += diff * diff
        return np.sqrt(s)

    @njit(cache=True, inline="always")
    def _in_cone(pos, heading, b, i, j, cos_min):
        # robot j inside robot i's sensing cone: the operations of faults.field_of_view_mask
        # (rel = x_j - x_i; Σ_m rel_m² and Σ_m rel_m·h_m in coordinate order; dot / max(|rel|, tiny))
        d = pos.shape[2]
        r = pos[b, j, 0] - pos[b, i, 0]
        ss = r * r
        dot = r * heading[b, i, 0]
        for m in range(1, d):
            r = pos[b, j, m] - pos[b, i, m]
            ss += r * r
            dot += r * heading[b, i, m]
        return dot / max(np.sqrt(ss), 1e-300) >= cos_min

    @njit(cache=True, inline="always")
    def _visit(parent, i, j, d, radius, cd, best, coll):
        # one unordered pair (i, j) at distance d: running minimum, collision count, components
        if d < best:
            best = d
        if d < cd:
            coll += 1
        if d <= radius:
            _union(parent, i, j)
        return best, coll

    @njit(cache=True)
    def _min_distance_sweep(pos, b, alive, best):
        # exact minimum over alive pairs given an upper bound `best` (inf: none): sort the alive
        # robots along the widest axis and compare each only with those ahead by at most `best`
        # on it. The computed distance is never below the computed gap on one axis
        # (sqrt(fl(x*x)) == |x| and adding squares never rounds down), so the break is exact.
        d = pos.shape[2]
        idx = np.flatnonzero(alive[b])
        if idx.shape[0] < 2:
            return best
        axis = 0
        widest = -1.0
        for m in range(d):
            lo = np.inf
            hi = -np.inf
            for i in idx:
                lo = min(lo, pos[b, i, m])
                hi = max(hi, pos[b, i, m])
            if hi - lo > widest:
                widest = hi - lo
                axis = m
        order = idx[np.argsort(pos[b, idx, axis], kind="mergesort")]
        for a in range(order.shape[0]):
            i = order[a]
            for c in range(a + 1, order.shape[0]):
                j = order[c]
                if pos[b, j, axis] - pos[b, i, axis] > best:
                    break
                dd = _dist(pos, b, i, j)
                if dd < best:
                    best = dd
        return best

    @njit(cache=True, inline="always")
    def _finish(b, n, k, alive, parent, cnt, kd, ki, nb_idx, nb_mask, nb_dist, labels, comps):
        ncomp = 0
        for i in range(n):
            if alive[b, i]:
                r = _find(parent, i)
                labels[b, i] = r
                if r == i:
                    ncomp += 1
            else:
                labels[b, i] = -1
            for s in range(k):
                if s < cnt[i]:
                    nb_idx[b, i, s] = ki[i, s]
                    nb_dist[b, i, s] = kd[i, s]
                    nb_mask[b, i, s] = True
                else:
                    nb_idx[b, i, s] = i
                    nb_dist[b, i, s] = 0.0
                    nb_mask[b, i, s] = False
        comps[b] = ncomp

    @njit(cache=True)
    def _scratch(n, k):
        # per-swarm work arrays of _pairs_one: union-find parents, the top-k lists, counts and
        # degrees, and every robot's visible candidates (distance, index) in index order
        kk = max(k, 1)
        m = max(n - 1, 1)
        return (np.empty(n, np.int64), np.empty((n, kk)), np.empty((n, kk), np.int64),
                np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, m)),
                np.empty((n, m), np.int64))

    @njit(cache=True, inline="always")
    def _top_k(i, m, k, bd, bj, kd, ki):
        # the k nearest of robot i's m candidates, sorted by (distance, index); returns the count.
        # Up to RANK_MAX candidates each one's rank is counted directly (no data-dependent
        # branches: twice as fast as inserting at 10 robots), beyond that they are inserted
        if m <= RANK_MAX:
            for a in range(m):
                da = bd[i, a]
                ja = bj[i, a]
                r = 0
                for c in range(m):
                    dc = bd[i, c]
                    r += (dc < da) | ((dc == da) & (bj[i, c] < ja))
                if r < k:
                    kd[i, r] = da
                    ki[i, r] = ja
            return min(m, k)
        for s in range(kd.shape[1]):
            kd[i, s] = np.inf
            ki[i, s] = -1
        c = 0
        for a in range(m):
            c = _insert(kd[i], ki[i], c, k, bd[i, a], bj[i, a])
        return c

    @njit(cache=True)
    def _pairs_one(b, pos, alive, radius, k, cd, cone, heading, cos_min, nb_idx, nb_mask, nb_dist,
                   degree, labels, comps, mind, ncoll, parent, kd, ki, cnt, deg, bd, bj):
        n = alive.shape[1]
        for i in range(n):
            parent[i] = i
            cnt[i] = 0
            deg[i] = 0
        best = np.inf
        coll = 0
        for i in range(n):
            if not alive[b, i]:
                continue
            for j in range(i + 1, n):
                if not alive[b, j]:
                    continue
                d = _dist(pos, b, i, j)
                best, coll = _visit(parent, i, j, d, radius, cd, best, coll)
                if d <= radius:
                    if not cone or _in_cone(pos, heading, b, i, j, cos_min):
                        bd[i, deg[i]] = d
                        bj[i, deg[i]] = j
                        deg[i] += 1
                    if not cone or _in_cone(pos, heading, b, j, i, cos_min):
                        bd[j, deg[j]] = d
                        bj[j, deg[j]] = i
                        deg[j] += 1
        for i in range(n):
            degree[b, i] = deg[i]
            if k > 0:
                cnt[i] = _top_k(i, deg[i], k, bd, bj, kd, ki)
        mind[b] = best if best < np.inf else -1.0  # metrics.NO_PAIR: fewer than two robots
        ncoll[b] = coll
        _finish(b, n, k, alive, parent, cnt, kd, ki, nb_idx, nb_mask, nb_dist, labels, comps)

    @njit(cache=True, parallel=True)
    def _perceive_pairs_parallel(pos, alive, radius, k, cd, cone, heading, cos_min, nb_idx,
                                 nb_mask, nb_dist, degree, labels, comps, mind, ncoll):
        for b in prange(alive.shape[0]):
            parent, kd, ki, cnt, deg, bd, bj = _scratch(alive.shape[1], k)
            _pairs_one(b, pos, alive, radius, k, cd, cone, heading, cos_min, nb_idx, nb_mask,
                       nb_dist, degree, labels, comps, mind, ncoll, parent, kd, ki, cnt, deg, bd,
                       bj)

    @njit(cache=True)
    def _perceive_pairs_serial(pos, alive, radius, k, cd, cone, heading, cos_min, nb_idx,
                               nb_mask, nb_dist, degree, labels, comps, mind, ncoll):
        # one set of work arrays for every swarm (allocating them per swarm cost ~10 %)
        parent, kd, ki, cnt, deg, bd, bj = _scratch(alive.shape[1], k)
        for b in range(alive.shape[0]):
            _pairs_one(b, pos, alive, radius, k, cd, cone, heading, cos_min, nb_idx, nb_mask,
                       nb_dist, degree, labels, comps, mind, ncoll, parent, kd, ki, cnt, deg, bd,
                       bj)

    @njit(cache=True)
    def _cells(pos, b, alive, radius):
        n, d = pos.shape[1], pos.shape[2]
        lo = np.full(d, np.inf)
        for i in range(n):
            for m in range(d):
                if pos[b, i, m] < lo[m]:
                    lo[m] = pos[b, i, m]
        coords = np.zeros((n, d), np.int64)
        dims = np.ones(d, np.int64)
        for i in range(n):
            for m in range(d):
                c = np.int64(np.floor((pos[b, i, m] - lo[m]) / radius))
                coords[i, m] = c
                if c + 3 > dims[m]:
                    dims[m] = c + 3
        key = np.zeros(n, np.int64)
        for i in range(n):
            kk = 0
            for m in range(d):
                kk = kk * dims[m] + coords[i, m] + 1
            key[i] = kk
        order = np.argsort(key, kind="mergesort")
        skeys = key[order]
        return coords, dims, skeys, order

    @njit(cache=True, inline="always")
    def _cell_key(coords, dims, i, off):
        d = dims.shape[0]
        kk = 0
        for m in range(d):
            kk = kk * dims[m] + coords[i, m] + 1 + off[m]
        return kk

    @njit(cache=True)
    def _offsets(d):
        total = 3 ** d
        out = np.zeros((total, d), np.int64)
        for t in range(total):
            v = t
            for m in range(d):
                out[t, m] = v % 3 - 1
                v //= 3
        return out

    @njit(cache=True, parallel=True)
    def _perceive_cells(pos, alive, radius, k, cd, cone, heading, cos_min, nb_idx, nb_mask,
                        nb_dist, degree, labels, comps, mind, ncoll):
        nbatch, n = alive.shape
        d = pos.shape[2]
        offs = _offsets(d)
        for b in range(nbatch):
            coords, dims, skeys, order = _cells(pos, b, alive, radius)
            kd = np.full((n, max(k, 1)), np.inf)
            ki = np.full((n, max(k, 1)), -1)
            cnt = np.zeros(n, np.int64)
            for i in prange(n):
                if not alive[b, i]:
                    degree[b, i] = 0
                    continue
                dg = 0
                for t in range(offs.shape[0]):
                    key = _cell_key(coords, dims, i, offs[t])
                    s = np.searchsorted(skeys, key)
                    while s < n and skeys[s] == key:
                        j = order[s]
                        s += 1
                        if j == i or not alive[b, j]:
                            continue
                        dd = _dist(pos, b, i, j)
                        if dd <= radius and (not cone or _in_cone(pos, heading, b, i, j,
                                                                  cos_min)):
                            dg += 1
                            if k > 0:
                                cnt[i] = _insert(kd[i], ki[i], cnt[i], k, dd, j)
                degree[b, i] = dg
            # components, min distance and collisions: one sequential pass over pairs j > i
            parent = np.arange(n)
            best = np.inf
            coll = 0
            reach = max(radius, cd)
            for i in range(n):
                if not alive[b, i]:
                    continue
                for t in range(offs.shape[0]):
                    key = _cell_key(coords, dims, i, offs[t])
                    s = np.searchsorted(skeys, key)
                    while s < n and skeys[s] == key:
                        j = order[s]
                        s += 1
                        if j <= i or not alive[b, j]:
                            continue
                        best, coll = _visit(parent, i, j, _dist(pos, b, i, j), radius, cd, best,
                                            coll)
            if not reach <= radius:
                # collision distance beyond the cell size: count the rest by brute force
                coll = 0
                for i in range(n):
                    for j in range(i + 1, n):
                        if alive[b, i] and alive[b, j] and _dist(pos, b, i, j) < cd:
                            coll += 1
            if not best <= radius:
                # every pair within r shares or neighbours a cell, so a minimum up to r is exact;
                # beyond r (no edge at all) the closest pair may lie in cells farther apart
                best = _min_distance_sweep(pos, b, alive, best)
            mind[b] = best if best < np.inf else -1.0  # metrics.NO_PAIR: fewer than two robots
            ncoll[b] = coll
            _finish(b, n, k, alive, parent, cnt, kd, ki, nb_idx, nb_mask, nb_dist, labels, comps)


if AVAILABLE:

    @njit(cache=True)
    def _edges_cells(pos, alive, radius):
        n = alive.shape[1]
        d = pos.shape[2]
        offs = _offsets(d)
        coords, dims, skeys, order = _cells(pos, 0, alive, radius)
        rows = []
        cols = []
        for i in range(n):
            if not alive[0, i]:
                continue
            for t in range(offs.shape[0]):
                key = _cell_key(coords, dims, i, offs[t])
                s = np.searchsorted(skeys, key)
                while s < n and skeys[s] == key:
                    j = order[s]
                    s += 1
                    if j <= i or not alive[0, j]:
                        continue
                    if _dist(pos, 0, i, j) <= radius:
                        rows.append(i)
                        cols.append(j)
        return np.array(rows, np.int64), np.array(cols, np.int64)


if AVAILABLE:

    @njit(cache=True, inline="always")
    def _gather_one(bb, values, idx, mask, out):
        n, k = idx.shape[1], idx.shape[2]
        m = values.shape[2]
        for i in range(n):
            for s in range(k):
                j = idx[bb, i, s]
                w = 1.0 if mask[bb, i, s] else 0.0
                for c in range(m):
                    out[bb, i, s, c] = (values[bb, j, c] - values[bb, i, c]) * w

    @njit(cache=True, parallel=True)
    def _gather_relative_parallel(values, idx, mask, out):
        for bb in prange(idx.shape[0]):
            _gather_one(bb, values, idx, mask, out)

    @njit(cache=True)
    def _gather_relative_serial(values, idx, mask, out):
        for bb in range(idx.shape[0]):
            _gather_one(bb, values, idx, mask, out)


if AVAILABLE:

    @njit(cache=True, inline="always")
    def _fill_one(bb, pos, vel, idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel, o_mask):
        n, k = idx.shape[1], idx.shape[2]
        d = pos.shape[2]
        for i in range(n):
            row = flat[bb, i]
            for c in range(d):
                row[o_vel + c] = vel[bb, i, c]
            row[o_cnt] = degree[bb, i]
            for s in range(k):
                j = idx[bb, i, s]
                w = 1.0 if mask[bb, i, s] else 0.0
                row[o_mask + s] = w
                for c in range(d):
                    row[o_pos + s * d + c] = (pos[bb, j, c] - pos[bb, i, c]) * w
                    row[o_rvel + s * d + c] = (vel[bb, j, c] - vel[bb, i, c]) * w

    @njit(cache=True, parallel=True)
    def _fill_common_obs_parallel(pos, vel, idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel,
                                  o_mask):
        for bb in prange(idx.shape[0]):
            _fill_one(bb, pos, vel, idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel, o_mask)

    @njit(cache=True)
    def _fill_common_obs_serial(pos, vel, idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel,
                                o_mask):
        for bb in range(idx.shape[0]):
            _fill_one(bb, pos, vel, idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel, o_mask)


if AVAILABLE:

    @njit(cache=True, inline="always")
    def _numpy_sum(a, n):
        # numpy's float64 add.reduce over a contiguous row of n <= 128 entries, operation for
        # operation (0.0 + its pairwise sum: a plain loop below 8 entries, else 8 accumulators)
        if n < 8:
            res = 0.0
            for i in range(n):
                res += a[i]
            return 0.0 + res
        r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
        r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
        i = 8
        while i < n - (n % 8):
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return 0.0 + res

    @njit(cache=True)
    def _common_terms(pot, nb_dist, nb_mask, j_d, inv_norm, clip, cd, coh, col, iso):
        nb, n, k = pot.shape
        row = np.empty(max(k, 1))
        for b in range(nb):
            for i in range(n):
                cnt = 0
                hits = 0
                for s in range(k):
                    e = (pot[b, i, s] - j_d) * inv_norm
                    if e > clip:
                        e = clip
                    if nb_mask[b, i, s]:
                        row[s] = e * 1.0
                        cnt += 1
                        if nb_dist[b, i, s] < cd:
                            hits += 1
                    else:
                        row[s] = e * 0.0
                coh[b, i] = -_numpy_sum(row, k) / max(cnt, 1)
                col[b, i] = 0.0 - hits
                iso[b, i] = 0.0 - (1.0 if cnt == 0 else 0.0)


def common_terms(potential: np.ndarray, nb_dist: np.ndarray, nb_mask: np.ndarray,
                 scale: tuple[float, float], clip: float,
                 collision_distance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compiled :func:`~swarm_marl.core.rewards.cohesion_term`,
    :func:`~swarm_marl.core.rewards.collision_term` and
    :func:`~swarm_marl.core.rewards.isolation_term` in one pass over the neighbour slots, bit
    for bit (the same operations in the same order, numpy's summation included).

    Args:
        potential: ``J(nb_dist)`` ``(B, N, K)``, computed by the interaction (numpy).
        nb_dist, nb_mask: the neighbour slots ``(B, N, K)`` (K <= ``COMMON_TERMS_MAX_K``).
        scale: :func:`~swarm_marl.core.rewards.cohesion_scale` ``(J(δ), J(r) - J(δ))``.
        clip: the per-pair cohesion clip (``rewards.COHESION_CLIP``).
        collision_distance: neighbours closer than this collide.

    Returns:
        ``(cohesion, collision, isolation)``, each ``(B, N)`` float64.
    """
    b, n, k = nb_dist.shape
    if k > COMMON_TERMS_MAX_K:
        raise ValueError(f"common_terms takes at most {COMMON_TERMS_MAX_K} neighbour slots, got {k}")
    out = np.empty((b, n)), np.empty((b, n)), np.empty((b, n))
    _common_terms(np.ascontiguousarray(potential, dtype=np.float64),
                  np.ascontiguousarray(nb_dist, dtype=np.float64),
                  np.ascontiguousarray(nb_mask, dtype=np.bool_), float(scale[0]),
                  1.0 / scale[1], float(clip), float(collision_distance), *out)
    return out


def fill_common_obs(pos, vel, idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel, o_mask) -> None:
    """Write the common observation fields of every robot into the packed ``flat`` (float32).

    Same values as the numpy path: ``x_j - x_i`` etc. in float64, then rounded to float32.
    """
    fn = _fill_common_obs_parallel if flat.size >= PARALLEL_MIN_PAIRS else _fill_common_obs_serial
    fn(np.ascontiguousarray(pos, np.float64), np.ascontiguousarray(vel, np.float64),
       idx, mask, degree, flat, o_vel, o_cnt, o_pos, o_rvel, o_mask)


def gather_relative(values: np.ndarray, idx: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Compiled :func:`swarm_marl.core.neighbors.gather_relative` (same values, bit for bit)."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    out = np.empty(idx.shape + (values.shape[-1],))
    big = idx.size * values.shape[-1] >= PARALLEL_MIN_PAIRS
    (_gather_relative_parallel if big else _gather_relative_serial)(values, idx, mask, out)
    return out


def edges(pos: np.ndarray, alive: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Undirected proximity edges ``(rows, cols)`` with ``rows < cols`` of one swarm ``(1, N, d)``."""
    return _edges_cells(np.ascontiguousarray(pos, dtype=np.float64),
                        np.ascontiguousarray(alive, dtype=np.bool_), float(radius))


def perceive(pos: np.ndarray, alive: np.ndarray, radius: float, k: int,
             collision_distance: float, cells: bool | None = None,
             heading: np.ndarray | None = None, cos_min: float = -np.inf) -> dict[str, np.ndarray]:
    """Compiled perception of B swarms (see the module docstring).

    Args:
        pos: positions ``(B, N, d)``.
        alive: alive mask ``(B, N)``.
        radius: visibility radius r.
        k: neighbour slots K.
        collision_distance: pairs closer than this collide.
        cells: force the cell list (True) or all pairs (False); ``None`` picks by size.
        heading: with a field of view, each robot's cone axis ``(B, N, d)`` (unit vectors);
            ``None``: no field of view.
        cos_min: robot i senses robot j only if ``cos∠(x_j - x_i, heading_i) >= cos_min``
            (:attr:`swarm_marl.core.faults.FieldOfView.cos_min`); used only with ``heading``.

    Returns:
        dict with ``nb_idx, nb_mask, nb_dist`` ``(B, N, K)``, ``degree, labels`` ``(B, N)``,
        ``components, min_distance, collisions`` ``(B,)``. The neighbour slots and degrees are
        those of the robots each robot senses (inside its cone); the rest are those of the
        proximity graph.
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    alive = np.ascontiguousarray(alive, dtype=np.bool_)
    b, n, d = pos.shape
    cone = heading is not None
    if cone:
        heading = np.ascontiguousarray(heading, dtype=np.float64)
        if heading.shape != pos.shape:
            raise ValueError(f"heading must have the shape of pos {pos.shape}, got {heading.shape}")
    else:
        heading = np.zeros((0, 0, d))
    out = {
        "nb_idx": np.empty((b, n, k), np.int64), "nb_mask": np.empty((b, n, k), np.bool_),
        "nb_dist": np.empty((b, n, k), np.float64), "degree": np.empty((b, n), np.int64),
        "labels": np.empty((b, n), np.int64), "components": np.empty(b, np.int64),
        "min_distance": np.empty(b, np.float64), "collisions": np.empty(b, np.int64),
    }
    use_cells = n >= CELL_LIST_MIN_N if cells is None else cells
    if use_cells:
        fn = _perceive_cells
    else:  # threads only pay off with enough swarms to share out
        fn = _perceive_pairs_parallel if b * n * n >= PARALLEL_MIN_PAIRS else _perceive_pairs_serial
    fn(pos, alive, float(radius), int(k), float(collision_distance), cone, heading, float(cos_min),
       out["nb_idx"], out["nb_mask"], out["nb_dist"], out["degree"], out["labels"],
       out["components"], out["min_distance"], out["collisions"])
    return out
