"""Reproduce the swarm studies of thesis Chapter 6 with the analytic laws (docs/theory.md §8 S1-S5).

Studies (each with the theorems it exercises; figures are PNG files in ``--out``):

* **6.4 local aggregation** (S1, S2 and a sparse-graph run; Gazi-Passino and finite-time
  checks): ``fig_6_13_local_aggregation.png`` (four snapshots with the proximity links),
  ``fig_local_radius_vs_bound.png`` (``||e(t)||`` against the Thm 3.3.2 / 3.3.3 bounds on
  ``G(t)``, and ``λ_2(t)``), ``fig_local_finite_time.png`` (entry into ``(1+θ)ρ`` against
  ``t*``, theory §3.3.3; Thm 3.2.2's ``t̄``).
* **6.5 USV swarm path following** (S5, without and with an obstacle; Figs 6.14-6.16):
  ``fig_6_14_usv_path_following.png`` (trajectories), ``fig_6_15_usv_speeds_errors.png``
  (speeds and ``s_1, y_1, ψ̃``), ``fig_6_16_usv_obstacle.png`` (the obstacle run and its
  clearance).
* **6.6 saturated aggregation with obstacles** (S3, S4; Fig 6.17):
  ``fig_6_17_saturated_obstacles.png`` (trajectories around the disc, smooth and hard
  cut-off), ``fig_saturated_speeds.png`` (max speed against k), ``fig_saturated_clearance.png``
  (clearance over time), ``fig_saturated_radius_vs_bound.png``.

``thesis_table.md`` (and ``thesis_metrics.json``) list, for each theorem, the measured value,
the relation, the bound, the provenance tag of the bound ([T] thesis, [L] literature,
[R] reconstruction, see docs/theory.md §0.1) and whether it holds (worst case over the swarms of the run).
The thesis' own simulation parameters are unknown [U]; the scenarios are the proposals S1-S5 of theory §8.

Usage::

    python -m train.reproduce_thesis --out runs/thesis [--seed 0] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from baselines import bounds, laws
from baselines.simulate import (
    ConnectivityLost,
    Trajectory,
    connected_start,
    simulate,
    simulate_path_following,
)
from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.guidance import GuidanceGains
from swarm_marl.core.interactions import Interaction, interaction_forces
from swarm_marl.core.obstacles import ObstacleSet
from swarm_marl.core.paths import Circle, StraightLine

__all__ = ["Args", "Row", "main", "run"]


@dataclass
class Args:
    """Command-line configuration."""

    out: str = "runs/thesis"
    """Output folder for the PNG figures, ``thesis_table.md`` and ``thesis_metrics.json``."""
    seed: int = 0
    """Root seed; each study draws its starts from its own child of ``SeedSequence(seed)``."""
    swarms: int = 4
    """Swarms (independent starts) per run."""
    quick: bool = False
    """Short runs for tests: one swarm per run and shorter horizons (bounds still checked)."""


@dataclass
class Row:
    """One line of the metrics table."""

    study: str
    theorem: str
    quantity: str
    measured: float
    relation: str
    bound: float
    tag: str
    holds: bool
    note: str = ""


@dataclass
class _Ctx:
    args: Args
    out: Path
    rows: list[Row] = field(default_factory=list)
    rngs: dict[str, np.random.Generator] = field(default_factory=dict)

    @property
    def b(self) -> int:
        return 1 if self.args.quick else self.args.swarms

    def horizon(self, full: float, quick: float) -> float:
        return quick if self.args.quick else full

    def rng(self, name: str) -> np.random.Generator:
        return self.rngs[name]

    def connected(self, tr: Trajectory, study: str, label: str) -> Trajectory:
        """Report the connectivity precondition and keep the swarms that satisfy it.

        Raises:
            ConnectivityLost: when no swarm of the run stayed connected.
        """
        ok = tr.always_connected
        lost = int((~ok).sum())
        note = ""
        if lost:
            try:
                tr.require_connected()
            except ConnectivityLost as exc:
                note = str(exc).split(";")[0]
        self.rows.append(Row(study, f"precondition ({label})", "swarms that lost connectivity",
                             float(lost), "<=", 0.0, "—", lost == 0, note))
        if not ok.any():
            tr.require_connected()
        return tr if ok.all() else tr.subset(ok)

    def add(self, study, theorem, quantity, measured, relation, bound, tag, note=""):
        measured = np.atleast_1d(np.asarray(measured, float))
        bound = np.broadcast_to(np.asarray(bound, float), measured.shape)
        ops = {"<=": np.less_equal, "<": np.less, ">": np.greater, ">=": np.greater_equal}
        if relation in ops:
            ok = ops[relation](measured, bound)
            # worst case: the largest measured/bound ratio (or smallest for > relations)
            score = measured - bound if relation in ("<=", "<") else bound - measured
            w = int(np.argmax(score))
        elif relation.startswith("≈"):
            tol = float(relation[1:])
            ok = np.abs(measured - bound) <= tol
            w = int(np.argmax(np.abs(measured - bound)))
        else:
            raise ValueError(f"unknown relation {relation!r}")
        self.rows.append(Row(study, theorem, quantity, float(measured[w]), relation,
                             float(bound[w]), tag, bool(np.all(ok)), note))


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def _final_graph(tr: Trajectory):
    return bounds.GraphQuantities(tr.adjacency[-1])


def _bound_series(tr: Trajectory, interaction: Interaction) -> np.ndarray:
    """Thm 3.3.2 / 3.3.4 bound on G(t) per step (``inf`` where disconnected)."""
    lam = np.where(tr.lambda2 > 0, tr.lambda2, np.nan)
    val = interaction.beta * tr.delta_max * math.sqrt(tr.n) / (interaction.a * lam)
    return np.where(np.isfinite(val), val, np.inf)


def _local_run(ctx: _Ctx, rng, study: str, label: str, interaction: Interaction, radius: float,
               n: int, half: float, dt: float, steps: int) -> Trajectory:
    """Local aggregation of ``ctx.b`` swarms of ``n`` from a connected start in
    ``[-half, half]^2``, reported and kept to the swarms that stayed connected."""
    pos0 = connected_start(rng, ctx.b, n, half, radius)
    tr = simulate(partial(laws.local_aggregation, interaction=interaction, radius=radius), pos0,
                  dt, steps, interaction=interaction, radius=radius)
    return ctx.connected(tr, study, label)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_obstacles(ax, obstacles: ObstacleSet | None) -> None:
    if obstacles is None:
        return
    from matplotlib.patches import Circle as Disc

    for c, r in zip(np.reshape(obstacles.disc_centers, (-1, 2)),
                    np.ravel(obstacles.disc_radii), strict=True):
        ax.add_patch(Disc(c, r, color="0.4", zorder=0))


def _dress(ax, title, xlabel="t [s]", ylabel=None, legend=None, log=False, equal=False,
           **title_kw):
    """Title (``title_kw``: its font), axis labels, a legend of font size ``legend`` (None:
    none), a log y-axis, equal aspect."""
    if log:
        ax.set_yscale("log")
    if equal:
        ax.set_aspect("equal")
    if xlabel:
        ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    if legend:
        ax.legend(fontsize=legend)
    ax.set_title(title, **title_kw)


def _save(fig, ctx: _Ctx, name: str) -> None:
    fig.tight_layout()
    fig.savefig(ctx.out / name, dpi=110)
    _plt().close(fig)


def _snapshot(ax, pos, adj, title):
    i, j = np.nonzero(np.triu(adj, 1))
    for a, b in zip(i, j, strict=True):
        ax.plot(pos[[a, b], 0], pos[[a, b], 1], color="0.8", lw=0.6, zorder=1)
    ax.scatter(pos[:, 0], pos[:, 1], s=14, zorder=2)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")


# ---------------------------------------------------------------------------------------------
# 6.4 local aggregation
# ---------------------------------------------------------------------------------------------
def study_local(ctx: _Ctx) -> None:
    """S1, sparse graph, S2, Gazi-Passino (Thms 3.2.2/3.2.3), finite time (theory §3.3.3)."""
    plt = _plt()
    st = "6.4 local aggregation"
    rng = ctx.rng("local")
    b = ctx.b
    # -- S1: (E) a=1, b=20, c=0.2, r=3, U([-1,1]^2), dt=1e-3 -----------------------------
    ie = Interaction("exponential", a=1.0, b=20.0, c=0.2)
    r1 = 3.0
    s1 = _local_run(ctx, rng, st, "S1", ie, r1, 10, 1.0, 1e-3, int(ctx.horizon(30.0, 6.0) / 1e-3))
    ctx.add(st, "Lemma 3.2.1 (P1)", "barycenter drift |x̄(T)-x̄(0)|", s1.barycenter_drift, "<",
            1e-9, "[T]")
    q = _final_graph(s1)
    bnd = bounds.local_bound_linear(ie.beta, ie.a, q.delta_max, 10, q.lambda2)
    ctx.add(st, "Thm 3.3.4 / Eq. (3.3.22), S1", "||e(T)||", s1.e_norm[-1], "<=", bnd, "[T]",
            f"final residual max||u|| = {s1.residual.max():.2e}")
    # -- sparse: thesis plot set a=0.5, b=2, c=1, n=12, r=1.6 ------------------------------
    ip = Interaction("exponential", a=0.5, b=2.0, c=1.0)
    r2 = 1.6
    sp = _local_run(ctx, rng, st, "sparse G", ip, r2, 12, 1.5, 2e-3,
                    int(ctx.horizon(40.0, 10.0) / 2e-3))
    q = _final_graph(sp)
    bnd = bounds.local_bound_linear(ip.beta, ip.a, q.delta_max, 12, q.lambda2)
    ctx.add(st, "Thm 3.3.4 / Eq. (3.3.22), sparse G", "||e(T)||", sp.e_norm[-1], "<=", bnd, "[T]",
            f"final |E| = {int(q.num_edges.min())}..{int(q.num_edges.max())} of 66")
    # fixed topology: V non-increasing (Thm 3.3.1)
    adj0 = sp.adjacency[0]
    fx = simulate(partial(laws.local_aggregation, interaction=ip, radius=r2, adjacency=adj0),
                  sp.pos[0], 2e-3, int(ctx.horizon(10.0, 2.0) / 2e-3), interaction=ip,
                  adjacency=adj0)
    ctx.add(st, "Thm 3.3.1 (fixed topology)", "max_k V[k+1]-V[k]", np.diff(fx.V, axis=0).max(0),
            "<=", 1e-12, "[T]")
    # -- S2: (U) a=1, b=0.5, r=3, U([-1.5,1.5]^2), dt=2e-4 ------------------------------------
    iu = Interaction("inverse_square", a=1.0, b=0.5)
    s2 = _local_run(ctx, rng, st, "S2", iu, r1, 10, 1.5, 2e-4, int(ctx.horizon(10.0, 1.0) / 2e-4))
    q = _final_graph(s2)
    bnd = bounds.unbounded_local_bound(iu.b, iu.a, q.num_edges, q.lambda2)
    ctx.add(st, "Thm 3.3.5 / Eq. (3.3.35), S2", "||e(T)||", s2.e_norm[-1], "<=", bnd * (1 + 1e-3),
            "[T]+[R]", "α=a, β=b restored (theory §10.1)")
    if np.all(q.num_edges == 45):
        ctx.add(st, "Remark 3.3.2 corrected, S2", "||e(T)|| (complete G: tight)", s2.e_norm[-1],
                "≈1e-3", bounds.complete_graph_unbounded_bound(iu.b, iu.a, 10), "[R]",
                f"printed sqrt(n/2) = {bounds.printed_remark_3_3_2(10):.4f}")
    # -- Gazi-Passino (3.2.1): Thm 3.2.2 and 3.2.3 ------------------------------------------
    pos0 = rng.uniform(-10, 10, (b, 10, 2))
    gp = simulate(partial(laws.gazi_passino, interaction=ie), pos0, 1e-3, 3000, interaction=ie)
    eps = bounds.gazi_passino_radius(ie.beta, ie.a)
    tbar = bounds.gazi_passino_entry_time(pos0, ie.beta, ie.a)
    entry = gp.entry_step(eps, gp.radius_max) * gp.dt
    ctx.add(st, "Thm 3.2.2, Eq. (3.2.3)", "entry time into ε=β/a [s]", entry, "<=", tbar, "[T]")
    ctx.add(st, "Thm 3.2.2 (sharper, [L])", "max_i ||e_i(T)||", gp.radius_max[-1], "<=",
            bounds.gazi_passino_radius(ie.beta, ie.a, 10), "[L]")
    pos0 = rng.uniform(-1.5, 1.5, (b, 10, 2))
    gu = simulate(partial(laws.gazi_passino, interaction=iu), pos0, 2e-4,
                  int(ctx.horizon(4.0, 1.0) / 2e-4), interaction=iu)
    ctx.add(st, "Thm 3.2.3", "e_rms(T)", gu.e_rms[-1], "<=", bounds.unbounded_rms_bound(1.0, 0.5),
            "[T]")
    ctx.add(st, "Thm 3.2.3 sharper (equality)", "e_rms(T)", gu.e_rms[-1], "≈1e-3",
            bounds.unbounded_rms_bound(1.0, 0.5, 10), "[R]")
    # -- finite time (theory §3.3.3), θ = 0.5 ----------------------------------------------------
    theta = 0.5
    ft = {}
    for label, inter, r, half, dt, steps in [
            ("complete G (r=30)", ie, 30.0, 10.0, 1e-3, 1000),
            ("local G (r=6, β=0.086)", Interaction("exponential", a=1.0, b=2.0, c=0.01), 6.0,
             5.0, 2e-3, 2500)]:
        tr = _local_run(ctx, rng, st, label, inter, r, 10, half, dt, steps)
        lam = inter.a * tr.lambda2.min(axis=0)
        rho = bounds.finite_time_radius(inter.beta, tr.delta_max.max(axis=0), 10, lam)
        tstar = bounds.finite_time_entry(tr.e_norm[0], rho, lam, theta)
        entry = tr.entry_step((1 + theta) * rho) * dt
        ctx.add(st, f"§3.3.3 finite time, {label}", "entry time into (1+θ)ρ [s]", entry, "<=",
                tstar, "[R]", f"||e(0)|| = {tr.e_norm[0].min():.3g}.., (1+θ)ρ = "
                f"{((1 + theta) * np.atleast_1d(rho)).max():.3g}")
        ft[label] = (tr, (1 + theta) * np.atleast_1d(rho), np.atleast_1d(tstar))
    # -- figures --------------------------------------------------------------------------
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4))
    for ax, k in zip(axes, np.linspace(0, sp.steps, 4).astype(int), strict=True):
        _snapshot(ax, sp.pos[k, 0], sp.adjacency[k, 0], f"t = {k * sp.dt:.1f} s")
    fig.suptitle("Local aggregation, n=12, r=1.6, a=0.5, b=2, c=1 (cf. Fig. 6.13)")
    _save(fig, ctx, "fig_6_13_local_aggregation.png")
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for tr, inter, lab in [(s1, ie, "S1"), (sp, ip, "sparse")]:
        axes[0].plot(tr.t, tr.e_norm[:, 0], label=f"||e|| {lab}")
        axes[0].plot(tr.t, _bound_series(tr, inter)[:, 0], "--", label=f"Thm 3.3.4 bound {lab}")
        axes[2].plot(tr.t, tr.lambda2[:, 0], label=f"λ2 {lab}")
    _dress(axes[0], "cohesion vs Thm 3.3.2/3.3.4 bound on G(t)", legend=7, log=True)
    lam = np.where(s2.lambda2 > 0, s2.lambda2, np.nan)
    axes[1].plot(s2.t, s2.e_norm[:, 0], label="||e|| S2 (b/ρ²)")
    axes[1].plot(s2.t, np.sqrt(iu.b * s2.num_edges[:, 0] / (iu.a * lam[:, 0])), "--",
                 label="sqrt(b|E|/(aλ2))")
    _dress(axes[1], "Thm 3.3.3/3.3.5 (unbounded repulsion)", legend=7)
    _dress(axes[2], "algebraic connectivity", legend=7)
    _save(fig, ctx, "fig_local_radius_vs_bound.png")
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, (label, (tr, rad, tstar)) in zip(axes[:2], ft.items(), strict=True):
        ax.plot(tr.t, tr.e_norm[:, 0], label="||e(t)||")
        ax.axhline(rad[0], color="k", ls="--", label="(1+θ)ρ")
        ax.axvline(tstar[0], color="r", ls=":", label="t*")
        _dress(ax, f"§3.3.3 finite time: {label}", legend=7, fontsize=9)
    axes[2].plot(gp.t, gp.radius_max[:, 0], label="max_i ||e_i||")
    axes[2].axhline(eps, color="k", ls="--", label="ε = β/a")
    axes[2].axvline(np.atleast_1d(tbar)[0], color="r", ls=":", label="t̄ (3.2.3)")
    _dress(axes[2], "Thm 3.2.2 (Gazi-Passino)", legend=7, log=True, fontsize=9)
    _save(fig, ctx, "fig_local_finite_time.png")


# ---------------------------------------------------------------------------------------------
# 6.5 USV path following
# ---------------------------------------------------------------------------------------------
def study_usv(ctx: _Ctx) -> None:
    """S5 (circle, R = 60 m) and a straight-line run past a disc obstacle (Figs 6.14-6.16)."""
    plt = _plt()
    st = "6.5 USV path following"
    rng = ctx.rng("usv")
    b = ctx.b
    iu = Interaction("exponential", a=0.01, b=0.2, c=25.0)
    r = 50.0
    gains = GuidanceGains(speed=1.0, k1=1.0, k2=1.0, k_phi=0.1, psi_a=math.pi / 4)
    dt = 0.05
    steps = int(ctx.horizon(600.0, 200.0) / dt)
    pos0 = connected_start(rng, b, 5, 10.0, r, center=np.array([100.0, 0.0]))
    circ = Circle(radius=60.0)
    pf = simulate_path_following(pos0, iu, r, circ, gains, dt, steps, psi0=np.zeros(b))
    pf = ctx.connected(pf, st, "S5")
    for key, tol, sym in [("y1", 0.05, "|y_1(T)| [m]"), ("s1", 0.05, "|s_1(T)| [m]"),
                          ("psi_tilde", 1e-2, "|ψ̃(T)| [rad]")]:
        ctx.add(st, "§3.4 path following (S5)", sym, np.abs(pf.extras[key][-1]), "<", tol, "[L]")
    u_g = gains.speed * np.stack([np.cos(pf.extras["psi_hat"][:-1]),
                                  np.sin(pf.extras["psi_hat"][:-1])], axis=-1)
    drift = np.abs(np.diff(pf.barycenter, axis=0) / dt - u_g).max(axis=(0, 2))
    ctx.add(st, "§3.4.2: dx̄/dt = u_g", "max_k |Δx̄/dt - u_g|", drift, "<", 1e-9, "[T]")
    q = _final_graph(pf)
    ctx.add(st, "Thm 3.3.4 (cohesion, u_g cancels)", "||e(T)||", pf.e_norm[-1], "<=",
            bounds.local_bound_linear(iu.beta, iu.a, q.delta_max, 5, q.lambda2), "[T]")
    # with an obstacle on a straight path
    # 2 m off the path: a disc centred on it can trap a robot in a local minimum (theory §10.6;
    # seen with 1 of 4 swarms), which this run would then report as a lost connectivity
    obst = ObstacleSet(disc_centers=[[150.0, 2.0]], disc_radii=[5.0])
    pos0 = connected_start(rng, b, 5, 10.0, r, center=np.array([0.0, -40.0]))
    po = simulate_path_following(pos0, iu, r, StraightLine(), gains, dt,
                                 int(ctx.horizon(600.0, 350.0) / dt),
                                 psi0=np.full(b, math.pi / 2), obstacles=obst,
                                 obstacle_range=15.0, obstacle_gain=20.0)
    po = ctx.connected(po, st, "S5 + obstacle")
    ctx.add(st, "§4.1.4 obstacle (virtual robot, smooth)", "min_k clearance [m]", po.clearance.min(0),
            ">", 0.0, "[R]", "b_o = 20, r_o = 15 m, disc R = 5 m, 2 m off the path [U]")
    ctx.add(st, "§3.4 after the obstacle", "|y_1(T)| [m]", np.abs(po.extras["y1"][-1]), "<", 0.05,
            "[L]")
    # figures
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    th = np.linspace(0, 2 * math.pi, 400)
    axes[0].plot(60 * np.cos(th), 60 * np.sin(th), "k--", lw=0.8, label="path")
    for i in range(5):
        axes[0].plot(pf.pos[:, 0, i, 0], pf.pos[:, 0, i, 1], lw=0.7)
    axes[0].plot(pf.barycenter[:, 0, 0], pf.barycenter[:, 0, 1], "k", lw=1.2, label="x̄")
    _dress(axes[0], "USV swarm on a circle (cf. Fig. 6.14)", xlabel=None, legend=8, equal=True)
    k = np.linspace(0, steps, 5).astype(int)
    for kk in k:
        _snapshot(axes[1], pf.pos[kk, 0], pf.adjacency[kk, 0], "")
    axes[1].plot(60 * np.cos(th), 60 * np.sin(th), "k--", lw=0.8)
    axes[1].set_title("snapshots")
    _save(fig, ctx, "fig_6_14_usv_path_following.png")
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    axes[0].plot(pf.t[:-1], pf.speed[:, 0, :], lw=0.7)
    axes[0].axhline(gains.speed, color="k", ls="--", lw=0.8, label="|u_g|")
    _dress(axes[0], "speed profiles (cf. Fig. 6.15)", ylabel="||ẋ_i|| [m/s]", legend=8)
    for key, lab in [("s1", "s_1 [m]"), ("y1", "y_1 [m]"), ("psi_tilde", "ψ̃ [rad]")]:
        axes[1].plot(pf.t, pf.extras[key][:, 0], label=lab)
    _dress(axes[1], "path-following errors", legend=8)
    _save(fig, ctx, "fig_6_15_usv_speeds_errors.png")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    axes[0].axhline(0.0, color="k", ls="--", lw=0.8)
    for i in range(5):
        axes[0].plot(po.pos[:, 0, i, 0], po.pos[:, 0, i, 1], lw=0.7)
    _draw_obstacles(axes[0], obst)
    _dress(axes[0], "path following past an obstacle (cf. Fig. 6.16)", xlabel=None, equal=True)
    axes[1].plot(po.t, po.clearance[:, 0])
    _dress(axes[1], "clearance", ylabel="min_i dist(x_i, O) [m]")
    _save(fig, ctx, "fig_6_16_usv_obstacle.png")


# ---------------------------------------------------------------------------------------------
# 6.6 saturated aggregation with obstacles
# ---------------------------------------------------------------------------------------------
def study_saturated(ctx: _Ctx) -> None:
    """S3 (Thms 4.1.1/4.1.2, theory §4.1.3) and S4 (disc obstacle, smooth and hard cut-off; Fig. 6.17)."""
    plt = _plt()
    st = "6.6 saturated + obstacles"
    rng = ctx.rng("saturated")
    b = ctx.b
    ie = Interaction("exponential", a=1.0, b=20.0, c=0.2)
    r, k, dt = 1.5, 0.5, 5e-3
    steps = int(ctx.horizon(60.0, 15.0) / dt)
    pos0 = connected_start(rng, b, 10, 1.5, r)
    s3 = simulate(partial(laws.saturated_aggregation, interaction=ie, radius=r, k=k), pos0, dt,
                  steps, interaction=ie, radius=r)
    s3 = ctx.connected(s3, st, "S3")
    ctx.add(st, "§4.1.1: P1 lost under saturation", "barycenter drift", s3.barycenter_drift, ">",
            1e-3, "[T]")
    ctx.add(st, "Eq. (4.1.1): ||ẋ_i|| < k", "max_{i,k} ||ẋ_i||", s3.speed_max.max(0), "<", k, "[T]")
    q = _final_graph(s3)
    eq_bnd = bounds.local_bound_linear(ie.beta, ie.a, q.delta_max, 10, q.lambda2)
    u = interaction_forces(ie, s3.pos[-1], pairwise_distances(s3.pos[-1]), s3.adjacency[-1])
    mu = bounds.symmetric_part_mu(bounds.attraction_laplacian(ie, s3.pos[-1], s3.adjacency[-1],
                                                              u, k))
    printed = bounds.saturated_printed_bound(ie.beta, 10, mu)
    ctx.add(st, "Thm 4.1.2, §5.2 equilibrium form (asserted)", "||e(T)||", s3.e_norm[-1], "<=",
            eq_bnd, "[R]", f"printed β(n-1)/λ2(L_ha) = {np.atleast_1d(printed).min():.3g}")
    ctx.add(st, "Thm 4.1.2 as printed (report)", "||e(T)||", s3.e_norm[-1], "<=",
            np.maximum(printed, eq_bnd), "[T]", "asserted: max(printed, equilibrium)")
    adj0 = s3.adjacency[0]
    fx = simulate(partial(laws.saturated_aggregation, interaction=ie, radius=r, k=k,
                          adjacency=adj0), pos0, dt, int(ctx.horizon(20.0, 4.0) / dt),
                  interaction=ie, adjacency=adj0)
    ctx.add(st, "Thm 4.1.1 (fixed topology)", "max_k V[k+1]-V[k]", np.diff(fx.V, axis=0).max(0),
            "<=", 1e-12, "[T]")
    # theory §4.1.3 finite time with a small β (complete graph) so the bound is not vacuous
    ism = Interaction("exponential", a=1.0, b=2.0, c=0.001)
    pos0 = rng.uniform(-2.0, 2.0, (b, 10, 2))
    ftr = simulate(partial(laws.saturated_aggregation, interaction=ism, radius=30.0, k=1.0), pos0,
                   2e-3, 3000, interaction=ism, radius=30.0)
    ftr = ctx.connected(ftr, st, "§4.1.3 run")
    uu = interaction_forces(ism, ftr.pos, pairwise_distances(ftr.pos), ftr.adjacency)
    mu_t = bounds.symmetric_part_mu(bounds.attraction_laplacian(ism, ftr.pos, ftr.adjacency, uu,
                                                                1.0))
    lam = mu_t.min(axis=0)
    rho = bounds.saturated_finite_time_radius(ism.beta, 10, 1.0, lam, ftr.delta_max.max(0))
    tstar = bounds.finite_time_entry(ftr.e_norm[0], rho, lam, 0.5)
    ctx.add(st, "§4.1.3 finite time (μ(t) surrogate)", "entry time into (1+θ)ρ [s]",
            ftr.entry_step(1.5 * np.asarray(rho)) * ftr.dt, "<=", tstar, "[R]",
            f"λ_min = min_t μ(t) = {np.atleast_1d(lam).min():.3g}")
    # S4: disc obstacle, single virtual robot
    obst = ObstacleSet(disc_centers=[[0.0, 0.0]], disc_radii=[0.5])
    pos0 = connected_start(rng, b, 10, 1.5, r, obstacles=obst, min_clearance=0.1)
    runs = {}
    for cutoff in ("smooth", "hard"):
        law = partial(laws.virtual_robot, interaction=ie, radius=r, k=k, obstacles=obst,
                      obstacle_range=0.6, obstacle_gain=5.0, cutoff=cutoff)
        tr = simulate(law, pos0, dt, steps, interaction=ie, radius=r, obstacles=obst,
                      obstacle_potential=(5.0, 0.6, cutoff))
        runs[cutoff] = tr
        ctx.add(st, f"§4.1.4/§4.2 obstacle, {cutoff} cut-off", "min_k clearance", tr.clearance.min(0),
                ">", 0.0, "[R]")
        ctx.add(st, f"§4.2 saturation, {cutoff} cut-off", "max_{i,k} ||ẋ_i||", tr.speed_max.max(0),
                "<", k, "[R]")
    sm = runs["smooth"]
    sm = ctx.connected(sm, st, "S4 smooth")
    q = _final_graph(sm)
    uo = laws.obstacle_inputs(sm.pos[-1], obst, 0.6, 5.0, "smooth")
    beta_o = np.sqrt(np.einsum("...k,...k->...", uo, uo)).max(-1)
    ctx.add(st, "§4.2 equilibrium bound (smooth)", "||e(T)||", sm.e_norm[-1], "<=",
            bounds.virtual_robot_equilibrium_bound(ie.beta, beta_o, ie.a, q.delta_max, 10,
                                                   q.lambda2), "[R]",
            f"residual {sm.residual.max():.1e}; hard cut-off residual "
            f"{runs['hard'].residual.max():.2g}"
            + (" (chatters on r_o, theory §4.1.4)" if runs["hard"].residual.max() > 1e-3 else ""))
    far = ObstacleSet(disc_centers=[[100.0, 100.0]], disc_radii=[0.5])
    base = simulate(partial(laws.virtual_robot, interaction=ie, radius=r, k=k), pos0, dt, 400)
    far_tr = simulate(partial(laws.virtual_robot, interaction=ie, radius=r, k=k, obstacles=far,
                              obstacle_range=0.6, obstacle_gain=5.0), pos0, dt, 400)
    ctx.add(st, "§10.6: obstacle beyond r_o has no effect", "max |x_far - x_free|",
            np.abs(far_tr.pos - base.pos).max(axis=(0, 2, 3)), "<=", 0.0, "[R]", "bit-for-bit")
    # figures
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, cutoff in zip(axes, ("smooth", "hard"), strict=True):
        tr = runs[cutoff]
        for i in range(10):
            ax.plot(tr.pos[:, 0, i, 0], tr.pos[:, 0, i, 1], lw=0.6)
        ax.scatter(tr.pos[-1, 0, :, 0], tr.pos[-1, 0, :, 1], s=12, c="k", zorder=3)
        _draw_obstacles(ax, obst)
        _dress(ax, f"saturated law + virtual robot, {cutoff} cut-off (cf. Fig. 6.17)",
               xlabel=None, equal=True, fontsize=9)
    _save(fig, ctx, "fig_6_17_saturated_obstacles.png")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(s3.t[:-1], s3.speed_max[:, 0], label="S3 max_i ||ẋ_i||")
    ax.plot(sm.t[:-1], sm.speed_max[:, 0], label="S4 smooth")
    ax.plot(runs["hard"].t[:-1], runs["hard"].speed_max[:, 0], label="S4 hard", alpha=0.6)
    ax.axhline(k, color="k", ls="--", label="k")
    _dress(ax, "speeds under saturation", legend=8)
    _save(fig, ctx, "fig_saturated_speeds.png")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for cutoff, tr in runs.items():
        ax.plot(tr.t, tr.clearance[:, 0], label=cutoff)
    ax.axhline(0.0, color="k", lw=0.8)
    _dress(ax, "obstacle clearance", ylabel="min_i dist(x_i, O)", legend=8)
    _save(fig, ctx, "fig_saturated_clearance.png")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(s3.t, s3.e_norm[:, 0], label="||e|| S3")
    ax.plot(s3.t, _bound_series(s3, ie)[:, 0], "--", label="Thm 3.3.2 bound on G(t)")
    ax.plot(sm.t, sm.e_norm[:, 0], label="||e|| S4 smooth")
    _dress(ax, "saturated law: cohesion vs the equilibrium bound", legend=8, log=True)
    _save(fig, ctx, "fig_saturated_radius_vs_bound.png")


# ---------------------------------------------------------------------------------------------
# table and entry point
# ---------------------------------------------------------------------------------------------
def table(rows: list[Row]) -> str:
    """The Markdown metrics table."""
    lines = ["| study | theorem | quantity | measured | relation | bound | tag | holds | note |",
             "|---|---|---|---|---|---|---|---|---|"]
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|")

    for r in rows:
        lines.append(f"| {cell(r.study)} | {cell(r.theorem)} | {cell(r.quantity)} | "
                     f"{r.measured:.6g} | {r.relation} | {r.bound:.6g} | {r.tag} | "
                     f"{'yes' if r.holds else 'NO'} | {cell(r.note)} |")
    return "\n".join(lines)


def run(args: Args) -> list[Row]:
    """Run every study; write the figures, ``thesis_table.md`` and ``thesis_metrics.json``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = ("local", "usv", "saturated")
    children = np.random.SeedSequence(args.seed).spawn(len(names))
    ctx = _Ctx(args, out, rngs={n: np.random.default_rng(c) for n, c in zip(names, children, strict=True)})
    t0 = time.perf_counter()
    study_local(ctx)
    study_usv(ctx)
    study_saturated(ctx)
    elapsed = time.perf_counter() - t0
    cmd = "python -m train.reproduce_thesis --out " + str(args.out) + (
        " --quick" if args.quick else "") + f" --seed {args.seed}"
    md = ["# Thesis Chapter 6 reproduction: theorems against measurements", "",
          f"Command: `{cmd}` ({elapsed:.0f} s; {ctx.b} swarm(s) per run; worst swarm shown).", "",
          table(ctx.rows), ""]
    (out / "thesis_table.md").write_text("\n".join(md), encoding="utf-8")
    payload = {"args": asdict(args), "elapsed_s": elapsed, "rows": [asdict(r) for r in ctx.rows]}
    (out / "thesis_metrics.json").write_text(json.dumps(payload, indent=2), encoding="utf-8")
    return ctx.rows


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns 1 if a bound failed."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=Args.out)
    parser.add_argument("--seed", type=int, default=Args.seed)
    parser.add_argument("--swarms", type=int, default=Args.swarms)
    parser.add_argument("--quick", action="store_true")
    ns = parser.parse_args(argv)
    if ns.swarms < 1:
        parser.error(f"--swarms must be >= 1, got {ns.swarms}")
    rows = run(Args(out=ns.out, seed=ns.seed, swarms=ns.swarms, quick=ns.quick))
    print(table(rows))
    failed = [r for r in rows if not r.holds]
    if failed:
        print(f"{len(failed)} bound(s) failed")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
