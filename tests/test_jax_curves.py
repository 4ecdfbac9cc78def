"""train.jax_curves: the learning-curve figure of train.jax_ppo runs beside the reference law."""

import json

import numpy as np
import pytest

from train import jax_curves

pytest.importorskip("matplotlib")


def _run(folder, seed, returns, final, eval_curve=None):
    kw = {"n_agents": 4, "max_cycles": 10, "max_neighbors": 3}
    d = folder / f"aggregation__jax_ippo_mlp__{seed}"
    d.mkdir(parents=True)
    (d / "result.json").write_text(json.dumps({
        "scenario": "aggregation", "seed": seed, "agent_steps": 40 * len(returns),
        "task_kwargs": kw, "env_kwargs": {"4": kw},
        "curve": {"agent_steps": [40.0 * (i + 1) for i in range(len(returns))],
                  "return": returns},
        "episodes": {"4": [{"seed": 1000 + i, "return": v} for i, v in enumerate(final)]},
        **({"eval_curve": {"agent_steps": [80.0, 160.0], "return": eval_curve}}
           if eval_curve else {})}))


def test_curves_keep_the_updates_every_seed_ended_an_episode(tmp_path):
    _run(tmp_path, 0, [None, -9.0, None, -5.0], [-4.0, -6.0])
    _run(tmp_path, 1, [-10.0, -8.0, None, -3.0], [-2.0, -2.0])
    results = jax_curves.load_runs(tmp_path, "aggregation")
    assert [r["seed"] for r in results] == [0, 1]
    steps, curves = jax_curves._curves(results)
    assert steps.tolist() == [80.0, 160.0]
    assert curves.tolist() == [[-9.0, -5.0], [-8.0, -3.0]]


def test_main_draws_the_figure_with_the_law_on_the_runs_episodes(tmp_path, capsys):
    _run(tmp_path, 0, [-9.0, -5.0], [-4.0, -6.0])
    _run(tmp_path, 1, [-8.0, -3.0], [-2.0, -2.0])
    out = tmp_path / "fig.png"
    (panel,) = jax_curves.main(["--runs", str(tmp_path), "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert panel["law"] == "local_aggregation" and len(panel["law_returns"]) == 2
    assert panel["final"] == [-5.0, -2.0]
    from train.evaluate import evaluate

    rows = evaluate("aggregation", ["local_aggregation"], [1000, 1001],
                    {"n_agents": 4, "max_cycles": 10, "max_neighbors": 3}, False)
    assert np.allclose(panel["law_returns"], [r["return"] for r in rows])
    assert "trained (deterministic, evaluation episodes) -3.5 [-5.0, -2.0]" in capsys.readouterr().out


def test_the_evaluation_curves_are_drawn_where_every_run_has_one(tmp_path):
    _run(tmp_path, 0, [-9.0, -5.0], [-4.0, -6.0], eval_curve=[-7.0, -4.0])
    _run(tmp_path, 1, [-8.0, -3.0], [-2.0, -2.0], eval_curve=[-6.0, -2.0])
    (panel,) = jax_curves.main(["--runs", str(tmp_path), "--out", str(tmp_path / "f.png")])
    steps, curves = panel["eval_curves"]
    assert steps.tolist() == [80.0, 160.0] and curves.tolist() == [[-7.0, -4.0], [-6.0, -2.0]]
    _run(tmp_path, 2, [-8.0, -3.0], [-2.0, -2.0])  # a run without one: none drawn
    (panel,) = jax_curves.main(["--runs", str(tmp_path), "--out", str(tmp_path / "f.png")])
    assert panel["eval_curves"] is None


def test_no_runs_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit,
                       match="no finished train.jax_ppo ippo mlp runs of 'aggregation'"):
        jax_curves.load_runs(tmp_path, "aggregation")
