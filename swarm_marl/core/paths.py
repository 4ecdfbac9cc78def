"""Planar paths parametrised by the curvilinear abscissa s (thesis Sec. 3.4; docs/theory.md §3.4.1).

The virtual-target guidance law of theory §3.4.1 needs, at the abscissa s of the virtual target,
the path point P(s), the tangent angle ψ_p(s) of the Serret–Frenet frame and the signed
curvature c_c(s) (positive for left turns). Every path here is parametrised by arc length
(unit speed: ||dP/ds|| = 1), so that

    dP/ds = [cos ψ_p(s), sin ψ_p(s)],        dψ_p/ds = c_c(s).

All methods are vectorized over any shape of ``s`` (``point`` appends a trailing axis of 2)
and over any leading shape of query points ``x`` in :meth:`Path.project`.

=================  =====================================================  ==============
kind               parametrisation                                        length
=================  =====================================================  ==============
``StraightLine``   P(s) = start + s [cos h, sin h], s ∈ R                 inf
``Circle``         angle s/R from the +x axis (CCW) or -s/R (CW)          2πR, periodic
``Lemniscate``     Gerono or Bernoulli figure-eight; arc length by a      numeric,
                   precomputed Gauss–Legendre table + Newton refinement   periodic
``Waypoints``      polyline whose corners are filleted by circular arcs   sum of pieces;
                   (finite, piecewise-constant curvature)                 periodic if closed
=================  =====================================================  ==============

:func:`make_path` builds one from a name with defaults, a dict ``{"kind": name, **fields}``
or passes an instance through. Paths are frozen dataclasses (hashable, picklable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Mapping

import numpy as np

from swarm_marl.core._validate import check_array, check_choice, check_int, check_real

__all__ = [
    "PATH_KINDS",
    "Path",
    "StraightLine",
    "Circle",
    "Lemniscate",
    "Waypoints",
    "make_path",
    "wrap_angle",
]

TWO_PI = 2.0 * math.pi

# 8-point Gauss–Legendre nodes and weights on [-1, 1] (exact for polynomials of degree 15)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles into ``[-π, π)``."""
    return np.mod(np.asarray(a, dtype=float) + math.pi, TWO_PI) - math.pi


def _point2(name: str, value: Any) -> tuple[float, float]:
    a = check_array(name, value, shape=(2,))
    return (float(a[0]), float(a[1]))


class Path:
    """Interface of a planar path parametrised by arc length s (see the module docstring).

    Subclasses implement :meth:`point`, :meth:`tangent_angle`, :meth:`curvature` and
    :attr:`length`; :meth:`project` has a generic implementation (dense sampling, then
    Newton iterations on ``(P(s) - x)·t(s) = 0``) that the simple shapes override exactly.
    """

    #: True when the path is periodic (s and s + length are the same point)
    closed: ClassVar[bool] = False

    @property
    def length(self) -> float:
        """Total arc length (``inf`` for an unbounded path)."""
        raise NotImplementedError

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """P(s), shape ``s.shape + (2,)``."""
        raise NotImplementedError

    def tangent_angle(self, s: np.ndarray | float) -> np.ndarray:
        """ψ_p(s), the angle of the unit tangent dP/ds, in ``[-π, π)``."""
        raise NotImplementedError

    def curvature(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature c_c(s) = dψ_p/ds (positive for left turns)."""
        raise NotImplementedError

    # -- generic helpers ----------------------------------------------------------------
    def frame(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(P(s), ψ_p(s), c_c(s))`` in one call (shared work where a path has any)."""
        return self.point(s), self.tangent_angle(s), self.curvature(s)

    def tangent(self, s: np.ndarray | float) -> np.ndarray:
        """Unit tangent ``[cos ψ_p, sin ψ_p]``, shape ``s.shape + (2,)``."""
        a = self.tangent_angle(s)
        return np.stack([np.cos(a), np.sin(a)], axis=-1)

    def normal(self, s: np.ndarray | float) -> np.ndarray:
        """Unit left normal ``[-sin ψ_p, cos ψ_p]`` (the +y axis of the Serret–Frenet frame)."""
        a = self.tangent_angle(s)
        return np.stack([-np.sin(a), np.cos(a)], axis=-1)

    def _sample_grid(self) -> np.ndarray:
        """Abscissae sampled densely over one period (or the finite extent) for projection."""
        n = 2048
        return np.linspace(0.0, self.length, n, endpoint=not self.closed)

    def project(self, x: np.ndarray) -> np.ndarray:
        """Abscissa of the closest path point to ``x`` (``(..., 2)`` → ``(...)``).

        Used to initialise the virtual target. Generic version: nearest of a dense sample,
        refined by safeguarded Newton steps on ``f(s) = (P(s) - x)·t(s)`` whose derivative is
        ``1 + c_c (P(s) - x)·n(s)``. Periodic paths return s in ``[0, length)``.
        """
        x = check_array("x", x)
        if x.shape[-1:] != (2,):
            raise ValueError(f"x must have shape (..., 2), got {x.shape}")
        grid = self._sample_grid()
        pts = self.point(grid)                                      # (G, 2)
        diff = x[..., None, :] - pts                                # (..., G, 2)
        k = np.argmin(np.einsum("...k,...k->...", diff, diff), axis=-1)
        s = grid[k]
        h = float(grid[1] - grid[0]) if grid.size > 1 else 1.0
        for _ in range(12):
            d = self.point(s) - x
            a = self.tangent_angle(s)
            t = np.stack([np.cos(a), np.sin(a)], axis=-1)
            n = np.stack([-np.sin(a), np.cos(a)], axis=-1)
            f = np.einsum("...k,...k->...", d, t)
            fp = 1.0 + self.curvature(s) * np.einsum("...k,...k->...", d, n)
            step = -f / np.maximum(fp, 0.1)
            s = s + np.clip(step, -h, h)
        if self.closed:
            s = np.mod(s, self.length)
        return s


# ---------------------------------------------------------------------------------------------
# straight line and circle (exact)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StraightLine(Path):
    """The line P(s) = start + s [cos heading, sin heading], s ∈ R (c_c = 0).

    Args:
        start: the point at s = 0, ``(2,)``.
        heading: direction of increasing s, radians.
    """

    start: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _point2("path.start", self.start))
        object.__setattr__(self, "heading", check_real("path.heading", self.heading))

    @property
    def length(self) -> float:
        return math.inf

    def point(self, s):
        s = np.asarray(s, dtype=float)
        return np.stack([self.start[0] + s * math.cos(self.heading),
                         self.start[1] + s * math.sin(self.heading)], axis=-1)

    def tangent_angle(self, s):
        return np.full(np.shape(s), float(wrap_angle(self.heading)))

    def curvature(self, s):
        return np.zeros(np.shape(s))

    def project(self, x):
        x = check_array("x", x)
        if x.shape[-1:] != (2,):
            raise ValueError(f"x must have shape (..., 2), got {x.shape}")
        return ((x[..., 0] - self.start[0]) * math.cos(self.heading)
                + (x[..., 1] - self.start[1]) * math.sin(self.heading))


@dataclass(frozen=True)
class Circle(Path):
    """A circle of centre C and radius R, starting at C + (R, 0) (c_c = ±1/R).

    Args:
        center: C, ``(2,)``.
        radius: R > 0.
        ccw: counter-clockwise (left turns, c_c = +1/R) when True, clockwise otherwise.
    """

    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 15.0
    ccw: bool = True
    closed: ClassVar[bool] = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point2("path.center", self.center))
        object.__setattr__(self, "radius", check_real("path.radius", self.radius, low=0.0,
                                                      low_open=True))
        if not isinstance(self.ccw, (bool, np.bool_)):
            raise ValueError(f"path.ccw must be a bool, got {self.ccw!r}")

    @property
    def length(self) -> float:
        return TWO_PI * self.radius

    @property
    def _sign(self) -> float:
        return 1.0 if self.ccw else -1.0

    def point(self, s):
        th = self._sign * np.asarray(s, dtype=float) / self.radius
        return np.stack([self.center[0] + self.radius * np.cos(th),
                         self.center[1] + self.radius * np.sin(th)], axis=-1)

    def tangent_angle(self, s):
        th = self._sign * np.asarray(s, dtype=float) / self.radius
        return wrap_angle(th + self._sign * math.pi / 2)

    def curvature(self, s):
        return np.full(np.shape(s), self._sign / self.radius)

    def project(self, x):
        x = check_array("x", x)
        if x.shape[-1:] != (2,):
            raise ValueError(f"x must have shape (..., 2), got {x.shape}")
        th = np.arctan2(x[..., 1] - self.center[1], x[..., 0] - self.center[0])
        return np.mod(self._sign * th * self.radius, self.length)


# ---------------------------------------------------------------------------------------------
# lemniscate (numerical arc length)
# ---------------------------------------------------------------------------------------------
LEMNISCATE_FORMS = ("gerono", "bernoulli")


@dataclass(frozen=True)
class Lemniscate(Path):
    """A figure-eight, re-parametrised by arc length with a precomputed table (periodic).

    With the curve parameter t ∈ [0, 2π) and a = ``scale`` (the half-width):

    * ``gerono``: (a cos t, a sin t cos t);
    * ``bernoulli``: (a cos t, a sin t cos t) / (1 + sin² t).

    s = 0 is the rightmost point (a, 0), traversed upwards (the right lobe counter-clockwise,
    the left lobe clockwise). The arc length S(t) is tabulated on ``table_size`` intervals
    with 8-point Gauss–Legendre quadrature; t(s) is then found by interpolation and three
    Newton steps on S(t) = s, so the parametrisation has unit speed to ~1e-12.

    Args:
        center: centre (the crossing point), ``(2,)``.
        scale: half-width a > 0.
        form: ``"gerono"`` or ``"bernoulli"``.
        table_size: number of tabulated intervals (>= 64).
    """

    center: tuple[float, float] = (0.0, 0.0)
    scale: float = 15.0
    form: str = "gerono"
    table_size: int = 1024
    closed: ClassVar[bool] = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point2("path.center", self.center))
        object.__setattr__(self, "scale", check_real("path.scale", self.scale, low=0.0,
                                                     low_open=True))
        check_choice("path.form", self.form, LEMNISCATE_FORMS)
        object.__setattr__(self, "table_size", check_int("path.table_size", self.table_size,
                                                         low=64))
        t = np.linspace(0.0, TWO_PI, self.table_size + 1)
        seg = self._integral(t[:-1], t[1:])
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        object.__setattr__(self, "_t", t)
        object.__setattr__(self, "_S", cum)

    # derivatives of the curve parameter map (relative to the centre)
    def _derivs(self, t: np.ndarray):
        a = self.scale
        ct, st = np.cos(t), np.sin(t)
        s2, c2 = np.sin(2 * t), np.cos(2 * t)
        nx, nx1, nx2 = a * ct, -a * st, -a * ct
        ny, ny1, ny2 = 0.5 * a * s2, a * c2, -2.0 * a * s2
        if self.form == "gerono":
            return (nx, ny), (nx1, ny1), (nx2, ny2)
        # quotient N / D with D = 1 + sin² t
        D, D1, D2 = 1.0 + st * st, s2, 2.0 * c2

        def q(N, N1, N2):
            f = N / D
            f1 = N1 / D - N * D1 / D**2
            f2 = N2 / D - 2.0 * N1 * D1 / D**2 - N * D2 / D**2 + 2.0 * N * D1**2 / D**3
            return f, f1, f2

        x, x1, x2 = q(nx, nx1, nx2)
        y, y1, y2 = q(ny, ny1, ny2)
        return (x, y), (x1, y1), (x2, y2)

    def _speed(self, t: np.ndarray) -> np.ndarray:
        _, (x1, y1), _ = self._derivs(t)
        return np.hypot(x1, y1)

    def _integral(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """∫_lo^hi ||f'(t)|| dt by 8-point Gauss–Legendre (elementwise)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = 0.5 * (hi - lo)
        mid = 0.5 * (hi + lo)
        nodes = mid[..., None] + half[..., None] * _GL_X
        return half * (self._speed(nodes) @ _GL_W)

    @property
    def length(self) -> float:
        return float(self._S[-1])

    def _t_of_s(self, s) -> np.ndarray:
        L = self.length
        sig = np.mod(np.asarray(s, dtype=float), L)
        k = np.clip(np.searchsorted(self._S, sig, side="right") - 1, 0, self.table_size - 1)
        t0, S0 = self._t[k], self._S[k]
        h = self._t[k + 1] - t0
        t = t0 + h * (sig - S0) / (self._S[k + 1] - S0)
        for _ in range(3):
            t = t - (S0 + self._integral(t0, t) - sig) / self._speed(t)
        return t

    def frame(self, s):
        (x, y), (x1, y1), (x2, y2) = self._derivs(self._t_of_s(s))
        pt = np.stack([self.center[0] + x, self.center[1] + y], axis=-1)
        return pt, wrap_angle(np.arctan2(y1, x1)), (x1 * y2 - y1 * x2) / np.hypot(x1, y1) ** 3

    def point(self, s):
        (x, y), _, _ = self._derivs(self._t_of_s(s))
        return np.stack([self.center[0] + x, self.center[1] + y], axis=-1)

    def tangent_angle(self, s):
        _, (x1, y1), _ = self._derivs(self._t_of_s(s))
        return wrap_angle(np.arctan2(y1, x1))

    def curvature(self, s):
        _, (x1, y1), (x2, y2) = self._derivs(self._t_of_s(s))
        return (x1 * y2 - y1 * x2) / np.hypot(x1, y1) ** 3


# ---------------------------------------------------------------------------------------------
# waypoints (polyline with arc fillets)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Waypoints(Path):
    """A polyline through ``points`` whose corners are rounded by tangent circular arcs.

    At a corner of turning angle θ the two segments are joined by an arc of radius
    ρ = min(corner_radius, ½ ℓ_min / tan(|θ|/2)) (ℓ_min: the shorter adjacent segment), so
    arcs never overlap, the path is C¹ and its curvature is finite and piecewise constant
    (±1/ρ on arcs, 0 on straight pieces). An open path starts at ``points[0]`` (s = 0) and
    ends at ``points[-1]`` (s = length); beyond either end it continues along the end
    tangent, so P(s) is defined for every s. A closed path is periodic (the last point is
    joined back to the first; a repeated first point at the end is dropped).

    Args:
        points: waypoints ``(M, 2)``, M >= 2 (M >= 3 if closed), consecutive points distinct.
        closed: join the last point to the first.
        corner_radius: the largest fillet radius (> 0).
    """

    points: tuple[tuple[float, float], ...] = ()
    closed: bool = False  # type: ignore[misc]  # an instance field here, a ClassVar elsewhere
    corner_radius: float = 1.0

    def __post_init__(self) -> None:
        pts = check_array("path.points", self.points)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"path.points must have shape (M, 2), got {pts.shape}")
        if not isinstance(self.closed, (bool, np.bool_)):
            raise ValueError(f"path.closed must be a bool, got {self.closed!r}")
        closed = bool(self.closed)
        if closed and len(pts) >= 2 and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        need = 3 if closed else 2
        if len(pts) < need:
            raise ValueError(f"path.points needs at least {need} waypoints for "
                             f"closed={closed}, got {len(pts)}")
        rho_max = check_real("path.corner_radius", self.corner_radius, low=0.0, low_open=True)
        object.__setattr__(self, "points", tuple((float(a), float(b)) for a, b in pts))
        object.__setattr__(self, "closed", closed)
        object.__setattr__(self, "corner_radius", rho_max)

        nxt = np.roll(pts, -1, axis=0) if closed else pts[1:]
        seg = nxt - (pts if closed else pts[:-1])           # (S, 2) segment vectors
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        scale = max(float(np.abs(pts).max()), 1.0)
        if np.any(seg_len <= 1e-9 * scale):
            bad = int(np.argmax(seg_len <= 1e-9 * scale))
            raise ValueError(f"path.points has two consecutive equal waypoints at index {bad}")
        head = np.arctan2(seg[:, 1], seg[:, 0])
        n_seg = len(seg)
        # corner c sits at the start of segment c (between segment c-1 and c)
        corners = list(range(n_seg)) if closed else list(range(1, n_seg))
        tau = np.zeros(n_seg + 1)       # tangent length cut at the start of segment i (index i)
        arcs = {}
        for c in corners:
            prev = (c - 1) % n_seg
            theta = float(wrap_angle(head[c] - head[prev]))
            if abs(theta) < 1e-12:
                continue
            if abs(theta) > math.pi - 1e-9:
                raise ValueError(f"path.points reverses direction at waypoint {c} (a U-turn "
                                 "cannot be filleted); insert an intermediate waypoint")
            half_tan = math.tan(abs(theta) / 2)
            rho = min(rho_max, 0.5 * min(seg_len[prev], seg_len[c]) / half_tan)
            tau[c] = rho * half_tan
            arcs[c] = (rho, theta)
        if closed:
            tau[n_seg] = tau[0]
        # pieces: (start point, start heading, curvature, length)
        q, h0, kap, ln = [], [], [], []
        start = pts if closed else pts[:-1]
        for i in range(n_seg):
            u = seg[i] / seg_len[i]
            a_cut = tau[i]
            b_cut = tau[i + 1] if (closed or i + 1 < n_seg) else 0.0
            line_len = seg_len[i] - a_cut - b_cut
            if i == 0 or i == n_seg - 1 or line_len > 1e-12 * scale:
                q.append(start[i] + a_cut * u)
                h0.append(head[i])
                kap.append(0.0)
                ln.append(max(line_len, 0.0))
            c = (i + 1) % n_seg if closed else i + 1
            if c in arcs:
                rho, theta = arcs[c]
                q.append(start[i] + (seg_len[i] - b_cut) * u)
                h0.append(head[i])
                kap.append(math.copysign(1.0 / rho, theta))
                ln.append(rho * abs(theta))
        q_a, ln_a = np.asarray(q), np.asarray(ln)
        object.__setattr__(self, "_q", q_a)
        object.__setattr__(self, "_h0", np.asarray(h0))
        object.__setattr__(self, "_kap", np.asarray(kap))
        object.__setattr__(self, "_s0", np.concatenate([[0.0], np.cumsum(ln_a)[:-1]]))
        object.__setattr__(self, "_len", float(ln_a.sum()))

    @property
    def length(self) -> float:
        return self._len

    @property
    def breakpoints(self) -> np.ndarray:
        """Abscissae where one piece ends and the next begins (curvature may jump there)."""
        return self._s0.copy()

    @property
    def extends(self) -> bool:
        """Open paths continue along their end tangents beyond [0, length]."""
        return not self.closed

    def _locate(self, s):
        s = np.asarray(s, dtype=float)
        if self.closed:
            s = np.mod(s, self._len)
        k = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        return k, s - self._s0[k]

    def frame(self, s):
        k, sig = self._locate(s)
        q, h0, kap = self._q[k], self._h0[k], self._kap[k]
        h = h0 + kap * sig
        arc = kap != 0.0
        ks = np.where(arc, kap, 1.0)
        dx = np.where(arc, (np.sin(h) - np.sin(h0)) / ks, sig * np.cos(h0))
        dy = np.where(arc, (np.cos(h0) - np.cos(h)) / ks, sig * np.sin(h0))
        return q + np.stack([dx, dy], axis=-1), wrap_angle(h), kap.astype(float)

    def point(self, s):
        return self.frame(s)[0]

    def tangent_angle(self, s):
        k, sig = self._locate(s)
        return wrap_angle(self._h0[k] + self._kap[k] * sig)

    def curvature(self, s):
        k, _ = self._locate(s)
        return self._kap[k].astype(float)

    def _sample_grid(self) -> np.ndarray:
        n = max(2048, int(8 * len(self._s0)))
        return np.linspace(0.0, self._len, n, endpoint=not self.closed)


# ---------------------------------------------------------------------------------------------
# factory
# ---------------------------------------------------------------------------------------------
PATH_KINDS: dict[str, type[Path]] = {
    "line": StraightLine,
    "circle": Circle,
    "lemniscate": Lemniscate,
    "waypoints": Waypoints,
}


def make_path(spec: Any = "circle") -> Path:
    """A path from a spec.

    Args:
        spec: a :class:`Path` instance (returned as is); a name (``"line"``, ``"circle"``,
            ``"lemniscate"``) giving the defaults (line through the origin along +x; CCW
            circle of radius 15 centred at the origin; Gerono lemniscate of half-width 15);
            or a dict ``{"kind": name, **fields}`` such as
            ``{"kind": "waypoints", "points": [[0, 0], [10, 0], [10, 10]]}``.

    Raises:
        ValueError: unknown kind, unknown field, or an invalid field value (the message
            names it).
    """
    if isinstance(spec, Path):
        return spec
    if isinstance(spec, str):
        if spec == "waypoints":
            raise ValueError("path 'waypoints' needs points: pass "
                             "{'kind': 'waypoints', 'points': [[x0, y0], [x1, y1], ...]}")
        check_choice("path", spec, tuple(k for k in PATH_KINDS if k != "waypoints"))
        return PATH_KINDS[spec]()
    if isinstance(spec, Mapping):
        spec = dict(spec)
        if "kind" not in spec:
            raise ValueError(f"path dict needs a 'kind' key, one of {list(PATH_KINDS)}; "
                             f"got keys {sorted(spec)}")
        kind = check_choice("path['kind']", spec.pop("kind"), tuple(PATH_KINDS))
        cls = PATH_KINDS[kind]
        allowed = [f.name for f in fields(cls)]
        unknown = sorted(set(spec) - set(allowed))
        if unknown:
            raise ValueError(f"unknown field(s) {unknown} for path kind {kind!r}; "
                             f"allowed: {allowed}")
        return cls(**spec)
    raise ValueError("path must be a Path instance, a name in "
                     f"{[k for k in PATH_KINDS if k != 'waypoints']} or a dict "
                     f"{{'kind': ..., ...}}; got {type(spec).__name__}")
