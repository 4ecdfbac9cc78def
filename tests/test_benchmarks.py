"""The benchmark scripts run and report what they say (tiny sizes; speed is never asserted)."""

import json
import math

import pytest

pytest.importorskip("torchrl")

from benchmarks import torchrl_rollout  # noqa: E402


def test_torchrl_rollout_breakdown_adds_up(capsys, tmp_path):
    path = tmp_path / "breakdown.json"
    out = torchrl_rollout.main(["--b", "4", "--n", "3", "--t", "5", "--repeats", "3", "--no-vmas",
                                "--json", str(path)])
    assert json.loads(path.read_text()) == out
    ms = out["ms_per_step"]
    assert set(ms) == {"rollout", "engine", "env_step", "rand_action", "reset", "stack", "rest"}
    assert all(math.isfinite(v) for v in ms.values())
    assert all(ms[k] > 0 for k in ms if k != "rest")
    parts = ms["env_step"] + ms["rand_action"] + ms["reset"] + ms["stack"]
    assert ms["rest"] == pytest.approx(ms["rollout"] - parts)
    assert out["agent_steps_per_s"] == pytest.approx(4 * 3 / ms["rollout"] * 1e3)
    assert "ratio" not in out
    assert "| engine |" in capsys.readouterr().out


def _row(system, rate, lo, hi, mem=None, n=10, b=1):
    return {"system": system, "n_agents": n, "num_envs": b, "agent_steps_per_s": rate,
            "min": lo, "max": hi, "peak_mem_bytes": mem}


def test_throughput_rounds_take_the_median_of_round_medians():
    from benchmarks import throughput

    rounds = [[_row("swarm_marl x", 10.0, 9.0, 11.0, 100), _row("peer", 1.0, 0.5, 1.5)],
              [_row("swarm_marl x", 30.0, 29.0, 31.0, 300), _row("peer", 2.0, 1.9, 2.1)],
              [_row("swarm_marl x", 20.0, 8.0, 21.0, 200), _row("peer", 4.0, 3.0, 5.0)]]
    got = throughput.combine_rounds(rounds)
    assert [r["system"] for r in got] == ["swarm_marl x", "peer"]
    assert got[0]["agent_steps_per_s"] == 20.0 and got[0]["round_rates"] == [10.0, 30.0, 20.0]
    assert (got[0]["min"], got[0]["max"], got[0]["peak_mem_bytes"]) == (8.0, 31.0, 300)
    assert got[1]["agent_steps_per_s"] == 2.0 and got[1]["peak_mem_bytes"] is None
    assert "| swarm_marl x | 10 | 1 |" in throughput.table(got)
    assert "10.00× peer" in throughput.table(got)  # the ratio of the medians
    with pytest.raises(ValueError, match="same systems"):
        throughput.combine_rounds([rounds[0], rounds[1][:1]])
    with pytest.raises(ValueError, match="differ"):
        throughput.combine_rounds([rounds[0], rounds[1][::-1]])


@pytest.mark.parametrize("argv, match", [(["--rounds", "0"], "--rounds must be >= 1"),
                                         (["--only", "parallel,gpu"], "--only takes")])
def test_throughput_refuses_bad_arguments(argv, match, capsys):
    from benchmarks import throughput

    with pytest.raises(SystemExit):
        throughput.main(argv)
    assert match in capsys.readouterr().err


def test_jax_speed_budgets_follow_both_trainers_defaults():
    """benchmarks.throughput --only jax times both loops at the card's PPO budget and at
    train.jax_ppo's: each read from its Args, so a changed default changes what is timed."""
    from benchmarks import throughput
    from train.benchmark.config import Args as CardArgs
    from train.jax_ppo import Args as JaxArgs

    card, jx = CardArgs(), JaxArgs()
    got = throughput.ppo_budgets()
    assert got["card"] == {"n_envs": card.n_envs, "frames": card.frames_per_batch,
                           "epochs": card.ppo_epochs, "minibatch": card.ppo_minibatch,
                           "cells": tuple(map(int, card.mlp_cells.split(",")))}
    frames = jx.n_envs * jx.rollout_steps
    assert got["jax_defaults"]["frames"] == frames
    assert got["jax_defaults"]["minibatch"] * jx.minibatches == frames
    # the argv handed to train.jax_ppo reproduces the budget exactly
    argv = throughput._budget_argv(got["card"], 3, "0-0")
    opts = dict(zip(argv[::2], argv[1::2]))
    assert int(opts["--n-envs"]) * int(opts["--rollout-steps"]) == card.frames_per_batch
    assert card.frames_per_batch // int(opts["--minibatches"]) == card.ppo_minibatch
    assert int(opts["--total-agent-steps"]) == 3 * card.frames_per_batch * card.n_agents
