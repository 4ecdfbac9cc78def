"""Small-dt simulation of the pure laws, with the quantities the theorems talk about.

:func:`simulate` integrates ``ẋ = law(x)`` by forward Euler, all robots updated synchronously
from the same snapshot (docs/theory.md §3.2, §3.3.4), for a batch of B swarms at once. The
returned :class:`Trajectory` holds the positions and applied velocities of every step and
computes, vectorized over time and swarms, the barycenter, ``||e||``, the Lyapunov function V,
the proximity graph's connectivity, ``λ_2``, ``Δ_max``, ``|E|``, the speeds and the obstacle
clearance. :func:`simulate_path_following` adds the virtual-target guidance of theory §3.4.2.

These runs use the theorems' small ``dt`` (theory §8, §9), not the RL control period.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import numpy as np

from baselines.laws import (
    closest_virtual_robot,
    complete_adjacency,
    obstacle_potential,
    swarm_path_following,
)
from swarm_marl.core._validate import check_int, check_real
from swarm_marl.core.geometry import barycenter, deviations, pairwise_distances
from swarm_marl.core.graphs import (
    algebraic_connectivity,
    connected_components,
    num_edges,
    proximity_adjacency,
)
from swarm_marl.core.interactions import Interaction, make_interaction
from swarm_marl.core.obstacles import ObstacleSet

__all__ = [
    "ConnectivityLost",
    "Trajectory",
    "connected_start",
    "lyapunov",
    "simulate",
    "simulate_path_following",
]

Law = Callable[[np.ndarray], np.ndarray]


class ConnectivityLost(AssertionError):
    """A run used for a connected-graph theorem lost connectivity (its precondition failed)."""


def lyapunov(interaction: Interaction, pos: np.ndarray, adj: np.ndarray) -> np.ndarray:
    """``V = Σ_{i<j, j∈N_i} J(||x_i - x_j||)`` (Thms 3.2.1, 3.3.1, 4.1.1), shape ``(...)``.

    Args:
        interaction: the law g (its pair potential J, assumption A2).
        pos: positions ``(..., N, d)``.
        adj: boolean adjacency ``(..., N, N)`` (symmetric).
    """
    dist = pairwise_distances(pos)
    pot = np.where(adj, interaction.potential(dist), 0.0)
    return 0.5 * pot.sum(axis=(-2, -1))


@dataclass
class Trajectory:
    """A simulated run of B swarms (arrays indexed ``[step, swarm, ...]``).

    Attributes:
        dt: step length.
        pos: positions ``(K+1, B, N, d)``; ``pos[k]`` at time ``k·dt``.
        vel: velocities ``(K, B, N, d)`` applied over ``[k dt, (k+1) dt)``.
        radius: visibility radius of the graph metrics (``None``: complete graph).
        fixed_adjacency: the fixed topology ``(B, N, N)`` if the law used one.
        interaction: the law g (for V), or ``None``.
        alive: ``(B, N)`` mask or ``None``.
        obstacles: the obstacle field or ``None``.
        obstacle_potential: ``(gain, range, cutoff)`` of the obstacle potential added to V.
        extras: per-step series ``(K+1, B)`` (e.g. guidance errors).
    """

    dt: float
    pos: np.ndarray
    vel: np.ndarray
    radius: float | None = None
    fixed_adjacency: np.ndarray | None = None
    interaction: Interaction | None = None
    alive: np.ndarray | None = None
    obstacles: ObstacleSet | None = None
    obstacle_potential: tuple[float, float, str] | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    # -- time ---------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Number of integration steps K."""
        return self.vel.shape[0]

    @property
    def t(self) -> np.ndarray:
        """Times ``(K+1,)``."""
        return np.arange(self.steps + 1) * self.dt

    @property
    def n(self) -> int:
        """Robots per swarm."""
        return self.pos.shape[-2]

    # -- barycenter and cohesion ----------------------------------------------------------
    @cached_property
    def barycenter(self) -> np.ndarray:
        """``x̄(t)`` ``(K+1, B, d)``."""
        return barycenter(self.pos, self.alive)

    @cached_property
    def barycenter_drift(self) -> np.ndarray:
        """``max_k ||x̄[k] - x̄[0]||`` per swarm ``(B,)`` (Lemma 3.2.1: 0)."""
        d = self.barycenter - self.barycenter[0]
        return np.sqrt(np.einsum("...k,...k->...", d, d)).max(axis=0)

    @cached_property
    def deviation_norms(self) -> np.ndarray:
        """``||e_i(t)||`` ``(K+1, B, N)``."""
        e = deviations(self.pos, self.alive)
        r = np.sqrt(np.einsum("...k,...k->...", e, e))
        return r if self.alive is None else r * self.alive

    @cached_property
    def e_norm(self) -> np.ndarray:
        """``||e(t)|| = sqrt(Σ_i ||e_i||²)`` ``(K+1, B)``."""
        return np.sqrt((self.deviation_norms ** 2).sum(axis=-1))

    @property
    def radius_max(self) -> np.ndarray:
        """``max_i ||e_i(t)||`` ``(K+1, B)``."""
        return self.deviation_norms.max(axis=-1)

    @property
    def e_rms(self) -> np.ndarray:
        """``sqrt((1/n) Σ_i ||e_i||²)`` ``(K+1, B)`` (Thm 3.2.3)."""
        cnt = self.n if self.alive is None else np.maximum(self.alive.sum(-1), 1)
        return self.e_norm / np.sqrt(cnt)

    # -- graph ----------------------------------------------------------------------------
    @cached_property
    def adjacency(self) -> np.ndarray:
        """The graph of each step ``(K+1, B, N, N)``: fixed, proximity (``<= r``) or complete."""
        shape = self.pos.shape[:-1] + (self.n,)
        if self.fixed_adjacency is not None:
            return np.broadcast_to(self.fixed_adjacency, shape)
        if self.radius is None:
            return complete_adjacency(self.n, self.alive, self.pos.shape[:-2])
        return proximity_adjacency(pairwise_distances(self.pos), self.radius, self.alive)

    @cached_property
    def components(self) -> np.ndarray:
        """Connected components per step ``(K+1, B)``."""
        return connected_components(self.adjacency, self.alive)[0]

    @property
    def connected(self) -> np.ndarray:
        """Graph connected at each step ``(K+1, B)``."""
        return self.components == 1

    @property
    def always_connected(self) -> np.ndarray:
        """Graph connected at every step, per swarm ``(B,)`` (precondition of Thms 3.3.x)."""
        return self.connected.all(axis=0)

    def subset(self, index) -> "Trajectory":
        """The run restricted to some swarms (``index``: mask or indices over B), as a copy."""
        idx = np.arange(self.pos.shape[1])[index]
        obstacles = self.obstacles
        if obstacles is not None and obstacles.disc_centers.ndim == 3:  # one layout per swarm
            obstacles = ObstacleSet(dim=obstacles.dim, **{
                f: getattr(obstacles, f)[idx] for f in (
                    "disc_centers", "disc_radii", "box_lows", "box_highs", "wall_starts",
                    "wall_ends", "wall_half_widths")})
        return Trajectory(
            dt=self.dt, pos=self.pos[:, idx], vel=self.vel[:, idx], radius=self.radius,
            fixed_adjacency=None if self.fixed_adjacency is None else self.fixed_adjacency[idx],
            interaction=self.interaction, alive=None if self.alive is None else self.alive[idx],
            obstacles=obstacles, obstacle_potential=self.obstacle_potential,
            extras={k: v[:, idx] for k, v in self.extras.items()})

    def require_connected(self) -> None:
        """Check the precondition of the connected-graph theorems (Thms 3.3.1-3.3.5, 4.1.x).

        Raises:
            ConnectivityLost: naming the swarms and the first step at which their graph was
                disconnected (theory §3.3.4, §10.4: connectivity is assumed, not
                guaranteed by the laws).
        """
        bad = np.nonzero(~self.always_connected)[0]
        if bad.size:
            first = [int(np.argmax(~self.connected[:, b])) for b in bad]
            where = ", ".join(f"swarm {b} at step {k} (t={k * self.dt:.4g})"
                              for b, k in zip(bad.tolist(), first, strict=True))
            raise ConnectivityLost(f"the proximity graph lost connectivity: {where}; the "
                                   "connected-graph bounds do not apply to this run")

    @cached_property
    def lambda2(self) -> np.ndarray:
        """``λ_2(L_G(t))`` ``(K+1, B)`` (0 when disconnected)."""
        return algebraic_connectivity(self.adjacency, self.components)

    @cached_property
    def delta_max(self) -> np.ndarray:
        """``Δ_max(G(t))`` ``(K+1, B)``."""
        return self.adjacency.sum(axis=-1).max(axis=-1)

    @cached_property
    def num_edges(self) -> np.ndarray:
        """``|E(t)|`` ``(K+1, B)``."""
        return num_edges(self.adjacency)

    # -- energy, speeds, clearance ----------------------------------------------------------
    @cached_property
    def V(self) -> np.ndarray:  # noqa: N802  (the thesis' symbol)
        """Lyapunov function ``Σ_{i<j∈E} J(ρ_ij) + Σ_i U_o(d_i)`` ``(K+1, B)``."""
        if self.interaction is None:
            raise ValueError("Trajectory.V needs the interaction law (pass interaction=...)")
        v = lyapunov(self.interaction, self.pos, self.adjacency)
        if self.obstacles is not None and self.obstacle_potential is not None:
            gain, rng_o, cutoff = self.obstacle_potential
            _, sd = closest_virtual_robot(self.obstacles, self.pos)
            v = v + obstacle_potential(sd, gain, rng_o, cutoff).sum(axis=-1)
        return v

    @cached_property
    def speed(self) -> np.ndarray:
        """``||ẋ_i||`` ``(K, B, N)``."""
        return np.sqrt(np.einsum("...k,...k->...", self.vel, self.vel))

    @property
    def speed_max(self) -> np.ndarray:
        """``max_i ||ẋ_i||`` per step ``(K, B)``."""
        return self.speed.max(axis=-1)

    @property
    def residual(self) -> np.ndarray:
        """``max_i ||u_i||`` at the last step ``(B,)`` (equilibrium check)."""
        return self.speed[-1].max(axis=-1)

    @cached_property
    def clearance(self) -> np.ndarray:
        """``min_i dist(x_i, O)`` per step ``(K+1, B)`` (``inf`` without obstacles)."""
        if self.obstacles is None:
            return np.full(self.pos.shape[:2], np.inf)
        _, sd = closest_virtual_robot(self.obstacles, self.pos)
        if self.alive is not None:
            sd = np.where(self.alive, sd, np.inf)
        return sd.min(axis=-1)

    def entry_step(self, radius: np.ndarray, series: np.ndarray | None = None) -> np.ndarray:
        """First step from which ``series`` (default ``||e||``) stays ``<= radius``, per swarm.

        Returns ``K+1`` for a swarm that is not inside at the end.
        """
        s = self.e_norm if series is None else series
        inside = s <= np.asarray(radius)
        # last step outside, +1
        outside = ~inside
        k = s.shape[0]
        last_out = np.where(outside.any(axis=0), k - 1 - np.argmax(outside[::-1], axis=0), -1)
        return last_out + 1


def connected_start(rng: np.random.Generator, batch: int, n: int, half: float, radius: float,
                    center: np.ndarray | None = None, obstacles: ObstacleSet | None = None,
                    min_clearance: float = 0.0, max_tries: int = 1000) -> np.ndarray:
    """Uniform starts in ``center + [-half, half]^2`` whose proximity graph is connected.

    Swarms are drawn one at a time from ``rng`` and rejected until connected (and, with
    ``obstacles``, until every robot is farther than ``min_clearance`` from them), so the
    accepted starts depend only on the seed (theory §3.3.4: a local-interaction test needs a
    connected start).

    Returns:
        ``(batch, n, 2)``.

    Raises:
        ValueError: no valid start in ``max_tries`` draws.
    """
    c = np.zeros(2) if center is None else np.asarray(center, float)
    out: list[np.ndarray] = []
    for _ in range(max_tries):
        p = c + rng.uniform(-half, half, (n, 2))
        if connected_components(proximity_adjacency(pairwise_distances(p), radius))[0] != 1:
            continue
        if obstacles is not None and closest_virtual_robot(obstacles, p)[1].min() <= min_clearance:
            continue
        out.append(p)
        if len(out) == batch:
            return np.array(out)
    raise ValueError(f"no connected start found in max_tries={max_tries} draws (n={n}, "
                     f"half={half:g}, radius={radius:g}); lower half or raise radius")


def _check_sim(pos0, dt, steps):
    pos0 = np.asarray(pos0, dtype=float)
    if pos0.ndim == 2:
        pos0 = pos0[None]
    if pos0.ndim != 3:
        raise ValueError(f"pos0 must have shape (B, N, d) or (N, d), got {pos0.shape}")
    if not np.all(np.isfinite(pos0)):
        raise ValueError("pos0 must be finite")
    return pos0, check_real("dt", dt, low=0.0, low_open=True), check_int("steps", steps, low=1)


def _integrate(step_fn, pos0, dt, steps):
    pos = np.empty((steps + 1,) + pos0.shape)
    vel = np.empty((steps,) + pos0.shape)
    pos[0] = pos0
    for k in range(steps):
        v = step_fn(pos[k], k)
        if not np.all(np.isfinite(v)):
            raise FloatingPointError(f"the law returned a non-finite velocity at step {k}; "
                                     "lower dt (the inverse-square law is stiff, theory §3.3.4)")
        vel[k] = v
        pos[k + 1] = pos[k] + dt * v
    return pos, vel


def simulate(law: Law, pos0: np.ndarray, dt: float, steps: int, *,
             interaction: Interaction | None = None, radius: float | None = None,
             adjacency: np.ndarray | None = None, alive: np.ndarray | None = None,
             obstacles: ObstacleSet | None = None,
             obstacle_potential: tuple[float, float, str] | None = None) -> Trajectory:
    """Forward-Euler run ``x[k+1] = x[k] + dt · law(x[k])`` of B swarms (synchronous update).

    Args:
        law: ``law(pos (B, N, d)) -> vel (B, N, d)``, e.g.
            ``functools.partial(baselines.laws.local_aggregation, interaction=g, radius=r)``.
        pos0: initial positions ``(B, N, d)`` (or ``(N, d)``).
        dt: step length (> 0); use the small dt of theory §8 for theorem checks.
        steps: number of steps K (>= 1).
        interaction: the law g, for the Lyapunov function V.
        radius: visibility radius of the graph metrics (``None`` and no ``adjacency``: the
            complete graph, as for Eq. (3.2.1)).
        adjacency: the fixed topology, if the law uses one (V is then summed over it).
        alive: optional ``(B, N)`` mask for the metrics.
        obstacles: obstacle field for the clearance metric.
        obstacle_potential: ``(b_o, r_o, cutoff)`` to add ``Σ_i U_o(d_i)`` to V.

    Returns:
        A :class:`Trajectory`.
    """
    pos0, dt, steps = _check_sim(pos0, dt, steps)
    pos, vel = _integrate(lambda x, _k: law(x), pos0, dt, steps)
    fixed = None if adjacency is None else np.broadcast_to(
        np.asarray(adjacency, bool), pos0.shape[:-1] + (pos0.shape[-2],))
    return Trajectory(dt=dt, pos=pos, vel=vel, radius=radius, fixed_adjacency=fixed,
                      interaction=None if interaction is None else make_interaction(interaction),
                      alive=alive, obstacles=obstacles, obstacle_potential=obstacle_potential)


def simulate_path_following(pos0: np.ndarray, interaction: Interaction, radius: float, path,
                            gains, dt: float, steps: int, s0: np.ndarray | None = None,
                            psi0: np.ndarray | None = None, obstacles: ObstacleSet | None = None,
                            obstacle_range: float | None = None, obstacle_gain: float = 5.0,
                            cutoff: str = "smooth") -> Trajectory:
    """Swarm path following (Eqs. 3.4.5-3.4.6; theory §3.4.2 "Discrete form").

    Each step: the guidance law of :func:`swarm_marl.core.guidance.guidance_step` reads the
    barycenter ``x̄``, the virtual-target abscissa ``s`` and the integrated heading ``ψ̂``
    and returns ``u_g = U [cos ψ̂, sin ψ̂]``; every robot applies
    :func:`baselines.laws.swarm_path_following`; then ``s`` and ``ψ̂`` advance.

    Args:
        pos0: initial positions ``(B, N, 2)`` or ``(N, 2)``.
        interaction: the law g.
        radius: visibility radius ``r``.
        path: a :class:`swarm_marl.core.paths.Path` or a spec for ``make_path``.
        gains: :class:`swarm_marl.core.guidance.GuidanceGains`.
        dt: step length.
        steps: number of steps.
        s0: initial abscissae ``(B,)`` (default: the projection of the initial barycenter).
        psi0: initial headings ``(B,)`` (default: the path tangent angle at ``s0``).
        obstacles, obstacle_range, obstacle_gain, cutoff: optional obstacle field and the
            virtual-robot repulsion added to the law (see
            :func:`baselines.laws.swarm_path_following`).

    Returns:
        A :class:`Trajectory` whose ``extras`` hold ``s``, ``psi_hat``, ``s1``, ``y1`` and
        ``psi_tilde`` ``(K+1, B)``.
    """
    from swarm_marl.core.guidance import frenet_errors, guidance_step
    from swarm_marl.core.paths import make_path

    pos0, dt, steps = _check_sim(pos0, dt, steps)
    if pos0.shape[-1] != 2:
        raise ValueError(f"path following is planar: pos0 must have d = 2, got {pos0.shape}")
    path = make_path(path)
    interaction = make_interaction(interaction)
    b = pos0.shape[0]
    xb0 = pos0.mean(axis=-2)
    s = path.project(xb0) if s0 is None else np.broadcast_to(np.asarray(s0, float), (b,)).copy()
    psi = path.tangent_angle(s) if psi0 is None else np.broadcast_to(
        np.asarray(psi0, float), (b,)).copy()
    series = {key: np.empty((steps + 1, b)) for key in ("s", "psi_hat", "s1", "y1", "psi_tilde")}
    state = {"s": s, "psi": psi}

    def step(x, k):
        xb = x.mean(axis=-2)
        u_g, s_next, psi_next, info = guidance_step(path, gains, state["s"], state["psi"], xb, dt)
        series["s"][k], series["psi_hat"][k] = state["s"], state["psi"]
        for key in ("s1", "y1", "psi_tilde"):
            series[key][k] = info[key]
        state["s"], state["psi"] = s_next, psi_next
        return swarm_path_following(x, interaction, radius, u_g, obstacles=obstacles,
                                    obstacle_range=obstacle_range, obstacle_gain=obstacle_gain,
                                    cutoff=cutoff)

    pos, vel = _integrate(step, pos0, dt, steps)
    s1, y1, pt = frenet_errors(path, state["s"], pos[-1].mean(axis=-2), state["psi"])
    series["s"][-1], series["psi_hat"][-1] = state["s"], state["psi"]
    series["s1"][-1], series["y1"][-1], series["psi_tilde"][-1] = s1, y1, pt
    return Trajectory(dt=dt, pos=pos, vel=vel, radius=radius, interaction=interaction,
                      obstacles=obstacles, extras=series)
