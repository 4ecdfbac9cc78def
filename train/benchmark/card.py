"""Writing the card from the finished runs: ``card.md`` and ``card.json`` (:func:`_write_card`:
the budget, the update-budget parity with SB3 PPO (:func:`parity`), the tables at the training
n, the aggregate score, the evaluation protocol, the scale tables, the summary), the per-seed
means behind the learned rows, the stratified-bootstrap
aggregate, the package versions. The figures are :mod:`train.benchmark.plots`'; the protocol's
statistics (IQM, intervals, profiles, probability of improvement, the plateau figure) are
:mod:`train.benchmark.protocol`'s.

The cells are the configured ``algorithm/model`` labels (:func:`config.cell_labels`: the MLP-only
algorithms once, the ``+nocomm`` labels where the ablation runs) followed by any other label the
results carry (e.g. cells another trainer wrote into ``runs/``, or evaluation-only cells), in the
order they first appear: a new kind of cell shows in every table without a change here.

The no-communication ablation's rows (``<cell>+nocomm``, :func:`evaluation.nocomm_results`:
every learned rendezvous run's weights again, its sent messages zeroed) are rows of the tables
of the task they were evaluated on (the per-task tables at the training n, the headline, the
summary, the protocol's per-task table, the scale table) but not of the aggregates over tasks
(the aggregate score, the protocol's rows over tasks, its profiles and probabilities of
improvement): they exist on one task, and the paired comparison with their own cell is
:func:`evaluation.comm_effect`'s, under "Learned communication". They train nothing, so the
budget table has no row of theirs (their evaluation time is their runs')."""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import warnings
import zlib
from pathlib import Path
from typing import Any

import numpy as np

import swarm_marl
from train.common import atomic_write_json
from train.common_io import atomic_write_text
from train.evaluate import PolicySpec, markdown_table, summarize

from . import protocol
from .config import (
    BOOTSTRAP,
    COLUMNS,
    EVAL_SEED0,
    JAX_ALGORITHMS,
    NOCOMM,
    REFERENCES,
    SCALE_COLUMNS,
    SCENARIO_PARAMS,
    Args,
    _cpus,
    _list,
    _scale_ns,
    _seeds,
    _train_kwargs,
    cell_labels,
    env_name,
    has_jax_cells,
    jax_frames,
)
from .evaluation import _rollout, comm_effect, comm_effect_lines, nocomm_results


def _seed_mean(label: str, seed: int, rows: list[dict], n: int | None = None) -> dict:
    """One row per training seed: each metric's mean over the episodes that report it."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in ("policy", "seed") and k not in keys]
    rec: dict[str, Any] = {"policy": label, "seed": seed}
    if n is not None:
        rec["n"] = n
    for k in keys:
        vals = [r[k] for r in rows if k in r]
        rec[k] = float(np.mean(vals))
    return rec


def _columns(summary: list[dict], wanted: list[str]) -> list[str]:
    return [c for c in wanted if any(c in rec for rec in summary)]


def _aggregate(per_task: dict[str, dict[str, list[float]]], labels: list[str]) -> dict[str, dict]:
    """Mean over tasks of the mean over seeds, with a stratified bootstrap 95 % interval (each
    label's own stream, :func:`_rng`)."""
    out = {}
    for label in labels:
        tasks = [np.asarray(per_task[t][label]) for t in per_task if per_task[t].get(label)]
        if not tasks:
            continue
        rng = _rng(label, "aggregate")
        mean = float(np.mean([t.mean() for t in tasks]))
        boots = np.mean([t[rng.integers(0, len(t), (BOOTSTRAP, len(t)))].mean(1) for t in tasks],
                        axis=0)
        lo, hi = np.percentile(boots, [2.5, 97.5])
        out[label] = {"mean": mean, "low": float(lo), "high": float(hi), "tasks": len(tasks)}
    return out


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


#: a law "solves" a task when it succeeds in at least this share of the evaluation episodes
SOLVED = 0.9
#: the plateau figure: the share of training at its end, and the rise of the mean return over
#: it (a fraction of the best law's gap over random) from which a cell is flagged as still
#: learning (issue 22, item 2)
PLATEAU_TAIL = 0.2
PLATEAU_FLAG = 0.05


def rank_key(rec: dict) -> tuple[float, float, float]:
    """The card's order of policies on a task: success rate first (higher), then the episode
    cost (lower), then the return (higher); a card without success or cost (written before
    they existed) ranks by return alone."""
    return (-rec.get("success", 0.0), rec.get("cost", 0.0), -rec["return"])


def safe_score(score: float, cost: float | None, law: dict) -> float:
    """A run's normalised return on a task, capped at the law's 1 when the run pays cost while
    the law solves the task at zero cost: a policy that breaks the safety constraint is never
    presented as beating a law that keeps it."""
    if cost is not None and cost > 0 and law.get("success", 0.0) >= SOLVED and \
            law.get("cost", 1.0) == 0.0:
        return min(score, 1.0)
    return score


#: issue 22's fairness bar: BenchMARL's PPO cells at equal frames reach at least this share of
#: SB3 PPO's mean normalised score (the continuity row), on the tasks of :data:`PARITY_TASKS`
PARITY_BAR = 0.9
PARITY_REFERENCE = "sb3_ppo/mlp"
PARITY_CELLS = ("mappo/mlp", "ippo/mlp")
PARITY_TASKS = ("aggregation", "path_following")


def parity(per_task: dict[str, dict[str, list[float]]],
           cells: tuple[str, ...] = PARITY_CELLS, reference: str = PARITY_REFERENCE
           ) -> dict[str, dict[str, dict]]:
    """Per task and cell of ``cells`` trained there beside ``reference``: the cell's and the
    reference's mean normalised score over their seeds, their ratio and its bootstrap 95 %
    interval (each cell's seeds resampled apart, :data:`BOOTSTRAP` times, in the stream of the
    task and the cell, :func:`_rng`), and whether the ratio
    reaches :data:`PARITY_BAR`. The ratio is None (and the bar unmet) where the reference's mean
    is not above ``random``'s 0: a share of nothing is not a comparison."""
    out: dict[str, dict[str, dict]] = {}
    for task, scores in per_task.items():
        ref = np.asarray(scores.get(reference, []), float)
        if not len(ref):
            continue
        for cell in cells:
            own = np.asarray(scores.get(cell, []), float)
            if not len(own):
                continue
            rec = {"mean": float(own.mean()), "reference_mean": float(ref.mean()),
                   "seeds": len(own), "reference_seeds": len(ref), "ratio": None,
                   "low": None, "high": None, "meets_bar": False}
            if ref.mean() > 0:
                rng = _rng(task, cell, "parity")
                a = own[rng.integers(0, len(own), (BOOTSTRAP, len(own)))].mean(1)
                b = ref[rng.integers(0, len(ref), (BOOTSTRAP, len(ref)))].mean(1)
                ok = b > 0
                lo, hi = np.percentile(a[ok] / b[ok], [2.5, 97.5])
                rec.update(ratio=float(own.mean() / ref.mean()), low=float(lo), high=float(hi))
                rec["meets_bar"] = rec["ratio"] >= PARITY_BAR
            out.setdefault(task, {})[cell] = rec
    return out


def _parity_lines(result: dict[str, dict[str, dict]], budget: dict[str, dict]) -> list[str]:
    """Markdown lines of :func:`parity`'s table (none when no task has both kinds of cell)."""
    if not result:
        return []

    def steps(label: str) -> str:
        ub = (budget.get(label) or {}).get("update_budget")
        return _fmt(ub["grad_steps_per_frame"]) if ub else "–"

    lines = ["## Update budget parity with SB3 PPO", "",
             f"Issue 22's fairness check: at equal frames, BenchMARL's PPO cells against "
             f"`{PARITY_REFERENCE}` (the continuity row), by their mean normalised score over "
             f"training seeds (0: random, 1: the best law; cost-capped as in the aggregate). The "
             f"bar is a ratio of at least {PARITY_BAR} on {', '.join(PARITY_TASKS)}; [low, high] "
             "is a bootstrap 95 % interval of the ratio (each cell's seeds resampled apart). "
             "Gradient steps per frame: the budget table's.", "",
             "| task | cell | score | seeds | grad steps per frame | SB3 score | SB3 seeds | "
             "SB3 grad steps per frame | ratio | 95 % interval | bar |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for task, cells in result.items():
        for cell, r in cells.items():
            ratio = "–" if r["ratio"] is None else _fmt(r["ratio"])
            iv = "–" if r["low"] is None else f"[{_fmt(r['low'])}, {_fmt(r['high'])}]"
            asked = task in PARITY_TASKS
            bar = "met" if r["meets_bar"] else ("**not met**" if asked else "not met")
            bar = bar if asked else f"(not asked) {bar}"
            bar += " (SB3 at or below random)" if r["ratio"] is None else ""
            lines.append(f"| {task} | {cell} | {_fmt(r['mean'])} | {r['seeds']} | {steps(cell)} | "
                         f"{_fmt(r['reference_mean'])} | {r['reference_seeds']} | "
                         f"{steps(PARITY_REFERENCE)} | {ratio} | {iv} | {bar} |")
    return lines + [""]


def _headline(card: dict, scenarios: list[str]) -> list[str]:
    """Markdown lines: per scenario, every policy's success rate, cost and return with their
    95 % intervals, ranked by :func:`rank_key` (only when the runs report success)."""
    if not any("success" in rec for sc in scenarios for rec in card["scenarios"][sc]["summary"]):
        return []

    lines = ["## Headline: success, cost, return", "",
             "Per scenario, every policy ranked by success rate, then episode cost (robot-steps "
             "in violation of the safety constraint; never part of the return), then return; "
             "± is the 95 % CI (learned: over training seeds; others: over episodes). A law "
             f"solves a task when it succeeds in at least {SOLVED:.0%} of the episodes.", ""]
    for sc in scenarios:
        recs = sorted(card["scenarios"][sc]["summary"], key=rank_key)
        lines += [f"### {sc}", "", "| rank | policy | success | cost | return |",
                  "|---:|---|---:|---:|---:|"]
        for i, rec in enumerate(recs, 1):
            lines.append(f"| {i} | {rec['policy']} | {_pm(rec, 'success')} | {_pm(rec, 'cost')} | "
                         f"{_pm(rec, 'return')} |")
        lines.append("")
    return lines


def _summary_tables(card: dict, scenarios: list[str], labels: list[str], ns: list[int],
                    n0: int) -> list[str]:
    """Markdown lines: mean return ± 95 % CI of every policy on every scenario at n0, then
    the mean return at every n of the scale evaluation (one column per scenario)."""
    present = {rec["policy"] for sc in scenarios for rec in card["scenarios"][sc]["summary"]}
    policies = [label for label in labels if label in present]  # runs that failed: none
    for sc in scenarios:
        policies += [rec["policy"] for rec in card["scenarios"][sc]["summary"]
                     if rec["policy"] not in policies]

    def cell(recs, policy, n=None, ci=True):
        for rec in recs:
            if rec["policy"] == policy and (n is None or rec["n"] == n):
                if not ci:
                    return _fmt(rec["return"])
                if rec.get("return_n", 2) < 2:  # one seed (a partial card): no interval
                    return f"{_fmt(rec['return'])} (1 seed)"
                return f"{_fmt(rec['return'])} ± {_fmt(rec['return_ci95'])}"
        return "–"

    head = "| policy | " + " | ".join(scenarios) + " |"
    rule = "|---|" + "---:|" * len(scenarios)
    lines = ["## Summary", "",
             f"Mean episode return ± 95 % CI at n = {n0} (learned: over training seeds; laws, "
             "random and zero: over episodes; – : not applicable or not run). Best analytic law per "
             "scenario: " + ", ".join(f"{sc} **{card['scenarios'][sc]['best_law']}**"
                                      for sc in scenarios) + ".", "", head, rule]
    for pol in policies:
        lines.append(f"| {pol} | " + " | ".join(cell(card["scenarios"][sc]["summary"], pol)
                                              for sc in scenarios) + " |")
    if any("success" in rec for sc in scenarios for rec in card["scenarios"][sc]["summary"]):
        lines += ["", f"Success rate · cost (robot-steps in violation of the safety constraint "
                  f"per episode) at n = {n0}, beside the returns above (means; the headline has "
                  "their intervals).", "", "| success · cost | " + " | ".join(scenarios) + " |",
                  rule]
        for pol in policies:
            sides = []
            for sc in scenarios:
                rec = next((r for r in card["scenarios"][sc]["summary"] if r["policy"] == pol),
                           None)
                sides.append("–" if rec is None or "success" not in rec else
                             f"{_fmt(rec['success'])} · {_fmt(rec.get('cost', 0.0))}")
            lines.append(f"| {pol} | " + " | ".join(sides) + " |")
    lines += ["", f"Mean episode return at n = {' / '.join(map(str, ns))} (policies trained at "
              f"n = {n0}; the tables under Scale generalization have the intervals, success, "
              "cost and the other metrics).", "", head, rule]
    for pol in policies:
        cells = []
        for sc in scenarios:
            recs = card["scenarios"][sc].get("scale", {}).get("summary", [])
            vals = [cell(recs, pol, n, ci=False) for n in ns]
            cells.append("–" if all(v == "–" for v in vals) else " / ".join(vals))
        lines.append(f"| {pol} | " + " | ".join(cells) + " |")
    return lines + [""]


def run_curve(run: dict) -> dict | None:
    """The learning curve the card shows and judges of one run: its evaluation curve where its
    trainer records one (train.jax_ppo's ``eval_curve``: the deterministic policy after every
    chunk on fixed episodes), else its ``curve`` (BenchMARL's in-training evaluations; SB3's
    training episodes)."""
    return run.get("eval_curve") or run.get("curve")


def _is_training_curve(curve: dict | None) -> bool:
    """Whether a run's curve is of its training episodes (SB3, JAX: stochastic actions; their
    ``kind`` says so) rather than of BenchMARL's in-training evaluations."""
    return str((curve or {}).get("kind", "")).startswith("training")


def _training_curve(runs: list[dict], label: str) -> bool:
    return any(_is_training_curve(run_curve(r)) for r in runs if r["label"] == label)


def _task_mean(card: dict, tasks: list[str], policy: str, key: str) -> str:
    """``key``'s mean over ``tasks`` of the policy's mean at the training n ("–": not reported)."""
    vals = [rec[key] for t in tasks for rec in card["scenarios"][t]["summary"]
            if rec["policy"] == policy and key in rec]
    return _fmt(float(np.mean(vals))) if vals else "–"


def _pm(rec: dict | None, key: str) -> str:
    if rec is None or key not in rec:
        return "–"
    return f"{_fmt(rec[key])} ± {_fmt(rec.get(key + '_ci95', 0.0))}"


def _rng(*names: str) -> np.random.Generator:
    """The bootstrap stream of one cell (or one pair of cells), from its name: a cell's
    intervals do not move when another cell joins the card."""
    return np.random.default_rng([zlib.crc32(name.encode()) for name in names])


def _training_seeds(args: Args) -> str:
    """The header's training seeds: ``--seeds``, and ``--jax-seeds`` where JAX cells are asked
    for (--algorithms)."""
    seeds = ", ".join(map(str, _seeds(args.seeds)))
    if not any(a in JAX_ALGORITHMS for a in _list(args.algorithms)):
        return seeds
    jax = _seeds(args.jax_seeds)
    if not jax:
        return f"{seeds} (`--seeds`; no JAX cells: `--jax-seeds {args.jax_seeds}`)"
    return (f"{seeds} (`--seeds`), of the JAX cells {', '.join(map(str, jax))} (`--jax-seeds`; "
            "every seed of a JAX cell trains in one program)")


def _seeds_cell(runs: dict[str, int]) -> str:
    counts = sorted(set(runs.values()))
    seeds = str(counts[0]) if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"
    return f"{seeds} × {len(runs)}"


def is_ablation(label: str) -> bool:
    """Whether ``label`` is a no-communication ablation row (``<cell>+nocomm``): a row of its
    one task's tables, not of the aggregates over tasks (module docstring)."""
    return label.endswith(NOCOMM)


def _train_seconds(run: dict) -> float:
    """A run's training wall time for the budget: a JAX run's share of its train.jax_ppo program
    (``program_wall_s``: the process' start, XLA's compilation and the vectorized training of
    every seed the program trained, divided by those seeds), else the run's own ``train_s``."""
    if "program_wall_s" in run:
        return run["program_wall_s"] / max(1, len(run.get("trained_with_seeds") or [None]))
    return run.get("train_s", 0.0)


def _update_cells(budgets: list[dict]) -> tuple[str, str]:
    """The budget table's gradient steps per frame and minibatch (frames, with agent-steps in
    parentheses) of a cell's runs (:func:`config.update_budget`; distinct values joined)."""
    steps = sorted({_fmt(b["grad_steps_per_frame"]) for b in budgets})
    batch = sorted({f"{b['frames_per_grad_step']:g} ({b['agent_steps_per_grad_step']:g})"
                    for b in budgets})
    return (", ".join(steps) or "–"), (", ".join(batch) or "–")


def _jax_budget_text(args: Args, scenarios: list[str]) -> str:
    """The JAX cells' frames per run: one number where every scenario of the card has the same,
    else the budget of each (``325000 on aggregation, 1300000 on obstacles``)."""
    budgets = {sc: jax_frames(args, sc) for sc in scenarios}
    if len(set(budgets.values())) == 1:
        return str(next(iter(budgets.values())))
    return ", ".join(f"{f} on {sc}" for sc, f in budgets.items())


def plateau(per_seed: dict[str, dict[str, list[dict]]], gaps: dict[str, float]
            ) -> dict[str, dict[str, dict]]:
    """The plateau figure (issue 22, item 2): per cell and task, the rise of the mean return
    over the last :data:`PLATEAU_TAIL` of training (:func:`protocol.tail_improvement` of each
    seed's curve, as a fraction of the task's gap R_best_law - R_random, mean over the seeds),
    flagged when it reaches :data:`PLATEAU_FLAG`.

    Args:
        per_seed: ``{task: {cell: [{"seed", "curve": {"frames", "return", ...} or None}]}}``.
        gaps: ``{task: R_best_law - R_random}`` (tasks without a gap are left out).

    Returns:
        ``{cell: {task: {"fraction", "flag", "curve", "per_seed": [{"seed", "rise",
        "fraction"}]}}}``; ``curve`` is ``"training"`` (training episodes) or ``"evaluation"``.
    """
    out: dict[str, dict[str, dict]] = {}
    for task, cells in per_seed.items():
        if task not in gaps:
            continue
        for cell, seeds in cells.items():
            rows = []
            for rec in seeds:
                c = rec.get("curve")
                if not c or not c.get("frames"):
                    continue
                rise = protocol.tail_improvement(c["frames"], c["return"], PLATEAU_TAIL)
                if np.isfinite(rise):
                    rows.append({"seed": rec["seed"], "rise": rise, "fraction": rise / gaps[task]})
            if rows:
                frac = float(np.mean([r["fraction"] for r in rows]))
                kind = "training" if any(_is_training_curve(r.get("curve")) for r in seeds) \
                    else "evaluation"
                out.setdefault(cell, {})[task] = {"fraction": frac, "flag": frac >= PLATEAU_FLAG,
                                                  "curve": kind, "per_seed": rows}
    return out


def _protocol(card: dict, per_task: dict[str, dict[str, list[float]]], gaps: dict[str, float],
              labels: list[str], plots: Path) -> tuple[list[str], dict]:
    """The card's evaluation protocol (issue 22): markdown lines and the ``card.json`` record.

    Per cell, over that cell's own runs × tasks of the normalised score (``per_task``, as the
    aggregate score): IQM and mean with stratified-bootstrap intervals, over tasks and per task;
    each learned cell's probability of improvement over the best other learned cell; the
    performance profiles and the improvements as plots; the plateau figure of every cell. The
    ablation rows (:func:`is_ablation`) are in the per-task tables only, with their own
    intervals (``card.json``: ``ablation_cells``), and in none of the comparisons over tasks.
    """
    tasks = list(per_task)
    cells = {c: {t: per_task[t][c] for t in tasks if per_task[t].get(c)} for c in [*labels, "zero"]}
    cells = {c: v for c, v in cells.items() if v}
    ablation = {c: cells.pop(c) for c in list(cells) if is_ablation(c)}
    learned = [c for c in cells if c != "zero"]
    if not learned:
        return [], {}
    stats = {c: protocol.aggregate_tasks(v, BOOTSTRAP, _rng(c)) for c, v in cells.items()}
    per_task_stats = {c: stats[c]["per_task"] if c in stats else
                      protocol.aggregate_tasks(ablation[c], BOOTSTRAP, _rng(c))["per_task"]
                      for c in [*labels, "zero"] if c in stats or c in ablation}
    # each learned cell against the best other learned cell on its tasks: the highest IQM there,
    # among the cells that have every one of them
    versus: dict[str, dict] = {}
    for x in learned:
        on = {y: protocol.iqm(np.concatenate([cells[y][t] for t in cells[x]]))
              for y in learned if y != x and set(cells[x]) <= set(cells[y])}
        if on:
            y = max(on, key=on.__getitem__)
            versus[x] = {"vs": y, **protocol.improvement_tasks(cells[x], cells[y], BOOTSTRAP,
                                                               _rng(x, y))}
    matrix = {x: {y: float(np.mean([protocol.probability_of_improvement(cells[x][t], cells[y][t])
                                    for t in cells[x] if t in cells[y]]))
                  for y in learned if y != x and set(cells[x]) & set(cells[y])}
              for x in learned}
    pooled = np.concatenate([cells[c][t] for c in learned for t in cells[c]])
    taus = np.linspace(min(0.0, float(pooled.min())), max(1.0, float(pooled.max())), 101)
    profiles = {c: protocol.profile_tasks(cells[c], taus, BOOTSTRAP, _rng(c, "profile"))
                for c in learned}
    f_prof = protocol.plot_performance_profiles(plots / "performance_profiles.png", profiles, taus)
    figures = [f"![performance profiles](plots/{f_prof.name})"]
    if versus:
        f_poi = protocol.plot_probability_of_improvement(
            plots / "probability_of_improvement.png",
            {(x, v["vs"]): v for x, v in versus.items()})
        figures.append(f"![probability of improvement](plots/{f_poi.name})")
    per_seed = {t: card["scenarios"][t].get("per_seed", {}) for t in tasks}
    flat = plateau(per_seed, gaps)

    def iv(s: dict, lo: str = "low", hi: str = "high") -> str:
        return f"[{_fmt(s[lo])}, {_fmt(s[hi])}]"

    md = ["## Evaluation protocol", "",
          "The protocol of Agarwal et al. (2021, rliable), as adopted for cooperative MARL by "
          "Gorsane et al. (2022), on the normalised score of the aggregate score above (0: "
          "random, 1: the task's reference law; capped at 1 where a run pays safety cost on a "
          "task its law solves at zero cost), per cell over that cell's own runs × tasks "
          "(`train.benchmark.protocol`). IQM: the mean of the middle half of the scores, robust "
          "to one diverged or lucky seed; the mean is the aggregate score's. [low, high]: the "
          f"stratified bootstrap 95 % interval ({BOOTSTRAP} resamples, each task's seeds drawn "
          "within that task). Cells may have different numbers of seeds: each cell's interval is "
          "over its own seeds (more seeds, a narrower interval); where a cell's tasks have "
          "different numbers of seeds, its IQM pools every run × task score and its mean is the "
          "mean of the per-task means. A cell that misses a task is aggregated over the tasks it "
          "has and compared only on those. P(> best other): the probability that a run of the "
          "cell scores above a run of the best other learned cell (the highest IQM on the "
          "cell's tasks among the cells that have all of them) on a task, averaged over the "
          "tasks (Mann-Whitney; 0.5: no difference), with its stratified-bootstrap interval. "
          "`zero` (the swarm standing still) is resampled over its episodes, for reference. "
          "Success and cost: their means over the cell's tasks."
          + (f" The `{NOCOMM}` rows (the no-communication ablation: "
             f"{', '.join(sorted({t for v in ablation.values() for t in v}))} only) are in the "
             "per-task table of their task, not in the rows over tasks, the profiles or the "
             "probabilities of improvement: they exist on one task, and their paired comparison "
             "with their own cell is under Learned communication." if ablation else ""), "",
          "### Over tasks", "",
          "| cell | seeds × tasks | IQM | 95 % interval | mean | 95 % interval | "
          "P(> best other) | 95 % interval | best other | success | cost |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
    notes = []
    for c, s in stats.items():
        v = versus.get(c)
        poi = [_fmt(v["p"]), iv(v), v["vs"]] if v else ["–", "–", "–"]
        side = [_task_mean(card, list(cells[c]), c, key) for key in ("success", "cost")]
        md.append(f"| {c} | {_seeds_cell(s['runs'])} | {_fmt(s['iqm'])} | {iv(s)} | "
                  f"{_fmt(s['mean'])} | {iv(s, 'mean_low', 'mean_high')} | "
                  + " | ".join(poi + side) + " |")
        if len(cells[c]) < len(tasks):
            notes.append(f"* `{c}`: on {', '.join(cells[c])} only ({len(cells[c])} of "
                         f"{len(tasks)} tasks): its row is over those tasks.")
        if len(set(s["runs"].values())) > 1:
            notes.append(f"* `{c}`: seeds per task " + ", ".join(
                f"{t} {k}" for t, k in s["runs"].items()) + ".")
    md += ["", *notes, *([""] if notes else []), *figures, ""]
    for t in tasks:
        recs = {rec["policy"]: rec for rec in card["scenarios"][t]["summary"]}
        md += [f"### Per task: {t}", "",
               "| cell | seeds | IQM | 95 % interval | mean | 95 % interval | success | cost | "
               "return |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for c, by_task in per_task_stats.items():
            if t not in by_task:
                continue
            p = by_task[t]
            runs = f"{p['runs']} episodes" if c == "zero" else str(p["runs"])
            md.append(f"| {c} | {runs} | {_fmt(p['iqm'])} | {iv(p)} | {_fmt(p['mean'])} | "
                      f"{iv(p, 'mean_low', 'mean_high')} | {_pm(recs.get(c), 'success')} | "
                      f"{_pm(recs.get(c), 'cost')} | {_pm(recs.get(c), 'return')} |")
        md.append("")
    md += [f"### Plateau: the last {100 * PLATEAU_TAIL:.0f} % of training", "",
           f"Per cell and task, how much the return still rose over the last {100 * PLATEAU_TAIL:.0f} % "
           "of training: the least-squares line through each seed's curve there "
           "(`protocol.tail_improvement`), its rise as a fraction of the task's gap between "
           "the reference law and random, mean over the cell's seeds; negative: the curve fell. "
           f"**Bold**: {100 * PLATEAU_FLAG:.0f} % or more, still learning when the budget ended. "
           "Curves: evaluations during training with deterministic actions (BenchMARL's "
           "in-training evaluations; the JAX trainer's evaluation curve, the same "
           "fixed episodes after every twentieth of training, with success and cost per point "
           "in card.json), or the training episodes (stochastic actions) where the column says "
           "*training*. The tables above have success and cost at the end of training.", "",
           "| cell | curve | " + " | ".join(tasks) + " |", "|---|---|" + "---:|" * len(tasks)]
    for c in learned:
        if c not in flat:
            continue
        kinds = sorted({f["curve"] for f in flat[c].values()})
        cells_md = []
        for t in tasks:
            f = flat[c].get(t)
            text = "–" if f is None else f"{round(100 * f['fraction'], 1) + 0.0:+.1f} %"
            cells_md.append(f"**{text}**" if f is not None and f["flag"] else text)
        md.append(f"| {c} | {', '.join('*training*' if k == 'training' else k for k in kinds)} | "
                  + " | ".join(cells_md) + " |")
    flagged = [f"{c} on {t}" for c in flat for t, f in flat[c].items() if f["flag"]]
    md += ["", f"Still learning (≥ {100 * PLATEAU_FLAG:.0f} %): " + (", ".join(flagged) if flagged
                                                           else "none") + ".", ""]
    record = {"definition": "per cell over its runs x tasks of the normalised score: IQM (pooled "
                            "scores) and mean (of the per-task means) with stratified-bootstrap "
                            f"95 % intervals ({BOOTSTRAP} resamples); P(X > Y) over shared tasks",
              "tasks": tasks, "cells": stats, "versus_best_other": versus,
              "ablation_cells": {c: {"per_task": by_task} for c, by_task in
                                 per_task_stats.items() if c in ablation},
              "improvement_matrix": matrix,
              "profiles": {"taus": taus.tolist(),
                           **{c: {"fraction": f.tolist(), "low": b[0].tolist(),
                                  "high": b[1].tolist()} for c, (f, b) in profiles.items()}},
              "plateau": {"tail": PLATEAU_TAIL, "flag": PLATEAU_FLAG, "cells": flat}}
    return md, record


def _communication(effects: dict[str, dict[str, dict]], n0: int) -> list[str]:
    """Markdown lines of the card's "Learned communication" part: per scenario with the
    ablation, :func:`comm_effect_lines` of :func:`comm_effect`."""
    some = next(iter(next(iter(effects.values())).values()))
    law, metric = some["law"], some["metric"]
    md = ["### Learned communication", "",
          f"Do the learned messages beat no messages? Every learned run evaluated again with the "
          f"messages it sends zeroed (`<cell>{NOCOMM}`: the same weights and seeded episodes at "
          f"n = {n0}; the links and the motion stay; `train.benchmark.NoComm`). Per cell: the "
          f"mean over training seeds of the {metric} with messages minus without, with its "
          "paired Student-t 95 % interval over seeds (the same weights and episodes make each "
          "seed a pair); *messages help* when the interval lies above 0, *messages hurt* when "
          f"below, else *no difference resolved*. Then how far the cell is from `{law}`: the "
          f"law's mean {metric} over its episodes minus the cell's mean over seeds, with "
          "messages and without, with Welch 95 % intervals (seeds against the law's episodes).",
          ""]
    for sc, effect in effects.items():
        md += [f"On `{sc}`:", "", *comm_effect_lines(effect), ""]
    return md


def _write_card(args: Args, out: Path, results: list[dict], analytic: dict[str, dict],
                invocation: dict, argv: list[str] | None) -> dict:
    from . import plots as card_plots

    scenarios = _list(args.scenarios)
    n0 = args.n_agents
    failed = [r for r in results if "failed" in r]
    results = [r for r in results if "failed" not in r]
    # every row of the tables: the runs, then the ablation's evaluation-only rows (rendezvous)
    evaluated = results + nocomm_results(results)
    labels = cell_labels(args)
    for r in evaluated:  # cells beyond the configured ones (module docstring)
        if r["label"] not in labels:
            labels.append(r["label"])
    plots = out / "plots"
    card: dict[str, Any] = {"config": dataclasses.asdict(args), "scenarios": {}, "runs": [],
                            "invocation": invocation}
    cmd = "python -m train.benchmark " + " ".join(sys.argv[1:] if argv is None else argv)
    md = ["# swarm_marl benchmark card", "", f"Command: `{cmd.strip()}`", "",
          f"Environment of every run: `{json.dumps(_train_kwargs(args, ''))}` (other parameters: "
          f"the scenario's defaults; rendezvous: also `{json.dumps(SCENARIO_PARAMS['rendezvous'])}`, "
          "see `train.benchmark.SCENARIO_PARAMS`). "
          f"Training seeds {_training_seeds(args)}; evaluation on seeds "
          f"{EVAL_SEED0}–{EVAL_SEED0 + args.eval_episodes - 1} (the same starts for every policy). "
          "Scenario versions: " + ", ".join(f"`{env_name(args, sc)}`" if args.scenario_version
                                            is not None else f"`{sc}` (latest)"
                                            for sc in scenarios) + ". "
          "± is the 95 % CI: over training seeds for learned rows (the `episodes` column then "
          "counts seeds; each seed's value is its mean over the evaluation episodes), over "
          "episodes for the analytic laws and random.", ""]

    # budget -------------------------------------------------------------------------------
    md += ["## Budget", "",
           f"{args.frames} frames per run requested (one frame: one step of one swarm of {n0} "
           f"robots; SB3: {args.frames * n0} agent-steps)"
           + (f"; the JAX cells {_jax_budget_text(args, scenarios)} (`--jax-frames`: trained "
              "to a plateau)" if has_jax_cells(args) else "") + ". Wall time in seconds on "
           f"{platform.node() or 'this machine'} ({_cpus()} CPU cores), as each run recorded it "
           "(runs skipped on a rerun keep the time of the invocation that trained them). "
           "Gradient steps per frame and the minibatch, in frames (agent-steps), from the "
           "cell's options (`train.benchmark.update_budget`; a gradient step is one optimizer "
           "step on one minibatch; `card.json` has each run's `update_budget`, with its rule)."
           + (" JAX cells: train s per run is the train.jax_ppo program's wall time (the "
              "process' start, XLA's compilation and the vectorized training of all the seeds "
              "it trained together) divided by those seeds; the trainer's own training-loop "
              "time per seed is the run's `train_s` in `card.json`."
              if any(r["algorithm"] in JAX_ALGORITHMS for r in results) else "")
           + (f" The `{NOCOMM}` rows train nothing: their evaluation is in their runs' eval s."
              if len(evaluated) > len(results) else ""), "",
           "| algorithm/model | runs | frames per run | grad steps per frame | minibatch | "
           "train s per run | frames/s | eval s per run |",
           "|---|---:|---:|---:|---:|---:|---:|---:|"]
    budget = {}
    for label in labels:
        rs = [r for r in results if r["label"] == label]
        if not rs:
            continue
        tr = np.array([_train_seconds(r) for r in rs])
        fr = np.array([r.get("frames", 0) for r in rs])
        ev = np.array([r.get("eval_s", 0.0) for r in rs])
        ub = [r["update_budget"] for r in rs if "update_budget" in r]
        budget[label] = {"runs": len(rs), "frames": float(fr.mean()), "train_s": float(tr.mean()),
                         "fps": float(fr.sum() / max(tr.sum(), 1e-9)), "eval_s": float(ev.mean()),
                         "update_budget": ub[0] if ub else None}
        b = budget[label]
        steps, batch = _update_cells(ub)
        md.append(f"| {label} | {b['runs']} | {b['frames']:.0f} | {steps} | {batch} | "
                  f"{b['train_s']:.1f} | {b['fps']:.0f} | {b['eval_s']:.1f} |")
    total_train = sum(_train_seconds(r) for r in results)
    total_eval = sum(r.get("eval_s", 0.0) for r in results) + \
        sum(a["eval_s"] for a in analytic.values())
    md += ["", f"Total: training {total_train / 60:.1f} min, evaluation {total_eval / 60:.1f} min "
           f"(learned and analytic) over {len(results)} runs; this invocation took "
           f"{invocation['wall_s'] / 60:.1f} min with {invocation['workers']} worker "
           f"process(es) ({invocation['trained']} runs trained, "
           f"{invocation['evaluated']} re-evaluated, {invocation['skipped']} skipped, "
           f"{invocation['failed']} failed).", ""]
    if invocation.get("pending"):
        md += [f"**The card is partial: {len(invocation['pending'])} of "
               f"{len(invocation['pending']) + len(results) + len(failed)} runs are not trained "
               "yet** (" + ("another process on this folder was training them; the same command "
                            "reads them in once it has finished" if invocation.get("busy") else
                            "written with `--no-train`; the same command without it trains them")
               + "):", "",
               ", ".join(f"`{name}`" for name in invocation["pending"]), ""]
    if failed:
        md += [f"**{len(failed)} runs failed** (not in the tables; delete a run's folder under "
               "`runs/` to try it again):", ""]
        md += [f"* {r['scenario']} {r['label']} seed {r['seed']}: {r['failed']}" for r in failed]
        md.append("")
    card["budget"] = {"per_algorithm_model": budget, "total_train_s": total_train,
                      "total_eval_s": total_eval, "frames_requested": args.frames}

    # per scenario at the training n -------------------------------------------------------
    md += [f"## Results at n = {n0}", ""]
    per_task: dict[str, dict[str, list[float]]] = {}
    gaps: dict[str, float] = {}  # R_best_law - R_random per normalised task
    for sc in scenarios:
        an = analytic[sc]
        rows = []
        for ev in an["policies"].values():
            rows += ev["episodes"][str(n0)]
        rs = [r for r in evaluated if r["scenario"] == sc]
        seed_rows: list[tuple[dict, dict]] = []  # (run, its per-seed means), learned cells
        for label in labels:
            for r in sorted((r for r in rs if r["label"] == label), key=lambda r: r["seed"]):
                seed_rows.append((r, _seed_mean(label, r["seed"], r["episodes"][str(n0)])))
                rows.append(seed_rows[-1][1])
        summary = summarize(rows)
        table = markdown_table(summary, metrics=_columns(summary, COLUMNS))
        ref = {rec["policy"]: rec["return"] for rec in summary if rec["policy"] not in labels}
        laws = {rec["policy"]: rec for rec in summary
                if rec["policy"] not in labels and rec["policy"] not in REFERENCES}
        # the normalising law: the scenario's reference law (the one its scoring is checked
        # against, docs/scoring.md), else the best ranked law
        reference = swarm_marl.get_scenario(env_name(args, sc)).REFERENCE_LAW
        best = reference if reference in laws else \
            (min(laws, key=lambda k: rank_key(laws[k])) if laws else None)
        # normalised scores per run (and per episode of the stand-still reference)
        scores: dict[str, list[float]] = {}
        denom = (ref[best] - ref["random"]) if best else 0.0
        normalised = best is not None and abs(denom) > 1e-9
        norm = {id(rec): safe_score((rec["return"] - ref["random"]) / denom, rec.get("cost"),
                                    laws[best])
                for rec in rows if normalised and (rec["policy"] in labels or
                                                   rec["policy"] == "zero")}
        if normalised:
            for rec in rows:
                if id(rec) in norm:
                    scores.setdefault(rec["policy"], []).append(norm[id(rec)])
            per_task[sc] = scores
            gaps[sc] = denom
        # card.json: every learned run's success, cost, return, score and curve on this task
        per_seed: dict[str, list[dict]] = {}
        for r, rec in seed_rows:
            per_seed.setdefault(r["label"], []).append(
                {"seed": r["seed"], **{k: rec[k] for k in ("success", "cost", "return") if k in rec},
                 "normalised_return": norm.get(id(rec)), "curve": run_curve(r)})
        # curves, trajectories
        curves = {lab + (" (training returns)" if _training_curve(rs, lab) else ""):
                  [(c["frames"], c["return"]) for r in rs
                   if r["label"] == lab and (c := run_curve(r))]
                  for lab in labels}
        curves = {k: v for k, v in curves.items() if v}
        f_curves = card_plots.curves(plots / f"{sc}_curves.png", sc, curves, ref)
        f_traj = _trajectory_plot(sc, args, out, [r for r in results if r["scenario"] == sc],
                                  labels, plots)
        md += [f"### {sc}", "", table, "",
               f"Best analytic law: **{best}**." if best else "No analytic law applies.", "",
               f"![{sc} curves](plots/{f_curves.name})", "",
               f"![{sc} trajectories](plots/{f_traj.name})", ""]
        card["scenarios"][sc] = {"summary": summary, "laws": an["laws"], "best_law": best,
                                 "normalised_return": scores, "per_seed": per_seed,
                                 "starts": {name: ev["starts"] for name, ev in
                                            an["policies"].items()}}

    # learned communication (the no-communication ablation) ---------------------------------------
    effects = {}
    for sc in scenarios:
        effect = comm_effect(results, analytic, n0, sc)
        if effect:  # learned runs evaluated without messages there
            effects[sc] = effect
    if effects:
        md += _communication(effects, n0)
        card["comm_effect"] = effects

    # aggregate score --------------------------------------------------------------------------
    over_tasks = [label for label in labels if not is_ablation(label)]
    agg = _aggregate(per_task, [*over_tasks, "zero"])
    card["aggregate"] = {"tasks": list(per_task), "scores": agg,
                         "definition": "mean over tasks of the per-seed mean of (R - R_random) / "
                                       "(R_best_law - R_random); stratified bootstrap 95 % "
                                       f"interval ({BOOTSTRAP} resamples of the seeds per task)"}
    md += ["## Aggregate score", "",
           f"Normalised return per task (0: random, 1: the task's best analytic law), mean over "
           f"the tasks {list(per_task)}; [low, high] is the stratified bootstrap 95 % interval "
           "(over training seeds; for `zero`, the swarm standing still, over its episodes)."
           + (" A run that pays safety cost on a task its best law solves at zero cost scores "
              "at most 1 there." if any("success" in r for r in card["scenarios"].get(
                  scenarios[0], {}).get("summary", [])) else "")
           + " Success and cost: their means over the same tasks (success: the share of "
             "episodes that succeed; cost: robot-steps in violation per episode)."
           + (f" The `{NOCOMM}` rows (the no-communication ablation) are not aggregated: they "
              "exist on one task (see Learned communication)."
              if any(is_ablation(label) for t in per_task for label in per_task[t]) else ""),
           "", "| algorithm/model | score | 95 % interval | success | cost | " +
           " | ".join(per_task) + " |", "|---|---:|---:|---:|---:|" + "---:|" * len(per_task)]
    for label, s in agg.items():
        cells = [_fmt(float(np.mean(per_task[t][label]))) if per_task[t].get(label) else "–"
                 for t in per_task]
        side = [_task_mean(card, [t for t in per_task if per_task[t].get(label)], label, key)
                for key in ("success", "cost")]
        md.append(f"| {label} | {_fmt(s['mean'])} | [{_fmt(s['low'])}, {_fmt(s['high'])}] | "
                  + " | ".join(side + cells) + " |")
    if agg:
        f_agg = card_plots.aggregate(plots / "aggregate_score.png", agg)
        md += ["", f"![aggregate score](plots/{f_agg.name})"]
    md.append("")

    # the evaluation protocol (issue 22) ----------------------------------------------------------
    proto_md, card["protocol"] = _protocol(card, per_task, gaps, labels, plots)
    md += proto_md

    # scale generalization ------------------------------------------------------------------
    ns = _scale_ns(args)
    md += ["## Scale generalization", "",
           f"Trained at n = {n0}, evaluated at n = {ns} with max_neighbors = "
           f"{_train_kwargs(args, '')['max_neighbors']} (the training layout); "
           f"{args.scale_episodes} episodes per policy at n ≠ {n0}.", ""]
    for sc in scenarios:
        an = analytic[sc]
        rows = []
        for ev in an["policies"].values():
            for n, eps in ev["episodes"].items():
                rows += [{**r, "n": int(n)} for r in eps]
        na: dict[str, dict[str, str]] = {}
        for r in sorted((r for r in evaluated if r["scenario"] == sc),
                        key=lambda r: (labels.index(r["label"]), r["seed"])):
            for n, eps in r["episodes"].items():
                rows.append(_seed_mean(r["label"], r["seed"], eps, int(n)))
            for n, why in r.get("not_applicable", {}).items():
                na.setdefault(r["label"], {})[n] = why
            for n, why in r.get("eval_failed", {}).items():
                na.setdefault(r["label"], {})[n] = f"seed {r['seed']} failed: {why}"
        summary = summarize(rows, group=("policy", "n"))
        order = labels + list(an["policies"])
        summary.sort(key=lambda rec: (order.index(rec["policy"]), rec["n"]))
        table = markdown_table(summary, group=("policy", "n"),
                               metrics=_columns(summary, SCALE_COLUMNS))
        series: dict[str, dict[int, tuple[float, float]]] = {}
        for rec in summary:
            series.setdefault(rec["policy"], {})[rec["n"]] = (rec["return"], rec["return_ci95"])
        f_scale = card_plots.scale(plots / f"{sc}_scale.png", sc, series, n0)
        md += [f"### {sc}", "", table, ""]
        notes: dict[tuple[str, str], list[str]] = {}
        for label, cells in na.items():
            for n, why in cells.items():
                notes.setdefault((n, why), []).append(label)
        for (n, why), who in sorted(notes.items(), key=lambda kv: int(kv[0][0])):
            md.append(f"* n = {n}, {', '.join(who)}: not applicable: {why}.")
        for name, ev in an["policies"].items():
            for n, kw in ev.get("env_kwargs", {}).items():
                if kw["max_neighbors"] != _train_kwargs(args, sc)["max_neighbors"]:
                    md.append(f"* n = {n}, {name}: evaluated with max_neighbors = "
                              f"{kw['max_neighbors']} (the law needs a slot per robot; same "
                              "seeded starts).")
        md += ["", f"![{sc} scale](plots/{f_scale.name})", ""]
        card["scenarios"][sc]["scale"] = {"summary": summary, "not_applicable": na}

    # summary (placed after the budget), with the update-budget parity ---------------------------
    card["parity"] = parity(per_task)
    at = md.index(f"## Results at n = {n0}")
    md[at:at] = (_parity_lines(card["parity"], budget) + _headline(card, scenarios)
                 + _summary_tables(card, scenarios, labels, ns, n0))

    md += ["## Files", "",
           "`card.json` (every number above, every episode, the config), `marl_eval/*.json` "
           "(BenchMARL's marl-eval output per run; `all.json` merged), `plots/*.png`, "
           "`runs/<scenario>__<algorithm>_<model>__<seed>/` (result, weights, logs). See "
           "`python -m train.benchmark --help` and the module docstring of `train.benchmark`.", ""]
    for r in results:  # the ablation's rows are their runs' "nocomm"
        card["runs"].append({k: r[k] for k in ("scenario", "algorithm", "model", "seed", "label",
                                               "frames", "train_s", "eval_s", "episodes",
                                               "starts", "not_applicable", "curve",
                                               "update_budget", "program_wall_s",
                                               "trained_with_seeds", "nocomm", "nocomm_eval_s")
                             if k in r})
    card["failed_runs"] = failed
    card["pending_runs"] = list(invocation.get("pending", []))
    card["analytic"] = analytic
    card["versions"] = _versions()
    atomic_write_json(card, out / "card.json")
    atomic_write_text(out / "card.md", "\n".join(md))
    return card


def _trajectory_plot(scenario: str, args: Args, out: Path, results: list[dict],
                     labels: list[str], plots: Path) -> Path:
    from . import plots as card_plots

    base = _train_kwargs(args, scenario)
    env = swarm_marl.parallel_env(env_name(args, scenario), **base)
    env.reset(seed=EVAL_SEED0)
    state = env.swarm_state
    trajs: dict[str, np.ndarray] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ["random", *_laws(out, scenario)]:
            trajs[name] = _rollout(env_name(args, scenario), PolicySpec(name), EVAL_SEED0, base)
    first = min(_seeds(args.seeds))
    for label in labels:
        for r in results:
            # an evaluation-only row (no run folder of its own) has no trajectory file
            name = f"{r['scenario']}__{r.get('algorithm')}_{r.get('model')}__{r['seed']}"
            path = out / "runs" / name / "trajectory.npz"
            if r["label"] == label and r["seed"] == first and path.exists():
                with np.load(path) as z:
                    trajs[f"{label} (seed {first})"] = z["positions"]
    return card_plots.trajectories(plots / f"{scenario}_trajectories.png", env.scenario, state,
                                   trajs)


def _laws(out: Path, scenario: str) -> list[str]:
    return json.loads((out / "runs" / f"{scenario}__analytic" / "result.json").read_text())["laws"]


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "swarm_marl": swarm_marl.__version__}
    for pkg in ("torch", "torchrl", "benchmarl", "stable-baselines3", "torch_geometric", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    return out
