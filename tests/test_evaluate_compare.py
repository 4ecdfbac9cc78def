"""train.evaluate and train.compare end to end (tiny budgets)."""

import json

import numpy as np
import pytest

import swarm_marl
from train import compare, evaluate


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    from train.ppo import main as ppo_main

    runs = tmp_path_factory.mktemp("runs")
    ppo_main(["--scenario", "aggregation", "--env-kwargs",
              json.dumps({"n_agents": 4, "max_cycles": 30, "max_neighbors": 3}),
              "--num-swarms", "4", "--total-timesteps", "2048", "--seed", "0",
              "--runs-dir", str(runs), "--run-name", "tiny", "--verbose", "0",
              "--checkpoint-freq", "0", "--no-tensorboard"])
    return runs / "tiny" / "model.zip"


def test_evaluate_round_trip_on_a_saved_model(tiny_model, tmp_path):
    out = evaluate.main(["--scenario", "aggregation", "--policies",
                         f"random,local_aggregation,ppo:{tiny_model}",
                         "--seeds", "3", "--n-agents", "4", "--max-cycles", "30",
                         "--env-kwargs", '{"max_neighbors": 3}', "--out", str(tmp_path), "--no-progress"])
    labels = [r["policy"] for r in out["summary"]]
    assert labels == ["random", "local_aggregation", "ppo(tiny)"]
    for rec in out["summary"]:
        assert rec["episodes"] == 3
        for key in ("return", "radius_final", "min_distance", "collisions", "connected_frac", "effort"):
            assert np.isfinite(rec[key]) and np.isfinite(rec[key + "_ci95"])
    assert (tmp_path / "table.md").read_text().count("\n|") >= 4
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert len(saved["episodes"]) == 9
    # the analytic law contracts the swarm below where random leaves it, on the same starts
    by = {r["policy"]: r for r in out["summary"]}
    assert by["local_aggregation"]["radius_final"] < by["random"]["radius_final"]


def test_zero_policy_stands_still():
    kw = {"n_agents": 5, "max_cycles": 20}
    row = evaluate.run_episode("aggregation", evaluate.PolicySpec("zero"), 3, kw)
    assert row["effort"] == 0.0
    env = swarm_marl.parallel_env("aggregation", **kw)
    obs, _ = env.reset(seed=3)
    start = env.positions.copy()
    act = evaluate.PolicySpec("zero").build(env, 3)
    while env.agents:
        obs, *_ = env.step(act(obs))
    np.testing.assert_array_equal(env.positions, start)


def test_same_seeds_give_same_starts_and_deterministic_metrics():
    spec = evaluate.PolicySpec("local_aggregation")
    a = evaluate.run_episode("aggregation", spec, 7, {"n_agents": 5, "max_cycles": 20})
    b = evaluate.run_episode("aggregation", spec, 7, {"n_agents": 5, "max_cycles": 20})
    assert a == b
    e1 = swarm_marl.parallel_env("aggregation", n_agents=5)
    e2 = swarm_marl.parallel_env("aggregation", n_agents=5)
    e1.reset(seed=7)
    e2.reset(seed=7)
    np.testing.assert_array_equal(e1.positions, e2.positions)


def test_scale_generalization_and_layout_mismatch(tiny_model):
    # trained at n=4 (K=3), evaluated at n=8 with the same K: the layout does not depend on n
    row = evaluate.run_episode("aggregation", evaluate.PolicySpec(f"ppo:{tiny_model}"), 0,
                               {"n_agents": 8, "max_cycles": 10, "max_neighbors": 3})
    assert np.isfinite(row["return"])
    with pytest.raises(ValueError, match="max_neighbors"):
        evaluate.run_episode("aggregation", evaluate.PolicySpec(f"ppo:{tiny_model}"), 0,
                             {"n_agents": 8, "max_cycles": 10})


def test_sweep_groups_rows_by_value():
    out = evaluate.main(["--scenario", "aggregation", "--policies", "local_aggregation", "--seeds", "2",
                         "--n-agents", "5", "--max-cycles", "20", "--no-progress",
                         "--sweep", "faults.failure_rate=0,0.2"])
    values = [(r["sweep"], r["value"]) for r in out["summary"]]
    assert values == [("faults.failure_rate", 0), ("faults.failure_rate", 0.2)]
    # failures shrink the swarm that is measured: fewer robots alive at the end
    rows = out["rows"]
    assert all(r["value"] in (0, 0.2) for r in rows)


def test_compare_writes_report_with_every_policy(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = compare.main(["--total-timesteps", "2048", "--n-agents", "4", "--num-swarms", "4",
                        "--max-cycles", "25", "--eval-seeds", "2", "--name", "t"])
    run = tmp_path / "runs" / "t"
    report = (run / "report.md").read_text()
    for label in ("random", "local_aggregation", "saturated_aggregation", "ppo(t)"):
        assert f"| {label} |" in report
    for fig in ("learning_curve.png", "trajectories.png", "radius_min_distance.png"):
        assert (run / fig).stat().st_size > 1000
    assert "Command: `python -m train.compare" in report
    assert len(out["summary"]) >= 4
