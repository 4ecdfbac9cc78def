"""The card's evaluation protocol (issue 22): interquartile mean, stratified-bootstrap intervals,
performance profiles and probability of improvement, over score matrices.

The standard is Agarwal et al. 2021, "Deep Reinforcement Learning at the Edge of the Statistical
Precipice" (the rliable library), as adopted for cooperative MARL by Gorsane et al. 2022,
"Towards a Standardised Performance Evaluation Protocol for Cooperative MARL".

A score matrix is ``(runs, tasks)``: one row per training seed, one column per scenario, each
entry a normalised score (0 = ``random``, 1 = the task's best analytic law). A score dict maps a
cell (algorithm × model) to its matrix; its matrices share the tasks, in the same order, and may
differ in their number of runs. The kernels (:func:`iqm`, :func:`mean_score`,
:func:`probability_of_improvement`) broadcast over leading batch axes, ``(..., runs, tasks)``,
which is how :func:`stratified_bootstrap_ci` evaluates all its resamples in a few calls.

A cell of the card is not always a matrix: a task may have lost a seed (a partial card) or be
missing (an evaluation-only cell of one task). :func:`aggregate_tasks`, :func:`profile_tasks`
and :func:`improvement_tasks` take one cell as ``{task: runs}``, each task's scores a 1-D array
of its own length, and resample each task's runs on their own (the stratified bootstrap, each
task one stratum). Their IQM and profiles pool every run × task score (each run counts once, so
a task with more runs weighs more), their mean is the mean over tasks of the per-task means
(each task counts once); on a full matrix both are :func:`iqm` and :func:`mean_score` of it. The
probability of improvement of two cells averages over the tasks they share.

Why numpy and not rliable underneath (tried with pandas 3.1.2, numpy 2.4.6, scipy 1.17.1,
Python 3.11): rliable 1.2.0, the latest, requires ``arch>=5.3.1,<8``. ``arch`` 7.0.0-7.2.0 raise
``TypeError: deprecate_kwarg() missing 1 required positional argument: 'new_arg_name'`` at
import (pandas 3 changed that private decorator); the 5.6.0 and 6.3.0 wheels are built against
numpy 1 (``ValueError: numpy.dtype size changed``). ``arch`` 8.0.0 and 9.0.0 import, outside
rliable's pin (``pip check`` fails), but rliable's bootstrap then raises ``TypeError``: it passes
``random_state``, which arch 8 removed. The definitions here are rliable's
(``metrics.aggregate_iqm``, ``metrics.probability_of_improvement``,
``library.run_score_deviation``, the percentile intervals of its ``StratifiedBootstrap`` and
``StratifiedIndependentBootstrap``); ``tests/test_protocol.py`` checks them against known answers
and, where rliable imports, against rliable itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

__all__ = ["iqm", "mean_score", "stratified_bootstrap_ci", "aggregate", "performance_profile",
           "probability_of_improvement", "pairwise_improvement", "aggregate_tasks",
           "profile_tasks", "improvement_tasks", "tail_improvement",
           "plot_performance_profiles", "plot_probability_of_improvement"]

Seed = int | np.random.Generator | None
# resamples are drawn in chunks of about this many scores, to bound memory at any reps
_CHUNK = 1 << 20


def _scores(scores, name: str, batched: bool = False) -> np.ndarray:
    """``scores`` as a float array of at least (runs, tasks), or a ValueError naming ``name``."""
    a = np.asarray(scores, dtype=float)
    if a.ndim == 1 and batched:
        a = a[:, None]  # one task's runs
    if a.ndim < 2 or (a.ndim > 2 and not batched):
        raise ValueError(f"{name} must be a (runs, tasks) matrix, got shape {a.shape}")
    if a.shape[-2] == 0 or a.shape[-1] == 0:
        raise ValueError(f"{name} is empty (shape {a.shape}): it needs a run and a task")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} holds non-finite scores (NaN or inf)")
    return a


def _score_dict(score_dict: Mapping[str, np.ndarray], name: str = "score_dict") -> dict:
    if not score_dict:
        raise ValueError(f"{name} is empty: no cell to evaluate")
    out = {cell: _scores(s, f"{name}[{cell!r}]") for cell, s in score_dict.items()}
    tasks = {cell: s.shape[1] for cell, s in out.items()}
    if len(set(tasks.values())) > 1:
        raise ValueError(f"{name}: every cell needs the same tasks, got task counts {tasks}")
    return out


def _value(x: np.ndarray) -> float | np.ndarray:
    return float(x) if np.ndim(x) == 0 else x


def iqm(scores: np.ndarray) -> float | np.ndarray:
    """Interquartile mean of all the runs × tasks scores: the mean of the middle half, after
    ``floor(n / 4)`` scores are cut from each end (``scipy.stats.trim_mean(scores, 0.25,
    axis=None)``; rliable's ``aggregate_iqm``).

    Args:
        scores: ``(..., runs, tasks)``; a 1-D array is one task's runs.

    Returns:
        A float for one matrix, else an array of the leading shape.
    """
    a = _scores(scores, "scores", batched=True)
    flat = np.sort(a.reshape(*a.shape[:-2], -1), axis=-1)
    n = flat.shape[-1]
    cut = n // 4
    return _value(flat[..., cut:n - cut].mean(-1))


def mean_score(scores: np.ndarray) -> float | np.ndarray:
    """Mean of all the runs × tasks scores (the mean over tasks of the per-task means).

    Args:
        scores: ``(..., runs, tasks)``; a 1-D array is one task's runs.
    """
    return _value(_scores(scores, "scores", batched=True).mean(axis=(-2, -1)))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float | np.ndarray:
    """P(X > Y): on each task the Mann-Whitney U statistic of X's runs against Y's, divided by
    the number of pairs (a tie counts 1/2), averaged over tasks (Agarwal et al. 2021).

    Args:
        x: scores ``(..., runs_x, tasks)`` of cell X; a 1-D array is one task's runs.
        y: scores ``(..., runs_y, tasks)`` of cell Y, the same tasks.

    Returns:
        A float in [0, 1] for one pair of matrices (0.5 when X and Y have the same scores), else
        an array of the broadcast leading shape.
    """
    x, y = _scores(x, "x", batched=True), _scores(y, "y", batched=True)
    if x.shape[-1] != y.shape[-1]:
        raise ValueError(f"x has {x.shape[-1]} tasks and y has {y.shape[-1]}: they must match")
    xi, yj = x[..., :, None, :], y[..., None, :, :]
    u = (xi > yj).mean(axis=(-3, -2)) + 0.5 * (xi == yj).mean(axis=(-3, -2))
    return _value(u.mean(-1))


def stratified_bootstrap_ci(scores: np.ndarray | tuple[np.ndarray, ...],
                            statistic: Callable[..., np.ndarray], reps: int = 2000,
                            seed: Seed = None, confidence: float = 0.95):
    """Percentile interval of ``statistic`` under the stratified bootstrap: every resample draws
    each task's runs with replacement from that task's runs only (and each array of a tuple
    independently), so a resample keeps every task and its number of runs.

    Args:
        scores: a ``(runs, tasks)`` matrix, or a tuple of them with the same tasks (their runs
            may differ), handed to ``statistic`` in that order.
        statistic: maps resamples batched on a leading axis, ``(b, runs, tasks)`` each, to one
            value or one row of values per resample, ``(b,)`` or ``(b, k)``; every kernel of
            this module does (:func:`iqm`, :func:`probability_of_improvement`, ...).
        reps: number of resamples.
        seed: an int or a Generator for a reproducible interval; None draws fresh entropy.
        confidence: coverage of the interval, in (0, 1).

    Returns:
        ``(low, high)``: floats for a one-value statistic, arrays ``(k,)`` otherwise.
    """
    multi = isinstance(scores, tuple)
    if multi and not scores:
        raise ValueError("scores is an empty tuple: it needs at least one score matrix")
    mats = [_scores(s, f"scores[{i}]" if multi else "scores")
            for i, s in enumerate(scores if multi else (scores,))]
    if len({m.shape[1] for m in mats}) > 1:
        raise ValueError(f"scores: the matrices must have the same tasks, got shapes "
                         f"{[m.shape for m in mats]}")
    if isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be a positive int, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    rng = np.random.default_rng(seed)
    chunk = max(1, _CHUNK // sum(m.size for m in mats))
    stats, done = [], 0
    while done < reps:
        b = min(chunk, reps - done)
        samples = [m[rng.integers(0, m.shape[0], (b, *m.shape)), np.arange(m.shape[1])]
                   for m in mats]
        s = np.asarray(statistic(*samples), dtype=float)
        if s.ndim not in (1, 2) or s.shape[0] != b:
            raise ValueError(f"statistic must return (b,) or (b, k) for {b} batched resamples, "
                             f"got shape {s.shape}: make it broadcast over a leading axis")
        stats.append(s)
        done += b
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(np.concatenate(stats), [alpha, 1.0 - alpha], axis=0)
    return _value(low), _value(high)


def _iqm_and_mean(x: np.ndarray) -> np.ndarray:
    return np.stack([iqm(x), mean_score(x)], axis=-1)


def _summary(m: np.ndarray, reps: int, rng: np.random.Generator, confidence: float) -> dict:
    (lo, mean_lo), (hi, mean_hi) = stratified_bootstrap_ci(m, _iqm_and_mean, reps, rng,
                                                           confidence)
    return {"iqm": iqm(m), "low": float(lo), "high": float(hi), "mean": mean_score(m),
            "mean_low": float(mean_lo), "mean_high": float(mean_hi), "runs": m.shape[0]}


def aggregate(score_dict: Mapping[str, np.ndarray], tasks: Sequence[str] | None = None,
              reps: int = 2000, seed: Seed = None, confidence: float = 0.95) -> dict[str, dict]:
    """IQM and mean of every cell with their stratified-bootstrap intervals, over all tasks and
    on each task (there: over the task's runs alone).

    Args:
        score_dict: ``{cell: (runs, tasks) scores}``.
        tasks: the task names, in column order (default ``"0"``, ``"1"``, ...).
        reps: bootstrap resamples per interval.
        seed: an int or Generator (one stream for every interval, cell by cell); None: fresh.
        confidence: coverage of the intervals.

    Returns:
        ``{cell: {"iqm", "low", "high", "mean", "mean_low", "mean_high", "runs", "tasks",
        "per_task": {task: {"iqm", "low", "high", "mean", "mean_low", "mean_high", "runs"}}}}``;
        ``low``/``high`` bound the IQM, ``mean_low``/``mean_high`` the mean.
    """
    mats = _score_dict(score_dict)
    n_tasks = next(iter(mats.values())).shape[1]
    names = [str(t) for t in range(n_tasks)] if tasks is None else [str(t) for t in tasks]
    if len(names) != n_tasks:
        raise ValueError(f"tasks has {len(names)} names, the scores have {n_tasks} tasks")
    rng = np.random.default_rng(seed)
    out = {}
    for cell, m in mats.items():
        rec = _summary(m, reps, rng, confidence)
        rec["tasks"] = n_tasks
        rec["per_task"] = {t: _summary(m[:, [j]], reps, rng, confidence)
                           for j, t in enumerate(names)}
        out[cell] = rec
    return out


def performance_profile(score_dict: Mapping[str, np.ndarray], taus: Sequence[float],
                        reps: int = 2000, seed: Seed = None, confidence: float = 0.95
                        ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Run-score performance profiles: the fraction of all runs × tasks scores above each
    threshold tau (rliable's ``run_score_deviation``), with stratified-bootstrap bands.

    Args:
        score_dict: ``{cell: (runs, tasks) scores}``.
        taus: the thresholds, a 1-D sequence of finite values.
        reps: bootstrap resamples; seed: an int or Generator (None: fresh); confidence: coverage.

    Returns:
        ``{cell: (fractions (len(taus),), interval (2, len(taus)))}``, the interval's rows the
        lower and upper bounds.
    """
    mats = _score_dict(score_dict)
    t = np.asarray(taus, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.isfinite(t).all():
        raise ValueError(f"taus must be a non-empty 1-D sequence of finite values, got {taus!r}")

    def profile(x: np.ndarray) -> np.ndarray:
        return (x[..., None] > t).mean(axis=(-3, -2))

    rng = np.random.default_rng(seed)
    return {cell: (profile(m), np.vstack(stratified_bootstrap_ci(m, profile, reps, rng,
                                                                 confidence)))
            for cell, m in mats.items()}


def pairwise_improvement(score_dict: Mapping[str, np.ndarray],
                         pairs: Sequence[tuple[str, str]] | None = None, reps: int = 2000,
                         seed: Seed = None, confidence: float = 0.95
                         ) -> dict[tuple[str, str], dict[str, float]]:
    """:func:`probability_of_improvement` between cells, with stratified-bootstrap intervals
    (each cell's runs resampled independently within each task).

    Args:
        score_dict: ``{cell: (runs, tasks) scores}``.
        pairs: ``(x, y)`` cell pairs (default: every pair, each once, in the dict's order).
        reps: bootstrap resamples; seed: an int or Generator (None: fresh); confidence: coverage.

    Returns:
        ``{(x, y): {"p": P(X > Y), "low", "high"}}``.
    """
    mats = _score_dict(score_dict)
    cells = list(mats)
    if pairs is None:
        pairs = [(a, b) for i, a in enumerate(cells) for b in cells[i + 1:]]
    unknown = sorted({c for pair in pairs for c in pair} - set(cells))
    if unknown:
        raise ValueError(f"pairs name cells not in score_dict: {unknown}")
    rng = np.random.default_rng(seed)
    out = {}
    for a, b in pairs:
        lo, hi = stratified_bootstrap_ci((mats[a], mats[b]), probability_of_improvement, reps,
                                         rng, confidence)
        out[(a, b)] = {"p": probability_of_improvement(mats[a], mats[b]), "low": lo, "high": hi}
    return out


def _columns(per_task: Mapping[str, Sequence[float]], name: str) -> list[np.ndarray]:
    """One cell's ``{task: runs}`` as ``(runs_t, 1)`` arrays, or a ValueError naming ``name``."""
    if not per_task:
        raise ValueError(f"{name} is empty: it needs at least one task")
    return [_scores(np.asarray(v, dtype=float), f"{name}[{t!r}]", batched=True)
            for t, v in per_task.items()]


def _pooled_iqm_and_mean(*cols: np.ndarray) -> np.ndarray:
    return np.stack([iqm(np.concatenate(cols, axis=-2)),
                     np.mean([c.mean(axis=(-2, -1)) for c in cols], axis=0)], axis=-1)


def aggregate_tasks(per_task: Mapping[str, Sequence[float]], reps: int = 2000,
                    seed: Seed = None, confidence: float = 0.95) -> dict:
    """IQM and mean of one cell over its tasks, whose numbers of runs may differ, with their
    stratified-bootstrap intervals; on each task too.

    Args:
        per_task: ``{task: 1-D scores of that task's runs}``.
        reps: bootstrap resamples per interval.
        seed: an int or Generator (one stream for every interval); None: fresh.
        confidence: coverage of the intervals.

    Returns:
        ``{"iqm", "low", "high", "mean", "mean_low", "mean_high", "runs": {task: runs},
        "tasks", "per_task": {task: {"iqm", "low", "high", "mean", "mean_low", "mean_high",
        "runs"}}}``; the IQM pools every run × task score, the mean is over tasks of the
        per-task means (on a full ``(runs, tasks)`` matrix: :func:`aggregate`'s values).
    """
    cols = _columns(per_task, "per_task")
    rng = np.random.default_rng(seed)
    (lo, mean_lo), (hi, mean_hi) = stratified_bootstrap_ci(tuple(cols), _pooled_iqm_and_mean,
                                                           reps, rng, confidence)
    point = _pooled_iqm_and_mean(*cols)
    return {"iqm": float(point[0]), "low": float(lo), "high": float(hi),
            "mean": float(point[1]), "mean_low": float(mean_lo), "mean_high": float(mean_hi),
            "runs": {str(t): c.shape[0] for t, c in zip(per_task, cols)}, "tasks": len(cols),
            "per_task": {str(t): _summary(c, reps, rng, confidence)
                         for t, c in zip(per_task, cols)}}


def profile_tasks(per_task: Mapping[str, Sequence[float]], taus: Sequence[float],
                  reps: int = 2000, seed: Seed = None, confidence: float = 0.95
                  ) -> tuple[np.ndarray, np.ndarray]:
    """One cell's run-score performance profile over its tasks (runs may differ per task): the
    fraction of its pooled run × task scores above each tau, with a stratified-bootstrap band
    (on a full matrix: :func:`performance_profile`'s).

    Returns:
        ``(fractions (len(taus),), interval (2, len(taus)))``.
    """
    cols = _columns(per_task, "per_task")
    t = np.asarray(taus, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.isfinite(t).all():
        raise ValueError(f"taus must be a non-empty 1-D sequence of finite values, got {taus!r}")

    def profile(*c: np.ndarray) -> np.ndarray:
        return (np.concatenate(c, axis=-2)[..., None] > t).mean(axis=(-3, -2))

    band = stratified_bootstrap_ci(tuple(cols), profile, reps, seed, confidence)
    return profile(*cols), np.vstack(band)


def improvement_tasks(x: Mapping[str, Sequence[float]], y: Mapping[str, Sequence[float]],
                      reps: int = 2000, seed: Seed = None, confidence: float = 0.95) -> dict:
    """P(X > Y) of two cells given as ``{task: runs}``, over the tasks both have (each task's
    Mann-Whitney share, averaged), with a stratified-bootstrap interval (each cell's runs
    resampled within each task).

    Returns:
        ``{"p", "low", "high", "tasks": [the shared tasks]}``.
    """
    tasks = [t for t in x if t in y]
    if not tasks:
        raise ValueError(f"x and y share no task (x: {list(x)}, y: {list(y)})")
    cols = _columns({t: x[t] for t in tasks}, "x") + _columns({t: y[t] for t in tasks}, "y")
    k = len(tasks)

    def p(*c: np.ndarray) -> np.ndarray:
        return np.mean([probability_of_improvement(c[i], c[k + i]) for i in range(k)], axis=0)

    lo, hi = stratified_bootstrap_ci(tuple(cols), p, reps, seed, confidence)
    return {"p": float(p(*cols)), "low": float(lo), "high": float(hi),
            "tasks": [str(t) for t in tasks]}


def tail_improvement(frames: Sequence[float], returns: Sequence[float | None],
                     tail: float = 0.2) -> float:
    """How much a training curve still rises over its last ``tail`` of training: the
    least-squares line through the curve's points with frames in ``[(1 - tail) F, F]`` (F the
    last frame; the curve linearly interpolated at ``(1 - tail) F`` is the window's first
    point), its value at F minus its value at ``(1 - tail) F``. A linear curve gives its slope
    times ``tail F``; a flat one 0; noise in the window averages out instead of deciding.

    Args:
        frames: the curve's training frames, increasing.
        returns: its returns; None or NaN (no episode ended there) are left out.
        tail: the share of training at the end, in (0, 1).

    Returns:
        The rise in return units (negative: the curve falls), NaN when fewer than two finite
        points remain.
    """
    if not 0.0 < tail < 1.0:
        raise ValueError(f"tail must lie in (0, 1), got {tail!r}")
    x = np.asarray(frames, dtype=float)
    y = np.asarray([np.nan if v is None else v for v in returns], dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"frames and returns must be 1-D of one length, got {x.shape}, {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 2 or x[-1] <= x[0]:
        return float("nan")
    start = (1.0 - tail) * x[-1]
    later = x > start
    wx = np.concatenate([[start], x[later]])
    wy = np.concatenate([[np.interp(start, x, y)], y[later]])
    if len(wx) < 2:
        return float("nan")
    dx = wx - wx.mean()
    if not dx @ dx > 0:
        return float("nan")
    slope = dx @ (wy - wy.mean()) / (dx @ dx)  # least squares; exactly 0 on a flat window
    return float(slope * (x[-1] - start))


def plot_performance_profiles(path: str | Path, profiles: Mapping[str, tuple],
                              taus: Sequence[float]) -> Path:
    """Write the performance profiles (the card's ``plots/performance_profiles.png``).

    Args:
        path: the PNG to write (atomically).
        profiles: :func:`performance_profile`'s output; taus: its thresholds.
    """
    from train.benchmark.plots import _colors, new_figure, save_png

    t = np.asarray(taus, dtype=float)
    fig = new_figure((6.0, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    colors = _colors(list(profiles))
    for cell, (fraction, band) in profiles.items():
        ax.plot(t, fraction, lw=1.4, color=colors[cell], label=cell)
        ax.fill_between(t, band[0], band[1], color=colors[cell], alpha=0.15, lw=0)
    ax.axvline(0.0, color="0.6", lw=0.9, ls=":")
    ax.axvline(1.0, color="0.2", lw=0.9, ls="--")
    ax.set_xlabel(r"normalised score $\tau$ (0: random, 1: best analytic law)")
    ax.set_ylabel(r"fraction of runs with score $> \tau$")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("performance profiles (band: stratified bootstrap 95 % interval)", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, ncol=2, loc="best")
    return save_png(fig, Path(path))


def plot_probability_of_improvement(path: str | Path,
                                    improvements: Mapping[tuple[str, str], Mapping]) -> Path:
    """Write P(X > Y) with its interval for each pair (``plots/probability_of_improvement.png``).

    Args:
        path: the PNG to write (atomically).
        improvements: :func:`pairwise_improvement`'s output.
    """
    from train.benchmark.plots import new_figure, save_png

    pairs = list(improvements)
    fig = new_figure((6.0, 0.35 * len(pairs) + 1.2))
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(len(pairs))[::-1]
    p = np.array([improvements[k]["p"] for k in pairs])
    lo = np.array([improvements[k]["low"] for k in pairs])
    hi = np.array([improvements[k]["high"] for k in pairs])
    ax.errorbar(p, y, xerr=[p - lo, hi - p], fmt="o", ms=4, color="C0", ecolor="C0", capsize=3)
    ax.axvline(0.5, color="0.5", lw=0.9, ls="--")
    ax.set_yticks(y, [f"P({a} > {b})" for a, b in pairs], fontsize=7)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("probability of improvement (stratified bootstrap 95 % interval)")
    ax.tick_params(labelsize=7)
    return save_png(fig, Path(path))
