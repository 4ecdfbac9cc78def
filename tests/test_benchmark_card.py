"""The benchmark card (train.benchmark) end to end on its --quick budget.

One quick card (4 scenarios × MAPPO/IPPO/MASAC × MLP/GNN + SB3 PPO, 2 seeds, 4 robots; no JAX
seeds; on rendezvous every learned run also without messages, ``+nocomm``) is run once per module
in two worker processes (about a minute on 2 cores); the tests read its outputs, rerun it, check
that a trained policy is evaluated on the same seeded starts as the analytic laws, and that runs
trained in this process give what the workers gave.
"""

from __future__ import annotations

import json
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl")
pytest.importorskip("torch_geometric")

from train import benchmark as bm  # noqa: E402

SCENARIOS = list(bm.SCENARIOS)
BENCHMARL = [(a, m) for a in ("mappo", "ippo", "masac") for m in bm.MODELS]
CELLS = BENCHMARL + [("sb3_ppo", "mlp")]
SEEDS = bm._seeds(bm.QUICK["seeds"])
#: the scenarios with a message channel: their learned cells also have ``<cell>+nocomm`` rows
COMM = ["rendezvous"]


@pytest.fixture(scope="module")
def card(tmp_path_factory):
    out = tmp_path_factory.mktemp("card")
    # two worker processes (the default on 2 cores; explicit so that every machine tests them)
    result = bm.main(["--quick", "--out", str(out), "--quiet", "--jobs", "2"])
    return out, result


def _runs(out: Path) -> dict[tuple, dict]:
    data = json.loads((out / "card.json").read_text())
    return {(r["scenario"], r["algorithm"], r["model"], r["seed"]): r for r in data["runs"]}


def test_outputs_cover_every_cell(card):
    out, result = card
    assert result["counts"] == {"trained": len(SCENARIOS) * len(CELLS) * len(SEEDS),
                                "evaluated": 0, "skipped": 0, "failed": 0}
    md = (out / "card.md").read_text()
    data = json.loads((out / "card.json").read_text())
    runs = _runs(out)
    for sc in SCENARIOS:
        section = md.split(f"### {sc}\n", 1)[1].split("### ", 1)[0]
        for algo, model in CELLS:
            assert f"| {algo}/{model} |" in section, (sc, algo, model)
            # the no-communication ablation's row: on the scenario with messages, nowhere else
            assert (f"| {algo}/{model}+nocomm |" in section) == (sc in COMM), (sc, algo, model)
            for seed in SEEDS:
                assert (sc, algo, model, seed) in runs
                assert ("nocomm" in runs[(sc, algo, model, seed)]) == (sc in COMM)
        assert "| random |" in section and "| zero |" in section
        labels = {rec["policy"] for rec in data["scenarios"][sc]["summary"]}
        assert {f"{a}/{m}" for a, m in CELLS} | {"random", "zero"} <= labels
        assert {p for p in labels if p.endswith("+nocomm")} == \
            ({f"{a}/{m}+nocomm" for a, m in CELLS} if sc in COMM else set())
        assert data["scenarios"][sc]["best_law"] not in bm.REFERENCES
        assert data["scenarios"][sc]["best_law"] in data["scenarios"][sc]["laws"]
        for kind in ("curves", "trajectories", "scale"):
            png = out / "plots" / f"{sc}_{kind}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
    assert (out / "plots" / "aggregate_score.png").stat().st_size > 1000
    # the ablation exists on one task: not in the aggregates over tasks
    assert set(data["aggregate"]["scores"]) == {f"{a}/{m}" for a, m in CELLS} | {"zero"}
    assert set(data["protocol"]["cells"]) == {f"{a}/{m}" for a, m in CELLS} | {"zero"}
    assert set(data["protocol"]["ablation_cells"]) == {f"{a}/{m}+nocomm" for a, m in CELLS}
    assert "## Budget" in md and "## Aggregate score" in md and "## Scale generalization" in md
    assert f"Training seeds {', '.join(map(str, SEEDS))} (`--seeds`; no JAX cells: " \
        "`--jax-seeds 0`);" in md
    # the MLP-only algorithms have no GNN row; the JAX cells none without --jax-seeds
    assert "sb3_ppo/gnn" not in md and "jax_" not in md
    # learned communication: one line per learned cell, with messages vs without
    part = md.split("### Learned communication\n", 1)[1].split("## ", 1)[0]
    assert set(data["comm_effect"]) == set(COMM)
    for algo, model in CELLS:
        line = next(x for x in part.splitlines() if x.startswith(f"* {algo}/{model}: "))
        assert "with messages over without" in line and "consensus_rendezvous" in line
    # the budget: every cell's gradient steps per frame and minibatch, from its options
    args = bm._resolve(bm.Args(quick=True))
    budget = md.split("## Budget\n", 1)[1].split("## ", 1)[0]
    for algo, model in CELLS:
        ub = bm.update_budget(args, algo)
        row = next(x for x in budget.splitlines() if x.startswith(f"| {algo}/{model} |"))
        assert row.split(" | ")[3:5] == [bm._fmt(ub["grad_steps_per_frame"]),
                                         f"{ub['frames_per_grad_step']:g} "
                                         f"({ub['agent_steps_per_grad_step']:g})"], row
        for sc in SCENARIOS:
            assert runs[(sc, algo, model, SEEDS[0])]["update_budget"] == ub
    assert "+nocomm |" not in budget
    # the summary: one row per policy, one column per scenario, the tables' numbers
    summary = md.split("## Summary\n", 1)[1].split("## Results", 1)[0]
    first, scale = summary.split("| policy |")[1:3]
    assert first.splitlines()[0].split("|")[:-1] == [f" {sc} " for sc in SCENARIOS]
    for sc_i, sc in enumerate(SCENARIOS):
        for rec in data["scenarios"][sc]["summary"]:
            row = next(r for r in first.splitlines() if r.startswith(f"| {rec['policy']} |"))
            assert row.split(" | ")[sc_i + 1].strip(" |") == \
                f"{bm._fmt(rec['return'])} ± {bm._fmt(rec['return_ci95'])}"
    ns = bm._scale_ns(bm._resolve(bm.Args(quick=True)))
    row = next(r for r in scale.splitlines() if r.startswith("| mappo/mlp |"))
    assert row.split(" | ")[1].count(" / ") == len(ns) - 1
    # marl-eval: one file per BenchMARL run, and all of them merged
    merged = json.loads((out / "marl_eval" / "all.json").read_text())["swarm_marl"]
    for sc in SCENARIOS:
        for algo, model in BENCHMARL:
            for seed in SEEDS:
                one = json.loads((out / "marl_eval" / f"{sc}__{algo}_{model}__{seed}.json").read_text())
                run = one["swarm_marl"][sc][f"{algo}_{model}"][f"seed_{seed}"]
                assert any(k.startswith("step_") for k in run)
                assert f"seed_{seed}" in merged[sc][f"{algo}_{model}"]


def test_every_algorithm_trains_on_every_scenario(card):
    out, _ = card
    runs = _runs(out)
    n = bm.QUICK["n_agents"]
    for sc in SCENARIOS:
        for algo, model in CELLS:
            for seed in SEEDS:
                r = runs[(sc, algo, model, seed)]
                assert r["frames"] >= bm.QUICK["frames"] and r["train_s"] > 0
                assert r["curve"]["frames"] and all(map(math.isfinite, r["curve"]["return"]))
                episodes = r["episodes"][str(n)]
                assert len(episodes) == bm.QUICK["eval_episodes"]
                for ep in episodes:
                    assert all(math.isfinite(v) for k, v in ep.items() if k != "policy"), ep
                assert (out / "runs" / f"{sc}__{algo}_{model}__{seed}" / "result.json").exists()


def test_trained_policies_play_the_analytic_laws_seeded_starts(card):
    out, _ = card
    data = json.loads((out / "card.json").read_text())
    runs = _runs(out)
    n = str(bm.QUICK["n_agents"])
    for sc in SCENARIOS:
        analytic = data["analytic"][sc]["policies"]
        starts = analytic["random"]["starts"][n]
        assert len(starts) == bm.QUICK["eval_episodes"]
        assert len(set(starts.values())) == len(starts)  # seeds give different starts
        for law, ev in analytic.items():
            assert ev["starts"][n] == starts, (sc, law)
        for (s, _, _, _), r in runs.items():
            if s == sc:
                assert r["starts"][n] == starts, (sc, r["label"])
                if "nocomm" in r:  # the ablation: the same episodes, at the training n
                    assert r["nocomm"]["starts"] == {n: starts}, (sc, r["label"])
                # at every other n too, where the policy can act
                for m, digests in r["starts"].items():
                    assert digests == analytic["random"]["starts"][m], (sc, r["label"], m)


def test_rerun_skips_finished_runs(card):
    out, _ = card
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/result.json")}
    again = bm.main(["--quick", "--out", str(out), "--quiet"])
    assert again["counts"] == {"trained": 0, "evaluated": 0, "failed": 0,
                               "skipped": len(stamps) - len(SCENARIOS)}
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert (out / "card.md").exists()


def test_runs_in_this_process_reproduce_the_workers_runs(card, tmp_path):
    out, _ = card
    argv = ["--quick", "--out", str(tmp_path), "--quiet", "--jobs", "1", "--scenarios",
            "path_following", "--algorithms", "ippo,masac,sb3_ppo", "--models", "mlp,gnn",
            "--seeds", "1"]
    res = bm.main(argv)
    assert res["counts"]["trained"] == 5
    ours, theirs = _runs(tmp_path), _runs(out)
    for key, run in ours.items():
        assert run["curve"] == theirs[key]["curve"], key
        assert run["episodes"] == theirs[key]["episodes"], key


def test_jobs_must_not_be_negative():
    with pytest.raises(ValueError, match="--jobs must be >= 0"):
        bm._resolve(bm.Args(jobs=-1))
    assert 1 <= bm._n_workers(bm.Args(jobs=0), 100) <= bm._cpus()
    assert bm._n_workers(bm.Args(jobs=0), 100) == bm._default_jobs()
    assert bm._n_workers(bm.Args(jobs=4), 3) == 3
    assert bm._n_workers(bm.Args(jobs=4), 0) == 1


def test_new_evaluation_settings_reuse_the_weights(card, tmp_path):
    out, _ = card
    copy = tmp_path / "card"
    shutil.copytree(out, copy)
    res = bm.main(["--quick", "--out", str(copy), "--quiet", "--scenarios", "aggregation",
                   "--algorithms", "mappo,sb3_ppo", "--models", "gnn,mlp", "--eval-episodes", "3"])
    assert res["counts"] == {"trained": 0, "evaluated": 6, "skipped": 0, "failed": 0}
    r = _runs(copy)[("aggregation", "mappo", "gnn", 0)]
    assert len(r["episodes"][str(bm.QUICK["n_agents"])]) == 3


def test_no_train_writes_a_partial_card_from_the_finished_runs(card, tmp_path):
    out, _ = card
    copy = tmp_path / "card"
    shutil.copytree(out, copy)
    gone = ["aggregation__mappo_gnn__0", "obstacles__masac_mlp__1"]
    for name in gone:
        shutil.rmtree(copy / "runs" / name)
    res = bm.main(["--quick", "--out", str(copy), "--quiet", "--no-train"])
    assert res["counts"] == {"trained": 0, "evaluated": 0, "failed": 0, "pending": 2,
                             "skipped": len(SCENARIOS) * len(CELLS) * len(SEEDS) - 2}
    assert not any((copy / "runs" / name).exists() for name in gone)  # nothing was trained
    data = json.loads((copy / "card.json").read_text())
    assert data["pending_runs"] == gone
    assert len(data["runs"]) == len(SCENARIOS) * len(CELLS) * len(SEEDS) - 2
    md = (copy / "card.md").read_text()
    assert "The card is partial: 2 of" in md and all(f"`{name}`" in md for name in gone)
    # the cell that lost one of its seeds is still in the table, from the other seed
    assert "mappo/gnn" in md.split("## aggregation")[1].split("## ")[0]


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="flock")
def test_a_run_another_card_is_training_is_left_to_it(card, tmp_path):
    # two card processes on one --out: the one that holds a run's lock trains it, the other
    # leaves it pending instead of training it into the same folder at the same time
    import fcntl

    out, _ = card
    copy = tmp_path / "card"
    shutil.copytree(out, copy)
    name = "aggregation__mappo_gnn__0"
    shutil.rmtree(copy / "runs" / name)
    argv = ["--quick", "--out", str(copy), "--quiet", "--jobs", "1", "--scenarios",
            "aggregation", "--algorithms", "mappo", "--models", "gnn"]
    lock = copy / "runs" / ".locks" / f"{name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # the other card's claim
        res = bm.main(argv)
        assert res["counts"]["busy"] == 1 and res["counts"]["trained"] == 0
        assert not (copy / "runs" / name / "result.json").exists()
        assert json.loads((copy / "card.json").read_text())["pending_runs"] == [name]
        assert "another process on this folder was training them" in (copy / "card.md").read_text()
    res = bm.main(argv)  # the lock is gone with its holder
    assert res["counts"]["trained"] == 1 and "busy" not in res["counts"]
    assert (copy / "runs" / name / "result.json").exists()


def test_policy_wrapper_acts_as_the_benchmarl_policy(tmp_path):
    """The PettingZoo-side wrapper gives the actions BenchMARL's own policy gives on the TorchRL
    env's observation of the same seeded start (MLP and GNN)."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    import swarm_marl

    args = bm._resolve(bm.Args(quick=True))
    kw = bm._train_kwargs(args, "obstacles")
    for model in bm.MODELS:
        with bm._silent():
            exp = bm._experiment("mappo", model, "obstacles", kw, 0, args, tmp_path, args.frames)
            exp.run()
        policy = bm.BenchmarlPolicy("mappo/" + model, "mappo", model, "obstacles", kw,
                                    exp.policy.state_dict(), args)
        td = swarm_marl.torchrl_env("obstacles", num_swarms=1, seed=1000, **kw).reset()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            want = exp.policy(td.clone())["agents", "action"][0].numpy()
        env = swarm_marl.parallel_env("obstacles", **kw)
        obs, _ = env.reset(seed=1000)
        np.testing.assert_array_equal(np.stack([obs[a] for a in env.possible_agents]),
                                      td["agents", "observation"][0].numpy())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            act = policy.build(env, 1000)(obs)
        np.testing.assert_allclose(np.stack([act[a] for a in env.possible_agents]), want,
                                   rtol=0, atol=1e-6)
        # and at twice the robots (same layout): one action per robot, in bounds
        env2 = swarm_marl.parallel_env("obstacles", **{**kw, "n_agents": 2 * kw["n_agents"]})
        obs2, _ = env2.reset(seed=1000)
        act2 = policy.build(env2, 1000)(obs2)
        assert len(act2) == 2 * kw["n_agents"]
        assert all(np.all(np.abs(a) <= 1.0) for a in act2.values())


def test_scale_reason_names_the_fields_that_depend_on_n():
    base = {"n_agents": 10, "max_cycles": 20, "max_neighbors": 9}
    for sc in ("aggregation", "obstacles", "path_following"):
        assert bm.scale_reason(sc, base, 30) is None
    why = bm.scale_reason("rendezvous", base, 30)
    assert "robot_id" in why and "messages" in why and "action" in why
    assert bm.scale_reason("rendezvous", base, 10) is None


def test_quick_keeps_explicit_options():
    args = bm._resolve(bm.parse_args(bm.Args, ["--quick", "--frames", "300", "--seeds", "1"]))
    assert (args.frames, args.seeds, args.n_agents) == (300, "1", bm.QUICK["n_agents"])
    # an option given at its default value is kept too, by the command line as by main()
    argv = ["--quick", "--jax-seeds", bm.Args().jax_seeds, "--n-agents", str(bm.Args().n_agents)]
    args = bm._resolve(bm.parse_args(bm.Args, argv), bm.given_fields(bm.Args, argv))
    assert (args.jax_seeds, args.n_agents) == (bm.Args().jax_seeds, bm.Args().n_agents)
    assert bm.QUICK["jax_seeds"] != bm.Args().jax_seeds and args.frames == bm.QUICK["frames"]
    with pytest.raises(ValueError, match="--algorithms"):
        bm._resolve(bm.Args(algorithms="mappo,qmix"))


def test_a_failed_run_is_reported_and_not_retried(tmp_path, monkeypatch):
    calls = []

    def diverge(job, args, run_dir):
        calls.append(job["name"])
        raise ValueError("actions must be finite; got NaN/inf")

    monkeypatch.setattr(bm, "_train_benchmarl", diverge)  # in this process: --jobs 1
    argv = ["--quick", "--out", str(tmp_path), "--quiet", "--jobs", "1", "--scenarios", "aggregation",
            "--algorithms", "mappo,sb3_ppo", "--models", "mlp", "--seeds", "1"]
    res = bm.main(argv)
    assert res["counts"] == {"trained": 1, "evaluated": 0, "skipped": 0, "failed": 1}
    md = (tmp_path / "card.md").read_text()
    assert "1 runs failed" in md and "aggregation mappo/mlp seed 0: ValueError" in md
    assert "| sb3_ppo/mlp |" in md and "| mappo/mlp |" not in md
    again = bm.main(argv)
    assert again["counts"] == {"trained": 0, "evaluated": 0, "skipped": 2, "failed": 0}
    assert calls == ["aggregation__mappo_mlp__0"]


def test_the_headline_ranks_by_success_then_cost_then_return(card):
    out, _ = card
    md = (out / "card.md").read_text()
    data = json.loads((out / "card.json").read_text())
    head = md.split("## Headline: success, cost, return", 1)[1].split("## Summary", 1)[0]
    for sc in SCENARIOS:
        table = head.split(f"### {sc}\n", 1)[1].split("###", 1)[0]
        ranked = [line.split(" | ")[1] for line in table.splitlines() if line.startswith("| ")
                  and line.split(" | ")[0].strip("| ").isdigit()]
        recs = {rec["policy"]: rec for rec in data["scenarios"][sc]["summary"]}
        assert sorted(ranked) == sorted(recs)
        keys = [bm.card.rank_key(recs[p]) for p in ranked]
        assert keys == sorted(keys)
        assert all("success" in rec and "cost" in rec for rec in recs.values())


def test_a_costly_run_never_outscores_a_safe_law():
    law = {"success": 1.0, "cost": 0.0, "return": -30.0}
    assert bm.card.safe_score(1.7, 12.0, law) == 1.0    # pays cost: capped at the law
    assert bm.card.safe_score(1.7, 0.0, law) == 1.7     # safe: may beat the law
    assert bm.card.safe_score(0.4, 12.0, law) == 0.4
    unsolved = {"success": 0.5, "cost": 0.0, "return": -30.0}
    assert bm.card.safe_score(1.7, 12.0, unsolved) == 1.7
    safe, reckless = {"success": 1.0, "cost": 0.0, "return": -40.0}, \
        {"success": 1.0, "cost": 3.0, "return": 90.0}
    assert bm.card.rank_key(safe) < bm.card.rank_key(reckless)
    assert bm.card.rank_key({"success": 0.9, "cost": 0.0, "return": 0}) < \
        bm.card.rank_key({"success": 0.5, "cost": 0.0, "return": 100})


def test_parity_compares_the_ppo_cells_with_sb3_at_their_own_seeds():
    per_task = {"aggregation": {"sb3_ppo/mlp": [0.9, 0.8, 1.0], "mappo/mlp": [0.6, 0.55, 0.83],
                                "ippo/mlp": [0.93, 0.92, 0.94], "zero": [0.1] * 10},
                "path_following": {"sb3_ppo/mlp": [-0.1, 0.05], "mappo/mlp": [0.3, 0.2]},
                "obstacles": {"mappo/mlp": [0.5]}}  # no SB3 cell: no comparison
    res = bm.card.parity(per_task)
    # a cell's interval is its own: it does not move when another cell joins or leaves
    alone = {t: {k: v for k, v in c.items() if k != "mappo/mlp"} for t, c in per_task.items()}
    assert bm.card.parity(alone)["aggregation"]["ippo/mlp"] == res["aggregation"]["ippo/mlp"]
    agg_all = bm.card._aggregate(per_task, ["mappo/mlp", "ippo/mlp", "zero"])
    assert bm.card._aggregate(per_task, ["ippo/mlp"])["ippo/mlp"] == agg_all["ippo/mlp"]
    assert set(res) == {"aggregation", "path_following"}
    agg = res["aggregation"]
    assert set(agg) == {"mappo/mlp", "ippo/mlp"}
    assert agg["mappo/mlp"]["ratio"] == pytest.approx((0.6 + 0.55 + 0.83) / 2.7)
    assert agg["mappo/mlp"]["meets_bar"] is False and agg["ippo/mlp"]["meets_bar"] is True
    assert agg["ippo/mlp"]["seeds"] == 3 and agg["ippo/mlp"]["reference_seeds"] == 3
    for rec in agg.values():
        assert rec["low"] <= rec["ratio"] <= rec["high"]
    # SB3 at or below random: no ratio, never "met"
    pf = res["path_following"]["mappo/mlp"]
    assert pf["ratio"] is None and pf["meets_bar"] is False
    lines = bm.card._parity_lines(res, {})
    assert lines[0] == "## Update budget parity with SB3 PPO"
    assert sum("**not met**" in line for line in lines) == 2  # MAPPO on both asked tasks
    assert bm.card._parity_lines({}, {}) == []


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"),
                    reason="PR_SET_PDEATHSIG is Linux'")
def test_a_stopped_card_leaves_no_worker_training(tmp_path):
    # a card process killed outright (no cleanup of its own) takes its worker processes with it:
    # a worker that trained on would write into run folders a restarted card trains too
    import os
    import signal
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parents[1]
    script, pid_file = tmp_path / "card.py", tmp_path / "worker.pid"
    script.write_text(
        "import multiprocessing, os, signal, sys, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from train.benchmark.config import _worker_init\n"
        "if __name__ == '__main__':\n"
        "    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'),\n"
        "                               initializer=_worker_init, initargs=(1, os.getpid()))\n"
        "    open(sys.argv[1], 'w').write(str(pool.submit(os.getpid).result()))\n"
        "    pool.submit(time.sleep, 120)\n"
        "    time.sleep(1)\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n")
    proc = subprocess.run([sys.executable, str(script), str(pid_file)], cwd=root,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(root)})
    assert proc.returncode == -9
    worker = int(pid_file.read_text())

    def alive(pid: int) -> bool:
        try:
            state = Path(f"/proc/{pid}/status").read_text()
        except FileNotFoundError:
            return False
        return "\nState:\tZ" not in state  # a zombie has exited

    deadline = time.monotonic() + 30
    while alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    if alive(worker):
        os.kill(worker, signal.SIGKILL)
        pytest.fail(f"worker {worker} still running 30 s after its card process died")
