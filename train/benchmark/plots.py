"""The figures of the benchmark card (:mod:`train.benchmark`), each written atomically as a PNG
by :mod:`train.benchmark.card`.

* :func:`curves`: sample efficiency on one task: mean evaluation return against frames, one
  line per algorithm × model (mean over training seeds, band: 95 % CI), the analytic laws and
  ``random`` as horizontal reference lines.
* :func:`aggregate`: the normalised score across tasks (0 = random, 1 = the best analytic law
  of each task) with its bootstrap 95 % interval, one bar per algorithm × model.
* :func:`trajectories`: every policy's trajectories from the same seeded start of one task.
* :func:`scale`: evaluation return against the number of robots n (policies trained at one n).

The evaluation protocol's two figures (``performance_profiles.png``,
``probability_of_improvement.png``) are :mod:`train.benchmark.protocol`'s, drawn with the
helpers here.

matplotlib is imported inside each function (:func:`swarm_marl.render.require_matplotlib`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from swarm_marl.render.frame import draw_trajectories
from train.common_io import atomic_write
from train.evaluate import REFERENCE_POLICIES

__all__ = ["curves", "aggregate", "trajectories", "scale", "ci95", "new_figure", "save_png"]


def ci95(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Half-width of the Student-t 95 % interval of the mean along ``axis`` (0 for one sample)."""
    from scipy import stats

    v = np.asarray(values, float)
    k = v.shape[axis]
    if k < 2:
        return np.zeros(np.delete(v.shape, axis))
    return stats.t.ppf(0.975, k - 1) * v.std(axis=axis, ddof=1) / np.sqrt(k)


def new_figure(size):
    """A matplotlib ``Figure`` of ``size`` inches, off any GUI backend."""
    from swarm_marl.render import require_matplotlib

    require_matplotlib()
    from matplotlib.figure import Figure

    return Figure(figsize=size)


def save_png(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` as a PNG, atomically; returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))


def _colors(labels: Sequence[str]) -> dict[str, tuple]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(labels) <= 10 else "tab20"]
    return {lab: cmap(i % cmap.N) for i, lab in enumerate(labels)}


def curves(path: Path, scenario: str, runs: dict[str, list[tuple[np.ndarray, np.ndarray]]],
           references: dict[str, float]) -> Path:
    """Sample-efficiency curves of one task.

    Args:
        path: the PNG to write.
        scenario: task name (title).
        runs: ``{label: [(frames, mean_return) per training seed]}``; seeds with the same frames
            are averaged pointwise, otherwise each is interpolated onto the first seed's frames.
        references: ``{policy: mean return}`` of the analytic laws and ``random`` (lines).
    """
    fig = new_figure((6.4, 3.8))
    ax = fig.add_subplot(1, 1, 1)
    colors = _colors(list(runs))
    for label, seeds in runs.items():
        seeds = [(np.asarray(x, float), np.asarray(y, float)) for x, y in seeds if len(x)]
        if not seeds:
            continue
        x0 = seeds[0][0]
        ys = np.stack([y if len(x) == len(x0) and np.allclose(x, x0) else np.interp(x0, x, y)
                       for x, y in seeds])
        mean, half = ys.mean(0), ci95(ys)
        ax.plot(x0, mean, marker="o", ms=2.5, lw=1.2, color=colors[label], label=label)
        if len(seeds) > 1:
            ax.fill_between(x0, mean - half, mean + half, color=colors[label], alpha=0.15, lw=0)
    styles = ["--", ":", "-.", (0, (5, 1)), (0, (3, 1, 1, 1))]
    for i, (name, value) in enumerate(references.items()):
        reference = name in REFERENCE_POLICIES  # not laws: uniform actions, standing still
        ax.axhline(value, color="0.6" if reference else "0.2", lw=0.9,
                   ls=styles[i % len(styles)], label=name if reference else f"{name} (analytic)")
    ax.set_xlabel("frames (swarm-steps of training)")
    ax.set_ylabel("evaluation return per robot")
    ax.set_title(f"{scenario}: sample efficiency", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, ncol=2, loc="best")
    return save_png(fig, path)


def aggregate(path: Path, scores: dict[str, dict]) -> Path:
    """Bars of the aggregate normalised score with their intervals.

    Args:
        path: the PNG to write.
        scores: ``{label: {"mean": m, "low": lo, "high": hi}}``.
    """
    labels = list(scores)
    fig = new_figure((6.0, 0.45 * len(labels) + 1.2))
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(len(labels))
    mean = np.array([scores[k]["mean"] for k in labels])
    lo = np.array([scores[k]["low"] for k in labels])
    hi = np.array([scores[k]["high"] for k in labels])
    colors = _colors(labels)
    ax.barh(y, mean, color=[colors[k] for k in labels], alpha=0.8)
    ax.errorbar(mean, y, xerr=[mean - lo, hi - mean], fmt="none", ecolor="k", capsize=3, lw=1)
    ax.axvline(0.0, color="0.6", lw=0.9, ls=":", label="random")
    ax.axvline(1.0, color="0.2", lw=0.9, ls="--", label="best analytic law")
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("normalised return (0: random, 1: best analytic law), mean over tasks")
    ax.set_title("aggregate score (bootstrap 95 % interval over training seeds; zero: over "
                 "episodes)", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7, loc="lower right")
    return save_png(fig, path)


def trajectories(path: Path, scenario: str, state, trajs: dict[str, np.ndarray]) -> Path:
    """One panel per policy: its robots' paths from the same start.

    Args:
        path: the PNG to write.
        scenario: the scenario object of an env reset with the common seed (for its overlay:
            obstacles, goal, path).
        state: that env's :class:`~swarm_marl.scenarios.SwarmState` (batch of one).
        trajs: ``{label: positions (T + 1, n, d)}``.
    """
    k = len(trajs)
    cols = min(k, 5)
    rows = -(-k // cols)
    fig = new_figure((3.0 * cols, 3.1 * rows))
    for i, (label, t) in enumerate(trajs.items()):
        ax = fig.add_subplot(rows, cols, i + 1)
        draw_trajectories(ax, t, scenario, state, title=label, fontsize=8)
    return save_png(fig, path)


def scale(path: Path, scenario: str, series: dict[str, dict[int, tuple[float, float]]],
          trained_n: int) -> Path:
    """Evaluation return against n (log axis), one line per policy.

    Args:
        path: the PNG to write.
        scenario: task name (title).
        series: ``{label: {n: (mean return, ci95)}}``; an n a policy cannot act at is absent.
        trained_n: the n the learned policies were trained at (a vertical line).
    """
    fig = new_figure((6.0, 3.8))
    ax = fig.add_subplot(1, 1, 1)
    colors = _colors(list(series))
    for label, pts in series.items():
        if not pts:
            continue
        ns = sorted(pts)
        m = np.array([pts[n][0] for n in ns])
        h = np.array([pts[n][1] for n in ns])
        learned = "/" in label
        ax.errorbar(ns, m, yerr=h, marker="o" if learned else "s", ms=3, lw=1.1, capsize=2,
                    ls="-" if learned else "--", color=colors[label], label=label)
    ax.axvline(trained_n, color="0.7", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_xlabel(f"robots n (learned policies trained at n = {trained_n})")
    ax.set_ylabel("evaluation return per robot")
    ax.set_title(f"{scenario}: scale generalization", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, ncol=2, loc="best")
    return save_png(fig, path)
