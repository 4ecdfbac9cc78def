"""Writing the card from the finished runs: ``card.md`` and ``card.json`` (:func:`_write_card`:
the budget, the tables at the training n, the aggregate score, the scale tables, the summary),
the per-seed means behind the learned rows, the stratified-bootstrap aggregate, the package
versions. The figures are :mod:`train.benchmark.plots`'."""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import swarm_marl
from train.common import atomic_write_json
from train.common_io import atomic_write_text
from train.evaluate import PolicySpec, markdown_table, summarize

from .config import (
    BOOTSTRAP,
    COLUMNS,
    EVAL_SEED0,
    REFERENCES,
    SCALE_COLUMNS,
    SCENARIO_PARAMS,
    Args,
    _cpus,
    _list,
    _scale_ns,
    _seeds,
    _train_kwargs,
    env_name,
)
from .evaluation import _rollout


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


def _aggregate(per_task: dict[str, dict[str, list[float]]], labels: list[str],
               rng: np.random.Generator) -> dict[str, dict]:
    """Mean over tasks of the mean over seeds, with a stratified bootstrap 95 % interval."""
    out = {}
    for label in labels:
        tasks = [np.asarray(per_task[t][label]) for t in per_task if per_task[t].get(label)]
        if not tasks:
            continue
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


def _headline(card: dict, scenarios: list[str]) -> list[str]:
    """Markdown lines: per scenario, every policy's success rate, cost and return with their
    95 % intervals, ranked by :func:`rank_key` (only when the runs report success)."""
    if not any("success" in rec for sc in scenarios for rec in card["scenarios"][sc]["summary"]):
        return []

    def pm(rec, key):
        if key not in rec:
            return "–"
        return f"{_fmt(rec[key])} ± {_fmt(rec.get(key + '_ci95', 0.0))}"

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
            lines.append(f"| {i} | {rec['policy']} | {pm(rec, 'success')} | {pm(rec, 'cost')} | "
                         f"{pm(rec, 'return')} |")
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
    lines += ["", f"Mean episode return at n = {' / '.join(map(str, ns))} (policies trained at "
              f"n = {n0}; the tables under Scale generalization have the intervals and the "
              "other metrics).", "", head, rule]
    for pol in policies:
        cells = []
        for sc in scenarios:
            recs = card["scenarios"][sc].get("scale", {}).get("summary", [])
            vals = [cell(recs, pol, n, ci=False) for n in ns]
            cells.append("–" if all(v == "–" for v in vals) else " / ".join(vals))
        lines.append(f"| {pol} | " + " | ".join(cells) + " |")
    return lines + [""]


def _write_card(args: Args, out: Path, results: list[dict], analytic: dict[str, dict],
                invocation: dict, argv: list[str] | None) -> dict:
    from . import plots as card_plots

    scenarios = _list(args.scenarios)
    n0 = args.n_agents
    failed = [r for r in results if "failed" in r]
    results = [r for r in results if "failed" not in r]
    labels = [f"{a}/{m}" for a in _list(args.algorithms) for m in _list(args.models)
              if not (a == "sb3_ppo" and m != "mlp")]
    plots = out / "plots"
    card: dict[str, Any] = {"config": dataclasses.asdict(args), "scenarios": {}, "runs": [],
                            "invocation": invocation}
    cmd = "python -m train.benchmark " + " ".join(sys.argv[1:] if argv is None else argv)
    md = ["# swarm_marl benchmark card", "", f"Command: `{cmd.strip()}`", "",
          f"Environment of every run: `{json.dumps(_train_kwargs(args, ''))}` (other parameters: "
          f"the scenario's defaults; rendezvous: also `{json.dumps(SCENARIO_PARAMS['rendezvous'])}`, "
          "see `train.benchmark.SCENARIO_PARAMS`). "
          f"Training seeds {', '.join(map(str, _seeds(args.seeds)))}; evaluation on seeds "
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
           f"robots; SB3: {args.frames * n0} agent-steps). Wall time in seconds on "
           f"{platform.node() or 'this machine'} ({_cpus()} CPU cores), as each run recorded it "
           "(runs skipped on a rerun keep the time of the invocation that trained them).", "",
           "| algorithm/model | runs | frames per run | train s per run | frames/s | "
           "eval s per run |", "|---|---:|---:|---:|---:|---:|"]
    budget = {}
    for label in labels:
        rs = [r for r in results if r["label"] == label]
        if not rs:
            continue
        tr = np.array([r["train_s"] for r in rs])
        fr = np.array([r["frames"] for r in rs])
        ev = np.array([r["eval_s"] for r in rs])
        budget[label] = {"runs": len(rs), "frames": float(fr.mean()), "train_s": float(tr.mean()),
                         "fps": float(fr.sum() / max(tr.sum(), 1e-9)), "eval_s": float(ev.mean())}
        b = budget[label]
        md.append(f"| {label} | {b['runs']} | {b['frames']:.0f} | {b['train_s']:.1f} | "
                  f"{b['fps']:.0f} | {b['eval_s']:.1f} |")
    total_train = sum(r["train_s"] for r in results)
    total_eval = sum(r["eval_s"] for r in results) + sum(a["eval_s"] for a in analytic.values())
    md += ["", f"Total: training {total_train / 60:.1f} min, evaluation {total_eval / 60:.1f} min "
           f"(learned and analytic) over {len(results)} runs; this invocation took "
           f"{invocation['wall_s'] / 60:.1f} min with {invocation['workers']} worker "
           f"process(es) ({invocation['trained']} runs trained, "
           f"{invocation['evaluated']} re-evaluated, {invocation['skipped']} skipped, "
           f"{invocation['failed']} failed).", ""]
    if invocation.get("pending"):
        md += [f"**The card is partial: {len(invocation['pending'])} of "
               f"{len(invocation['pending']) + len(results) + len(failed)} runs are not trained "
               "yet** (written with `--no-train`; the same command without it trains them):", "",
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
    for sc in scenarios:
        an = analytic[sc]
        rows = []
        for ev in an["policies"].values():
            rows += ev["episodes"][str(n0)]
        rs = [r for r in results if r["scenario"] == sc]
        for label in labels:
            for r in sorted((r for r in rs if r["label"] == label), key=lambda r: r["seed"]):
                rows.append(_seed_mean(label, r["seed"], r["episodes"][str(n0)]))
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
        if best and abs(denom) > 1e-9:
            for rec in rows:
                if rec["policy"] in labels or rec["policy"] == "zero":
                    scores.setdefault(rec["policy"], []).append(safe_score(
                        (rec["return"] - ref["random"]) / denom, rec.get("cost"), laws[best]))
            per_task[sc] = scores
        # curves, trajectories
        curves = {lab + (" (training returns)" if lab.startswith("sb3_") else ""):
                  [(r["curve"]["frames"], r["curve"]["return"]) for r in rs if r["label"] == lab]
                  for lab in labels}
        curves = {k: v for k, v in curves.items() if v}
        f_curves = card_plots.curves(plots / f"{sc}_curves.png", sc, curves, ref)
        f_traj = _trajectory_plot(sc, args, out, rs, labels, plots)
        md += [f"### {sc}", "", table, "",
               f"Best analytic law: **{best}**." if best else "No analytic law applies.", "",
               f"![{sc} curves](plots/{f_curves.name})", "",
               f"![{sc} trajectories](plots/{f_traj.name})", ""]
        card["scenarios"][sc] = {"summary": summary, "laws": an["laws"], "best_law": best,
                                 "normalised_return": scores,
                                 "starts": {name: ev["starts"] for name, ev in
                                            an["policies"].items()}}

    # aggregate score --------------------------------------------------------------------------
    agg = _aggregate(per_task, [*labels, "zero"], np.random.default_rng(0))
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
                  scenarios[0], {}).get("summary", [])) else ""),
           "", "| algorithm/model | score | 95 % interval | " +
           " | ".join(per_task) + " |", "|---|---:|---:|" + "---:|" * len(per_task)]
    for label, s in agg.items():
        cells = [_fmt(float(np.mean(per_task[t][label]))) if per_task[t].get(label) else "–"
                 for t in per_task]
        md.append(f"| {label} | {_fmt(s['mean'])} | [{_fmt(s['low'])}, {_fmt(s['high'])}] | "
                  + " | ".join(cells) + " |")
    if agg:
        f_agg = card_plots.aggregate(plots / "aggregate_score.png", agg)
        md += ["", f"![aggregate score](plots/{f_agg.name})"]
    md.append("")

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
        for r in sorted((r for r in results if r["scenario"] == sc),
                        key=lambda r: (labels.index(r["label"]), r["seed"])):
            for n, eps in r["episodes"].items():
                rows.append(_seed_mean(r["label"], r["seed"], eps, int(n)))
            for n, why in r["not_applicable"].items():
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

    # summary (placed after the budget) ----------------------------------------------------------
    at = md.index(f"## Results at n = {n0}")
    md[at:at] = _headline(card, scenarios) + _summary_tables(card, scenarios, labels, ns, n0)

    md += ["## Files", "",
           "`card.json` (every number above, every episode, the config), `marl_eval/*.json` "
           "(BenchMARL's marl-eval output per run; `all.json` merged), `plots/*.png`, "
           "`runs/<scenario>__<algorithm>_<model>__<seed>/` (result, weights, logs). See "
           "`python -m train.benchmark --help` and the module docstring of `train.benchmark`.", ""]
    for r in results:
        card["runs"].append({k: r[k] for k in ("scenario", "algorithm", "model", "seed", "label",
                                               "frames", "train_s", "eval_s", "episodes",
                                               "starts", "not_applicable", "curve")})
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
            if r["label"] == label and r["seed"] == first:
                name = f"{r['scenario']}__{r['algorithm']}_{r['model']}__{r['seed']}"
                with np.load(out / "runs" / name / "trajectory.npz") as z:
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
