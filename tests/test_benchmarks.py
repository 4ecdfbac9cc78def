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
