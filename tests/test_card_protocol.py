"""The card's evaluation protocol section (issue 22), on a card written from fabricated results.

No training: :func:`train.benchmark.card._write_card` is handed run results made up so that every
number of the protocol can be computed by hand. Two tasks (``aggregation``, ``rendezvous``); on
each, ``random`` returns -100 and the task's reference law 0, so a run's normalised score is
``(R + 100) / 100``. The cells: ``mappo/mlp`` and ``ippo/mlp`` (3 seeds, configured),
``jax_ippo/mlp`` (10 seeds on aggregation, 9 on rendezvous: not in the configured cells, and
its tasks have different numbers of seeds; trained as JAX cells are, several seeds in one
program) and ``mappo/mlp+nocomm`` (rendezvous only: the no-communication ablation, nested in the
``mappo/mlp`` runs as ``result["nocomm"]``, as the card's runs carry it).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import swarm_marl
from train.benchmark import card as C
from train.benchmark import protocol as P
from train.benchmark.config import NOCOMM, Args, _resolve, env_name

TASKS = ["aggregation", "rendezvous"]
N = 4  # the quick card's robots
FRAMES = list(range(0, 101, 10))

#: (label, task) -> one (return, cost) per seed; score = (return + 100) / 100 (the ``+nocomm``
#: rows: the same seeds of their cell, evaluated without messages)
RUNS: dict[tuple[str, str], list[tuple[float, float]]] = {
    ("mappo/mlp", "aggregation"): [(-80, 0), (-60, 0), (-40, 0)],         # 0.2, 0.4, 0.6
    ("mappo/mlp", "rendezvous"): [(-70, 0), (-30, 0), (-10, 0)],          # 0.3, 0.7, 0.9
    # 1.2 with cost on a task the law solves at zero cost: capped at 1; 1.2 without cost: kept
    ("ippo/mlp", "aggregation"): [(20, 5), (20, 0), (0, 0)],              # 1.0, 1.2, 1.0
    ("ippo/mlp", "rendezvous"): [(-50, 0)] * 3,                           # 0.5 x 3
    ("jax_ippo/mlp", "aggregation"): [(-100 + 10 * i, 0) for i in range(10)],  # 0, 0.1, ..., 0.9
    ("jax_ippo/mlp", "rendezvous"): [(-50, 0)] * 9,                       # 0.5 x 9
    ("mappo/mlp+nocomm", "rendezvous"): [(-80, 0), (-70, 0), (-20, 0)],   # 0.2, 0.3, 0.8
}


def _curve(label: str) -> dict:
    if label == "mappo/mlp":  # rises all along: +0.5 per frame, +10 over the last 20 frames
        return {"frames": FRAMES, "return": [-100 + 0.5 * f for f in FRAMES]}
    if label == "ippo/mlp":  # rises until 80 % of training, flat after
        return {"frames": FRAMES, "return": [-100 + min(f, 80) for f in FRAMES]}
    if label == "jax_ippo/mlp":  # training episodes; updates where none ended are None
        return {"frames": FRAMES, "return": [None if i % 3 == 1 else -50.0 for i in range(11)],
                "kind": "training episodes (stochastic actions)"}
    return {}  # an evaluation-only cell has no curve


def _eval_curve(label: str, task: str) -> dict:
    """train.jax_ppo's evaluation curve (deterministic policy after every chunk), recorded
    beside the training curve: the card judges and draws it instead. Here on rendezvous only,
    rising +0.3 per frame (+6 over the last 20 frames: 6 % of the gap, flagged) where the
    training episodes are flat."""
    if (label, task) == ("jax_ippo/mlp", "rendezvous"):
        return {"frames": FRAMES, "return": [-80 + 0.3 * f for f in FRAMES],
                "success": [0.0] * len(FRAMES), "cost": [0.0] * len(FRAMES),
                "kind": "evaluation: the deterministic policy (clipped mean) after every chunk"}
    return {}


def _episodes(policy: str, ret: float, cost: float, k: int = 2) -> list[dict]:
    return [{"policy": policy, "seed": 1000 + i, "return": float(ret), "cost": float(cost),
             "success": float(cost == 0 and ret >= 0)} for i in range(k)]


def _analytic(args: Args, task: str) -> dict:
    law = swarm_marl.get_scenario(env_name(args, task)).REFERENCE_LAW
    policies = {}
    for name, ret, success in ((law, 0.0, 1.0), ("random", -100.0, 0.0), ("zero", -90.0, 0.0)):
        eps = [{"policy": name, "seed": 1000 + i, "return": ret, "cost": 0.0, "success": success}
               for i in range(4)]
        policies[name] = {"episodes": {str(N): eps}, "starts": {str(N): {}}}
    return {"policies": policies, "laws": [law], "eval_s": 0.0}


#: the fabricated runs' update budgets (config.update_budget's keys that the card shows)
BUDGET = {"mappo": (0.025, 400.0), "ippo": (0.025, 400.0), "jax_ippo": (0.125, 32.0)}
#: the JAX cell's programs' wall time per task (every seed of the task in one program)
PROGRAM_S = {"aggregation": 50.0, "rendezvous": 90.0}


def _results(out: Path) -> list[dict]:
    results = []
    for (label, task), runs in RUNS.items():
        if label.endswith(NOCOMM):
            continue
        algorithm, model = label.split("/")
        for seed, (ret, cost) in enumerate(runs):
            name = f"{task}__{algorithm}_{model}__{seed}"
            (out / "runs" / name).mkdir(parents=True, exist_ok=True)
            np.savez(out / "runs" / name / "trajectory.npz",
                     positions=np.random.default_rng(seed).normal(size=(11, N, 2)))
            steps, batch = BUDGET[algorithm]
            r = {"scenario": task, "algorithm": algorithm, "model": model, "seed": seed,
                 "label": label, "frames": 100, "train_s": 1.0, "eval_s": 1.0,
                 "episodes": {str(N): _episodes(label, ret, cost)}, "not_applicable": {},
                 "update_budget": {"grad_steps_per_frame": steps, "frames_per_grad_step": batch,
                                   "agent_steps_per_grad_step": batch * N}}
            if _curve(label):
                r["curve"] = _curve(label)
            if _eval_curve(label, task):
                r["eval_curve"] = _eval_curve(label, task)
            if algorithm.startswith("jax_"):
                r.update(program_wall_s=PROGRAM_S[task], trained_with_seeds=list(range(len(runs))))
            results.append(r)
    for (label, task), runs in RUNS.items():  # the ablation: inside its cell's runs
        if not label.endswith(NOCOMM):
            continue
        for seed, (ret, cost) in enumerate(runs):
            run = next(r for r in results if (r["label"], r["scenario"], r["seed"]) ==
                       (label.removesuffix(NOCOMM), task, seed))
            run["nocomm"] = {"label": label, "episodes": {str(N): _episodes(label, ret, cost)},
                             "starts": {str(N): {}}, "start_positions": {str(N): {}},
                             "env_kwargs": {str(N): {}}}
            run["nocomm_eval_s"] = 0.5
    return results


@pytest.fixture(scope="module")
def card(tmp_path_factory):
    out = tmp_path_factory.mktemp("card")
    args = _resolve(Args(quick=True, out=str(out), scenarios=",".join(TASKS),
                         algorithms="mappo,ippo", models="mlp", seeds="3"))
    analytic = {t: _analytic(args, t) for t in TASKS}
    for t in TASKS:
        (out / "runs" / f"{t}__analytic").mkdir(parents=True)
        (out / "runs" / f"{t}__analytic" / "result.json").write_text(
            json.dumps({"laws": analytic[t]["laws"]}))
    results = _results(out)
    invocation = {"wall_s": 0.0, "workers": 1, "trained": 0, "evaluated": 0,
                  "skipped": len(results), "failed": 0, "pending": []}
    C._write_card(args, out, results, analytic, invocation, [])
    return out, json.loads((out / "card.json").read_text()), (out / "card.md").read_text()


def _section(md: str, head: str) -> str:
    return md.split(head + "\n", 1)[1].split("\n#", 1)[0]


def _row(table: str, cell: str) -> list[str]:
    line = next(x for x in table.splitlines() if x.startswith(f"| {cell} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_the_protocol_section_and_its_plots_are_written(card):
    out, data, md = card
    assert "## Evaluation protocol" in md and "### Over tasks" in md
    for t in TASKS:
        assert f"### Per task: {t}" in md
    for name in ("performance_profiles", "probability_of_improvement"):
        png = out / "plots" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
        assert f"(plots/{name}.png)" in md
    # every cell, the configured ones and those only the results name, has its row; the
    # ablation's rows (one task) are not aggregated over tasks
    over = _section(md, "### Over tasks")
    for cell in ("mappo/mlp", "ippo/mlp", "jax_ippo/mlp", "zero"):
        assert f"| {cell} |" in over, cell
    assert "+nocomm" not in over
    assert set(data["protocol"]["cells"]) == {"mappo/mlp", "ippo/mlp", "jax_ippo/mlp", "zero"}
    assert set(data["protocol"]["ablation_cells"]) == {"mappo/mlp+nocomm"}


def test_iqm_and_mean_are_the_hand_computed_ones(card):
    _, data, md = card
    cells = data["protocol"]["cells"]
    # mappo/mlp: scores 0.2, 0.4, 0.6 and 0.3, 0.7, 0.9; the IQM of the six drops one per end
    assert cells["mappo/mlp"]["iqm"] == pytest.approx((0.3 + 0.4 + 0.6 + 0.7) / 4)
    assert cells["mappo/mlp"]["mean"] == pytest.approx((0.4 + 1.9 / 3) / 2)
    assert cells["mappo/mlp"]["per_task"]["aggregation"]["iqm"] == pytest.approx(0.4)
    assert cells["mappo/mlp"]["per_task"]["rendezvous"]["iqm"] == pytest.approx(1.9 / 3)
    row = _row(_section(md, "### Over tasks"), "mappo/mlp")
    assert (row[1], row[2], row[4]) == ("3 × 2", "0.5", C._fmt((0.4 + 1.9 / 3) / 2))
    low, high = cells["mappo/mlp"]["low"], cells["mappo/mlp"]["high"]
    assert 0.2 <= low <= 0.5 <= high <= 0.9
    # ippo/mlp: the run that paid cost scores 1 (capped), the safe one keeps its 1.2
    assert sorted(data["scenarios"]["aggregation"]["normalised_return"]["ippo/mlp"]) == \
        pytest.approx([1.0, 1.0, 1.2])
    assert cells["ippo/mlp"]["per_task"]["aggregation"]["mean"] == pytest.approx(3.2 / 3)
    # the aggregate score's mean is the protocol's mean
    assert data["aggregate"]["scores"]["mappo/mlp"]["mean"] == \
        pytest.approx(cells["mappo/mlp"]["mean"])


def test_cells_with_other_seed_counts_and_missing_tasks(card):
    _, data, md = card
    cells = data["protocol"]["cells"]
    jax = cells["jax_ippo/mlp"]
    assert jax["runs"] == {"aggregation": 10, "rendezvous": 9}
    # 19 pooled scores, 4 cut per end: 0.4 and ten times 0.5 remain
    assert jax["iqm"] == pytest.approx((0.4 + 10 * 0.5) / 11)
    assert jax["mean"] == pytest.approx((0.45 + 0.5) / 2)  # each task counts once
    assert jax["per_task"]["aggregation"]["iqm"] == pytest.approx(0.45)  # 0.2 .. 0.7
    over = _section(md, "### Over tasks")
    assert _row(over, "jax_ippo/mlp")[1] == "9–10 × 2"
    assert "`jax_ippo/mlp`: seeds per task aggregation 10, rendezvous 9." in md
    # the ablation's cell: in its task's table only, with its own intervals
    nocomm = data["protocol"]["ablation_cells"]["mappo/mlp+nocomm"]["per_task"]
    assert set(nocomm) == {"rendezvous"}
    assert nocomm["rendezvous"]["iqm"] == pytest.approx(1.3 / 3)  # 0.2, 0.3, 0.8
    assert nocomm["rendezvous"]["runs"] == 3
    assert "mappo/mlp+nocomm" not in _section(md, "### Per task: aggregation")
    row = _row(_section(md, "### Per task: rendezvous"), "mappo/mlp+nocomm")
    assert row[1:3] == ["3", C._fmt(1.3 / 3)]
    assert "The `+nocomm` rows (the no-communication ablation: rendezvous only)" in md
    # nor in the aggregate score, which says so
    agg = _section(md, "## Aggregate score")
    assert "+nocomm |" not in agg and "are not aggregated" in agg
    assert set(data["aggregate"]["scores"]) == {"mappo/mlp", "ippo/mlp", "jax_ippo/mlp", "zero"}


def test_probability_of_improvement_against_the_best_other_cell(card):
    _, data, md = card
    versus = data["protocol"]["versus_best_other"]
    # over both tasks: ippo/mlp has the highest IQM (0.75), then mappo/mlp (0.5), then the JAX
    # cell (0.49); the ablation's cell is nobody's rival and has none
    assert set(versus) == {"mappo/mlp", "ippo/mlp", "jax_ippo/mlp"}
    assert versus["mappo/mlp"]["vs"] == "ippo/mlp"
    assert versus["ippo/mlp"]["vs"] == "mappo/mlp"
    assert versus["jax_ippo/mlp"]["vs"] == "ippo/mlp"
    m = data["protocol"]["improvement_matrix"]
    assert m["mappo/mlp"]["ippo/mlp"] + m["ippo/mlp"]["mappo/mlp"] == pytest.approx(1.0)
    assert set(m) == set(versus) and all("+nocomm" not in y for x in m for y in m[x])
    row = _row(_section(md, "### Over tasks"), "jax_ippo/mlp")
    assert row[8] == "ippo/mlp"


def test_learned_communication_against_no_messages_and_the_law(card):
    _, data, md = card
    # mappo/mlp on rendezvous: returns -70, -30, -10 with messages, -80, -70, -20 without:
    # paired gains 10, 40, 10 (mean 20, sd 10 sqrt(3)), t(2) interval [-23.0, +63.0]
    e = data["comm_effect"]["rendezvous"]["mappo/mlp"]
    half = 4.302652729749464 * 10 * np.sqrt(3) / np.sqrt(3)
    assert e["gain"]["mean"] == pytest.approx(20.0)
    assert (e["gain"]["low"], e["gain"]["high"]) == pytest.approx((20 - half, 20 + half))
    assert e["verdict"] == "no difference resolved"
    # the law returns 0 on every episode: the gaps are the cell's means, negated
    assert e["gap"]["mean"] == pytest.approx(110 / 3)
    assert e["gap_nocomm"]["mean"] == pytest.approx(170 / 3)
    assert set(data["comm_effect"]) == {"rendezvous"}
    assert set(data["comm_effect"]["rendezvous"]) == {"mappo/mlp"}  # the cell with an ablation
    part = _section(md, "### Learned communication")
    assert "On `rendezvous`:" in part
    line = next(x for x in part.splitlines() if x.startswith("* mappo/mlp:"))
    assert line.startswith("* mappo/mlp: no difference resolved: +20 [-23, +63] return")
    assert "(3 seeds, paired)" in line and "+36.7" in line and "+56.7" in line


def test_the_budget_states_every_cells_update_budget_and_jax_program_time(card):
    _, data, md = card
    budget = _section(md, "## Budget")
    head = next(x for x in budget.splitlines() if x.startswith("| algorithm/model |"))
    assert [c.strip() for c in head.strip("|").split("|")][3:6] == [
        "grad steps per frame", "minibatch", "train s per run"]
    assert _row(budget, "mappo/mlp")[1:5] == ["6", "100", "0.025", f"400 ({400 * N})"]
    # the JAX cell: each program's wall time over the seeds it trained (50 s / 10, 90 s / 9)
    jax = _row(budget, "jax_ippo/mlp")
    assert jax[1:5] == ["19", "100", "0.125", f"32 ({32 * N})"]
    assert jax[5] == f"{(50 + 90) / 19:.1f}"
    assert data["budget"]["per_algorithm_model"]["jax_ippo/mlp"]["train_s"] == \
        pytest.approx(140 / 19)
    assert "train.jax_ppo program's wall time" in budget
    # the ablation trains nothing: no row of its own
    assert "+nocomm |" not in budget and "The `+nocomm` rows train nothing" in budget
    # card.json: every run's update budget, and its ablation nested in it
    for r in data["runs"]:
        assert r["update_budget"]["grad_steps_per_frame"] == BUDGET[r["algorithm"]][0]
        assert ("nocomm" in r) == (r["label"] == "mappo/mlp" and r["scenario"] == "rendezvous")
    assert len(data["runs"]) == sum(len(v) for k, v in RUNS.items() if NOCOMM not in k[0])


def test_the_plateau_figure_per_cell_and_task(card):
    _, data, md = card
    flat = data["protocol"]["plateau"]["cells"]
    # mappo/mlp rises 10 over the last 20 frames of 100: 10 % of the gap of 100, flagged
    assert flat["mappo/mlp"]["aggregation"]["fraction"] == pytest.approx(0.10)
    assert flat["mappo/mlp"]["aggregation"]["flag"]
    # ippo/mlp stops rising at 80 % of training; the JAX cell is flat (its None points left out)
    assert flat["ippo/mlp"]["rendezvous"]["fraction"] == pytest.approx(0.0, abs=1e-12)
    assert not flat["ippo/mlp"]["rendezvous"]["flag"]
    assert flat["jax_ippo/mlp"]["aggregation"]["fraction"] == pytest.approx(0.0, abs=1e-12)
    assert flat["jax_ippo/mlp"]["aggregation"]["curve"] == "training"
    # where a JAX run records its evaluation curve, that curve is judged, not the training one
    assert flat["jax_ippo/mlp"]["rendezvous"]["fraction"] == pytest.approx(0.06)
    assert flat["jax_ippo/mlp"]["rendezvous"]["curve"] == "evaluation"
    assert flat["jax_ippo/mlp"]["rendezvous"]["flag"]
    assert "mappo/mlp+nocomm" not in flat  # no curve
    table = _section(md, "### Plateau: the last 20 % of training")
    assert _row(table, "mappo/mlp")[1:] == ["evaluation", "**+10.0 %**", "**+10.0 %**"]
    assert _row(table, "jax_ippo/mlp")[1:] == ["evaluation, *training*", "+0.0 %", "**+6.0 %**"]
    assert ("Still learning (≥ 5 %): mappo/mlp on aggregation, mappo/mlp on rendezvous, "
            "jax_ippo/mlp on rendezvous.") in md


def test_card_json_holds_every_runs_success_cost_return_and_curve(card):
    _, data, _ = card
    for (label, task), runs in RUNS.items():
        recs = data["scenarios"][task]["per_seed"][label]
        assert [r["seed"] for r in recs] == list(range(len(runs)))
        for rec, (ret, cost) in zip(recs, runs):
            assert rec["return"] == ret and rec["cost"] == cost
            assert rec["success"] == float(cost == 0 and ret >= 0)
            assert rec["normalised_return"] == pytest.approx(
                min((ret + 100) / 100, 1.0) if cost else (ret + 100) / 100)
            assert rec["curve"] == (_eval_curve(label, task) or _curve(label) or None)
    # the keys the committed card's readers use are still there
    assert {"summary", "laws", "best_law", "normalised_return", "starts", "scale"} <= \
        set(data["scenarios"]["aggregation"])
    assert {"scores", "tasks", "definition"} <= set(data["aggregate"])


def test_success_and_cost_beside_return_in_every_table(card):
    _, _, md = card
    agg = _section(md, "## Aggregate score")
    assert "| algorithm/model | score | 95 % interval | success | cost |" in agg
    # ippo/mlp: success 2/3 and cost 5/3 on aggregation, 0 and 0 on rendezvous
    assert _row(agg, "ippo/mlp")[3:5] == [C._fmt(1 / 3), C._fmt(5 / 6)]
    summary = _section(md, "## Summary")
    assert "| success · cost | aggregation | rendezvous |" in summary
    assert _row(summary.split("| success · cost |")[1], "ippo/mlp")[1:] == \
        [f"{C._fmt(2 / 3)} · {C._fmt(5 / 3)}", "0 · 0"]
    for t in TASKS:
        per_task = _section(md, f"### Per task: {t}")
        assert "| success | cost | return |" in per_task
    head = md.split("## Headline: success, cost, return", 1)[1].split("## Summary", 1)[0]
    assert head.count("| rank | policy | success | cost | return |") == len(TASKS)


def test_tail_improvement_known_answers():
    x = np.arange(0, 101, 10.0)
    assert P.tail_improvement(x, 3 + 2 * x) == pytest.approx(40.0)  # slope 2 over 20 frames
    # three points only: the window starts with the curve interpolated at 80 (6), then 100 (10)
    assert P.tail_improvement([0, 50, 100], [0, 0, 10]) == pytest.approx(4.0)
    assert P.tail_improvement(x, [None if i % 2 else 5.0 for i in range(11)]) == 0.0
    assert np.isnan(P.tail_improvement([10], [1.0]))
    with pytest.raises(ValueError, match="tail"):
        P.tail_improvement(x, x, tail=1.0)
