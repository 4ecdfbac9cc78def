"""Reproduce the consensus experiments of thesis §6.7 (docs/theory.md §8 row S6).

Figures (PNG, written to ``--out``):

* ``fig_6_18_left_eigenvector_n6.png``, ``fig_6_21_left_eigenvector_n20.png``: estimates
  ``z_ii[k]`` against the true ``gamma_i`` (dashed), and ``max_i ||z_i[k] - gamma||``.
* ``fig_6_19_consensus_n6.png``, ``fig_6_20_consensus_n20.png``: consensus with the plain
  Laplacian, the corrected algorithm (theory §5.3) and the balanced ("weighted") Laplacian,
  with the running estimate and with the exact ``gamma``; the last panel plots
  ``max_i |x_i[k] - mean(x0)|``.
* ``fig_6_22_strong_connectivity.png``: supports ``|sigma_i[k]|`` and flags ``flag_i[k]``
  per round on a strongly connected graph and on the same graph with robot 0 unheard.

The graphs are the S6 family (directed ring plus chords with probability 0.15, weights
``U(0.1, 1)``, ``epsilon = 0.9 / d_max``, ``x0 ~ U(0, 10)``). The thesis' own graphs,
weights and initial values are unknown [U], so the figures reproduce the experiments, not
the exact curves. A Markdown table (printed and saved as ``consensus_table.md``) gives, for
each size and method, the rounds after which ``max_i |x_i - mean(x0)| <= 1e-6`` holds for
good, and the final errors against the mean and against ``gamma^T x0``.

Usage::

    python -m train.reproduce_consensus --out runs/consensus [--seed 0] [--rounds 2000]
    python -m train.reproduce_consensus --quick        # n = 6, 20 and fewer rounds
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines import consensus
from swarm_marl.core import comm


@dataclass
class Args:
    """Command-line configuration."""

    out: str = "runs/consensus"
    """Output folder for the PNGs and the Markdown table."""
    seed: int = 0
    """Root seed; each swarm size gets its own child of ``SeedSequence(seed)``."""
    rounds: int = 2000
    """Number of rounds K (theory §8 row S6)."""
    sizes: tuple[int, ...] = (6, 20, 100)
    """Swarm sizes of the table."""
    chord_prob: float = 0.15
    """Chord probability of the ring-plus-chords graphs."""
    tol: float = 1e-6
    """Agreement tolerance of the "rounds to tol" column."""
    quick: bool = False
    """Small run for tests: sizes (6, 20) and at most 800 rounds."""
    methods: dict[str, dict[str, Any]] = field(default_factory=lambda: dict(METHODS))


METHODS: dict[str, dict[str, Any]] = {
    "plain": {"method": "plain"},
    "corrected": {"method": "corrected"},
    "balancing (running gamma_hat)": {"method": "balancing"},
    "balancing (exact gamma)": {"method": "balancing", "exact_gamma": True},
}
"""Table rows: label -> DigraphConsensus options."""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse ``argv`` (``None``: ``sys.argv``) into :class:`Args`."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=Args.out, help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=int, default=Args.seed)
    p.add_argument("--rounds", type=int, default=Args.rounds)
    p.add_argument("--sizes", type=int, nargs="+", default=list(Args.sizes))
    p.add_argument("--quick", action="store_true", help="n = 6, 20 and <= 800 rounds")
    ns = p.parse_args(argv)
    args = Args(out=ns.out, seed=ns.seed, rounds=ns.rounds, sizes=tuple(ns.sizes),
                quick=ns.quick)
    if args.quick:
        args.sizes = tuple(n for n in args.sizes if n <= 20) or (6, 20)
        args.rounds = min(args.rounds, 800)
    if args.rounds < 1 or min(args.sizes) < 2:
        p.error("--rounds must be >= 1 and every size >= 2")
    return args


# --------------------------------------------------------------------------- experiments


@dataclass
class Swarm:
    """One S6 instance and the per-round histories of every method."""

    n: int
    A: np.ndarray
    x0: np.ndarray
    gamma: np.ndarray
    z_diag: np.ndarray = field(init=False)  # (K + 1, n) own components z_ii[k]
    z_err: np.ndarray = field(init=False)  # (K + 1,) max_i ||z_i[k] - gamma||_inf
    x: dict[str, np.ndarray] = field(default_factory=dict)  # label -> (K + 1, n)


def make_swarm(n: int, rng: np.random.Generator, chord_prob: float) -> Swarm:
    """S6 graph, initial values ``U(0, 10)`` and the reference ``gamma`` (eig of ``L^T``)."""
    A = comm.ring_with_chords(n, rng, chord_prob=chord_prob)
    return Swarm(n, A, rng.uniform(0.0, 10.0, size=n), comm.left_perron_vector(A))


def run_methods(swarm: Swarm, rounds: int, methods: dict[str, dict[str, Any]]) -> Swarm:
    """Step one :class:`baselines.consensus.DigraphConsensus` per method; record histories."""
    for label, opts in methods.items():
        gamma = swarm.gamma if opts.get("exact_gamma") else None
        est = consensus.DigraphConsensus(method=opts["method"], gamma=gamma).init(swarm.x0)
        xs, zd, ze = [est.x.copy()], [est.gamma_hat], [np.abs(est.z - swarm.gamma).max()]
        for _ in range(rounds):
            est.step(swarm.A)
            xs.append(est.x.copy())
            zd.append(est.gamma_hat)
            ze.append(np.abs(est.z - swarm.gamma).max())
        swarm.x[label] = np.stack(xs)
        swarm.z_diag, swarm.z_err = np.stack(zd), np.array(ze)
    return swarm


def rounds_to_tolerance(err: np.ndarray, tol: float) -> int | None:
    """First round after which ``err <= tol`` holds until the end (None if never)."""
    above = np.flatnonzero(err > tol)
    if above.size == 0:
        return 0
    return None if above[-1] == err.size - 1 else int(above[-1] + 1)


def table_rows(swarms: list[Swarm], tol: float) -> list[dict[str, Any]]:
    """One row per (size, method)."""
    rows = []
    for s in swarms:
        for label, x in s.x.items():
            err = np.abs(x - s.x0.mean()).max(axis=1)
            rows.append({
                "n": s.n,
                "method": label,
                "rounds_to_tol": rounds_to_tolerance(err, tol),
                "final_error_mean": float(err[-1]),
                "final_error_gamma": float(np.abs(x[-1] - s.gamma @ s.x0).max()),
            })
    return rows


def markdown_table(rows: list[dict[str, Any]], tol: float, rounds: int) -> str:
    """Rows as a Markdown table."""
    lines = [
        f"| n | method | rounds to {tol:g} | final max_i abs(x_i - mean) | "
        "final max_i abs(x_i - gamma^T x0) |",
        "|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        k = f"> {rounds}" if r["rounds_to_tol"] is None else str(r["rounds_to_tol"])
        lines.append(f"| {r['n']} | {r['method']} | {k} | {r['final_error_mean']:.2e} | "
                     f"{r['final_error_gamma']:.2e} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_left_eigenvector(swarm: Swarm, path: Path) -> None:
    """Figs. 6.18 / 6.21: ``z_ii[k]`` vs the true ``gamma_i``, and the estimation error."""
    plt = _pyplot()
    converged = np.flatnonzero(swarm.z_err > 1e-12)
    horizon = int(min(swarm.z_err.size - 1, 1.2 * (converged[-1] + 1 if converged.size else 10)))
    k = np.arange(horizon + 1)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    colors = plt.cm.viridis(np.linspace(0, 1, swarm.n))
    for i in range(swarm.n):
        ax0.plot(k, swarm.z_diag[: horizon + 1, i], color=colors[i], lw=1)
        ax0.axhline(swarm.gamma[i], color=colors[i], ls="--", lw=0.7)
    ax0.set(xlabel="round k", ylabel="z_ii[k]", yscale="log",
            title=f"left-eigenvector estimates, n = {swarm.n} (dashed: gamma_i)")
    ax1.semilogy(np.arange(swarm.z_err.size), np.maximum(swarm.z_err, 1e-17))
    ax1.set(xlabel="round k", ylabel="max_i ||z_i[k] - gamma||_inf", title="estimation error")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_consensus(swarm: Swarm, path: Path, tol: float) -> None:
    """Figs. 6.19 / 6.20: trajectories per method and the error against the average."""
    plt = _pyplot()
    mean, gx = swarm.x0.mean(), swarm.gamma @ swarm.x0
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    horizon = min(next(iter(swarm.x.values())).shape[0] - 1, 300)
    for ax, (label, x) in zip(axes.flat, swarm.x.items(), strict=False):
        ax.plot(np.arange(horizon + 1), x[: horizon + 1], lw=0.8)
        ax.axhline(mean, color="k", ls="--", lw=1, label="mean(x0)")
        ax.axhline(gx, color="r", ls=":", lw=1, label="gamma^T x0")
        ax.set(title=label, xlabel="round k", ylabel="x_i[k]")
        ax.legend(loc="lower right", fontsize=8)
    err_ax = axes.flat[-1]
    for label, x in swarm.x.items():
        err_ax.semilogy(np.maximum(np.abs(x - mean).max(axis=1), 1e-17), label=label)
    err_ax.axhline(tol, color="gray", ls=":", lw=1)
    err_ax.set(title="max_i |x_i[k] - mean(x0)|", xlabel="round k")
    err_ax.legend(fontsize=8)
    axes.flat[-2].set_visible(len(swarm.x) >= 5)
    fig.suptitle(f"average consensus over a digraph, n = {swarm.n}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_verification(A: np.ndarray, path: Path) -> dict[str, np.ndarray]:
    """Fig. 6.22: supports and flags per round, SC graph vs. "nobody hears robot 0"."""
    plt = _pyplot()
    B = A.copy()
    B[:, 0] = 0.0
    n = A.shape[0]
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    verdicts = {}
    for col, (name, G) in enumerate([("strongly connected", A), ("nobody hears robot 0", B)]):
        hist = consensus.strong_connectivity_history(G)
        verdicts[name] = hist.verdict
        k = np.arange(hist.sigma.shape[0])
        ax = axes[0, col]
        ax.step(k, hist.sigma.sum(axis=-1), where="post", lw=1)
        for mark in (n - 1, 2 * (n - 1)):
            ax.axvline(mark, color="gray", ls=":", lw=1)
        ax.set(title=f"{name}: support size |sigma_i[k]|", xlabel="round k", ylabel="robots")
        ax = axes[1, col]
        ax.imshow(hist.flag.T, aspect="auto", cmap="Reds", vmin=0, vmax=1,
                  interpolation="nearest", origin="lower")
        verdict = "SC" if hist.verdict.all() else "NOT SC"
        ax.set(title=f"flags (red); verdict at k = {2 * (n - 1)}: {verdict}",
               xlabel="round k", ylabel="robot i")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return verdicts


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Run every experiment, write the figures and the table; return the table rows."""
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # seeding: one child SeedSequence (and Generator) per swarm size
    children = np.random.SeedSequence(args.seed).spawn(len(args.sizes))
    swarms = [
        run_methods(make_swarm(n, np.random.default_rng(ss), args.chord_prob), args.rounds,
                    args.methods)
        for n, ss in zip(args.sizes, children, strict=True)
    ]

    by_n = {s.n: s for s in swarms}
    for n, fig_est, fig_cons in [(6, "6_18", "6_19"), (20, "6_21", "6_20")]:
        if n in by_n:
            plot_left_eigenvector(by_n[n], out / f"fig_{fig_est}_left_eigenvector_n{n}.png")
            plot_consensus(by_n[n], out / f"fig_{fig_cons}_consensus_n{n}.png", args.tol)
    plot_verification(swarms[0].A, out / "fig_6_22_strong_connectivity.png")

    rows = table_rows(swarms, args.tol)
    table = markdown_table(rows, args.tol, args.rounds)
    header = (f"Consensus over S6 digraphs (seed {args.seed}, K = {args.rounds} rounds, "
              f"epsilon = 0.9/d_max)\n\n")
    (out / "consensus_table.md").write_text(header + table + "\n")
    print(header + table)
    return rows


if __name__ == "__main__":
    main()
