"""Learning curves of ``train.jax_ppo`` runs beside the scenario's reference law, as one PNG.

    python -m train.jax_curves --runs results/jax/runs --scenarios aggregation \
        --out docs/assets/jax_ippo_aggregation_curves.png

For every scenario, a panel: the training-episode return of every seed's run (the runs'
``result.json`` ``curve``: the mean return of the training episodes that ended in each update,
stochastic actions; band: min–max over the seeds, line: their mean, over the updates where
every seed ended an episode), where every run records one the evaluation curve (``eval_curve``:
the deterministic policy after every chunk on the same fixed episodes; mean over the seeds),
the trained policies' deterministic return on their evaluation
episodes (dot: mean over seeds, bar: min–max) and the reference law's return on the same
episodes (``Scenario.REFERENCE_LAW``, evaluated here with ``train.evaluate`` on the runs' own
environment and evaluation seeds; dashed line). The table under the figure, printed, gives the
same numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from train.jax_ppo import MODELS

__all__ = ["load_runs", "main", "plot"]


def load_runs(runs: Path, scenario: str, algorithm: str = "ippo",
              model: str = "mlp") -> list[dict]:
    """The finished runs ``<runs>/<scenario>__jax_<algorithm>_<model>__<seed>/result.json``,
    by seed; a clear error when there are none."""
    found = sorted(runs.glob(f"{scenario}__jax_{algorithm}_{model}__*/result.json"))
    results = [json.loads(p.read_text()) for p in found]
    results = [r for r in results if r.get("scenario") == scenario]
    if not results:
        raise SystemExit(f"--runs {runs}: no finished train.jax_ppo {algorithm} {model} runs of "
                         f"{scenario!r} (folders {scenario}__jax_{algorithm}_{model}__<seed>)")
    return sorted(results, key=lambda r: r["seed"])


def _curves(results: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(agent-steps, returns (seeds, points)) at the updates where every seed ended an
    episode."""
    steps = np.asarray(results[0]["curve"]["agent_steps"], float)
    ret = np.array([[np.nan if v is None else v for v in r["curve"]["return"]]
                    for r in results], float)
    keep = ~np.isnan(ret).any(axis=0)
    return steps[keep], ret[:, keep]


def _eval_curves(results: list[dict]) -> tuple[np.ndarray, np.ndarray] | None:
    """(agent-steps, returns (seeds, chunks)) of the runs' evaluation curves, or None where a
    run has none (trained with ``--curve-episodes 0``, or before the option)."""
    if not all(r.get("eval_curve") for r in results):
        return None
    return (np.asarray(results[0]["eval_curve"]["agent_steps"], float),
            np.array([r["eval_curve"]["return"] for r in results], float))


def _eval_returns(result: dict) -> list[float]:
    rows = result["episodes"][str(result["task_kwargs"]["n_agents"])]
    return [row["return"] for row in rows]


def _law_returns(scenario: str, results: list[dict]) -> tuple[str, list[float]]:
    """The reference law's returns on the runs' evaluation episodes (same env, same seeds)."""
    from swarm_marl.scenarios import get_scenario
    from train.evaluate import evaluate

    law = get_scenario(scenario).REFERENCE_LAW
    first = results[0]
    n = str(first["task_kwargs"]["n_agents"])
    seeds = [row["seed"] for row in first["episodes"][n]]
    rows = evaluate(scenario, [law], seeds, dict(first["env_kwargs"][n]), False)
    return law, [row["return"] for row in rows]


def plot(panels: list[dict], out: Path) -> Path:
    """Draw ``panels`` (one per scenario: ``scenario``, ``steps``, ``curves``, ``final``,
    ``law``, ``law_returns``) side by side and write ``out`` atomically."""
    from train.benchmark.plots import new_figure, save_png

    fig = new_figure((5.6 * len(panels), 3.8))
    for i, p in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        x = p["steps"] / 1e6
        ax.fill_between(x, p["curves"].min(0), p["curves"].max(0), alpha=0.25, color="C0",
                        label=f"min–max over {len(p['curves'])} seeds")
        ax.plot(x, p["curves"].mean(0), color="C0",
                label="mean (training episodes, stochastic)")
        if p.get("eval_curves") is not None:
            xs, ys = p["eval_curves"]
            ax.plot(xs / 1e6, ys.mean(0), color="C1", marker=".",
                    label="mean (evaluation curve, deterministic, fixed episodes)")
        ax.axhline(np.mean(p["law_returns"]), color="k", ls="--",
                   label=f"{p['law']} (evaluation episodes)")
        final = np.asarray(p["final"])
        xe = p["agent_steps"] / 1e6
        ax.errorbar([xe], [final.mean()], yerr=[[final.mean() - final.min()],
                                                [final.max() - final.mean()]],
                    fmt="o", color="C2", label="trained policies, deterministic (evaluation)")
        ax.set_title(p["scenario"])
        ax.set_xlabel("agent-steps per seed (millions)")
        ax.set_ylabel("episode return (mean over robots)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    return save_png(fig, out)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(prog="python -m train.jax_curves",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default="results/jax/runs", help="folder of the run folders")
    ap.add_argument("--scenarios", default="aggregation", help="comma list, one panel each")
    ap.add_argument("--algorithm", default="ippo", choices=("ippo", "mappo"))
    ap.add_argument("--model", default="mlp", choices=MODELS,
                    help="train.jax_ppo --model of the runs")
    ap.add_argument("--out", default="docs/assets/jax_ippo_aggregation_curves.png")
    args = ap.parse_args(argv)
    panels = []
    for scenario in [s for s in args.scenarios.split(",") if s]:
        results = load_runs(Path(args.runs), scenario, args.algorithm, args.model)
        steps, curves = _curves(results)
        law, law_returns = _law_returns(scenario, results)
        final = [float(np.mean(_eval_returns(r))) for r in results]
        panels.append({"scenario": scenario, "steps": steps, "curves": curves, "final": final,
                       "eval_curves": _eval_curves(results),
                       "law": law, "law_returns": law_returns,
                       "agent_steps": results[0]["agent_steps"]})
        print(f"{scenario}: {len(results)} seeds x {results[0]['agent_steps']} agent-steps; "
              f"trained (deterministic, evaluation episodes) {np.mean(final):.1f} "
              f"[{min(final):.1f}, {max(final):.1f}] over seeds; {law} "
              f"{np.mean(law_returns):.1f}; last training return {curves[:, -1].mean():.1f}")
    path = plot(panels, Path(args.out))
    print(f"wrote {path}", file=sys.stderr)
    return panels


if __name__ == "__main__":
    main()
