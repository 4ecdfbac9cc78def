"""The training scripts: PPO learns aggregation, checkpoints are atomic and resumable, SAC runs.

The learning test is sized to be reliable yet fast (about 10 s on 2 busy cores): 4 robots,
8 swarms (32 slots), 50-step episodes, 16 384 PPO timesteps with ``lr=1e-3, gamma=0.95``.
Over training seeds 0-4 the trained policy beat random actions by 6.1-7.5 (return per agent
and episode) against a seed-to-seed spread of 2.4, and its own untrained start by 3.8-5.3.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC

from swarm_marl.envs.sb3 import sb3_vec_env
from train import ppo, sac
from train.common import (
    CommonArgs,
    atomic_save,
    atomic_write_json,
    env_kwargs,
    evaluate_returns,
    field_docs,
    net_arch,
    parse_args,
    sb3_policy,
)

REPO = Path(__file__).resolve().parents[1]
ENV = {"n_agents": 4, "max_cycles": 50}
EVAL_SEEDS = range(1000, 1005)


def ppo_argv(tmp_path, *extra):
    return ["--runs-dir", str(tmp_path), "--env-kwargs", json.dumps(ENV), "--num-swarms", "8",
            "--n-steps", "64", "--batch-size", "256", "--learning-rate", "1e-3",
            "--gamma", "0.95", "--verbose", "0", *extra]


def leftovers(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def test_ppo_learns_to_beat_random_and_its_untrained_self(tmp_path):
    seed = 0
    model = ppo.main(ppo_argv(tmp_path, "--seed", str(seed), "--total-timesteps", "16384",
                              "--checkpoint-freq", "8192"))
    assert model.num_timesteps == 16384
    kw = dict(num_swarms=16, **ENV)
    rng = np.random.default_rng(0)
    random = evaluate_returns(lambda o: rng.uniform(-1, 1, (len(o), 2)), "aggregation",
                              EVAL_SEEDS, **kw)
    trained = evaluate_returns(sb3_policy(model), "aggregation", EVAL_SEEDS, **kw)
    torch.manual_seed(seed)
    fresh = PPO("MlpPolicy", sb3_vec_env("aggregation", num_swarms=8, seed=seed, **ENV),
                seed=seed, device="cpu")
    untrained = evaluate_returns(sb3_policy(fresh), "aggregation", EVAL_SEEDS, **kw)
    spread = random.std()
    assert (trained - random).mean() > max(spread, 1.0), (trained, random)
    assert (trained - untrained).mean() > 1.0, (trained, untrained)
    assert np.all(trained > random)

    # the run folder
    (run,) = tmp_path.iterdir()
    assert run.name.startswith("aggregation__ppo__0__")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["args"]["seed"] == 0 and cfg["env_kwargs"] == ENV and cfg["num_envs"] == 32
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
        "ppo_16384_steps.zip", "ppo_8192_steps.zip"]
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    assert PPO.load(run / "model.zip").num_timesteps == 16384
    assert not leftovers(run)


def test_ppo_checkpoint_resume_continues_the_count_in_the_same_run(tmp_path):
    small = ["--env-kwargs", json.dumps({"n_agents": 3, "max_cycles": 20}), "--num-swarms", "2",
             "--n-steps", "32", "--batch-size", "64", "--n-epochs", "2"]
    argv = ["--runs-dir", str(tmp_path), "--verbose", "0", *small]
    first = ppo.main(argv + ["--total-timesteps", "768", "--checkpoint-freq", "384"])
    assert first.num_timesteps == 768  # 4 rollouts of 32 steps x 6 slots
    (run,) = tmp_path.iterdir()
    ckpt = run / "checkpoints" / "ppo_384_steps.zip"
    assert ckpt.exists() and (run / "checkpoints" / "ppo_768_steps.zip").exists()
    saved = PPO.load(ckpt)
    assert saved.num_timesteps == 384

    resumed = ppo.main(argv + ["--total-timesteps", "960", "--resume", str(ckpt),
                               "--checkpoint-freq", "192"])
    # trains 960 - 384 = 576 more: 3 rollouts; continues in the same run folder
    assert resumed.num_timesteps == 960
    assert [p.name for p in tmp_path.iterdir()] == [run.name]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["resumed_from"] == str(ckpt) and cfg["start_timesteps"] == 384
    names = {p.name for p in (run / "checkpoints").iterdir()}
    assert {"ppo_576_steps.zip", "ppo_960_steps.zip"} <= names
    assert PPO.load(run / "model.zip").num_timesteps == 960
    # the resumed model started from the checkpoint's weights: same policy at load time
    obs = np.zeros((4, saved.observation_space.shape[0]), np.float32)
    again = PPO.load(ckpt)
    np.testing.assert_array_equal(saved.predict(obs, deterministic=True)[0],
                                  again.predict(obs, deterministic=True)[0])
    # nothing left to train: saves and stops
    done = ppo.main(argv + ["--total-timesteps", "500", "--resume", str(run / "model.zip"),
                            "--run-name", "again"])
    assert done.num_timesteps == 960
    assert not leftovers(tmp_path)


def test_sac_runs_checkpoints_its_replay_buffer_and_resumes(tmp_path):
    argv = ["--runs-dir", str(tmp_path), "--verbose", "0", "--num-swarms", "2",
            "--env-kwargs", json.dumps({"n_agents": 3, "max_cycles": 20}),
            "--learning-starts", "60", "--batch-size", "32", "--net-arch", "32,32",
            "--save-replay-buffer", "--no-tensorboard"]
    model = sac.main(argv + ["--total-timesteps", "240", "--checkpoint-freq", "120"])
    assert isinstance(model, SAC) and model.num_timesteps == 240
    (run,) = tmp_path.iterdir()
    ckpt = run / "checkpoints" / "sac_120_steps.zip"
    buffer = sac.replay_buffer_path(ckpt)
    assert buffer.name == "sac_replay_buffer_120_steps.pkl" and buffer.exists()
    resumed = sac.main(argv + ["--total-timesteps", "300", "--resume", str(ckpt)])
    assert resumed.num_timesteps == 300
    assert resumed.replay_buffer.size() > 0
    assert not (run / "tb").exists()


@pytest.mark.parametrize("verbose", ["0", "1"])
def test_a_run_without_tensorboard_leaves_nothing_in_the_temp_dir(tmp_path, monkeypatch,
                                                                   verbose):
    import tempfile

    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    m = ppo.main(["--runs-dir", str(tmp_path / "runs"), "--verbose", verbose, "--num-swarms", "2",
                  "--env-kwargs", json.dumps({"n_agents": 3}), "--no-tensorboard",
                  "--checkpoint-freq", "0", "--n-steps", "16", "--batch-size", "48",
                  "--total-timesteps", "96"])
    assert m.num_timesteps == 96
    # SB3 alone would leave an empty SB3-<date> folder there
    assert [p.name for p in temp.iterdir() if p.name.startswith("SB3-")] == []


def test_ppo_and_sac_work_on_the_supersuit_route(tmp_path):
    common = ["--runs-dir", str(tmp_path), "--verbose", "0", "--vec-env", "supersuit",
              "--num-swarms", "2", "--env-kwargs", json.dumps({"n_agents": 3}),
              "--no-tensorboard", "--checkpoint-freq", "0"]
    m = ppo.main(common + ["--n-steps", "16", "--batch-size", "48", "--total-timesteps", "96"])
    assert m.num_timesteps == 96
    s = sac.main(common + ["--learning-starts", "12", "--batch-size", "8",
                           "--total-timesteps", "36", "--net-arch", "16"])
    assert s.num_timesteps == 36


def test_command_line_smoke():
    """The CleanRL-style entry point runs as a module (help, then a tiny run)."""
    out = subprocess.run([sys.executable, "-m", "train.ppo", "--help"], cwd=REPO, check=True,
                         capture_output=True, text=True).stdout
    assert "--total-timesteps" in out and "--env-kwargs" in out and "--no-progress-bar" in out


def test_command_line_tiny_run(tmp_path):
    subprocess.run([sys.executable, "-m", "train.ppo", "--runs-dir", str(tmp_path),
                    "--total-timesteps", "64", "--n-steps", "8", "--batch-size", "32",
                    "--num-swarms", "2", "--env-kwargs", '{"n_agents": 4}', "--seed", "3",
                    "--verbose", "0"], cwd=REPO, check=True, timeout=120)
    (run,) = tmp_path.iterdir()
    assert run.name.startswith("aggregation__ppo__3__") and (run / "model.zip").exists()


# ---------------------------------------------------------------------------------------------
# the plumbing
# ---------------------------------------------------------------------------------------------
def test_parse_args_from_the_dataclass():
    args = parse_args(ppo.Args, ["--scenario", "aggregation", "--env-kwargs", '{"n_agents": 10}',
                                 "--no-tensorboard", "--progress-bar", "--target-kl", "none",
                                 "--total-timesteps", "5", "--learning-rate", "0.01"])
    assert isinstance(args, ppo.Args)
    assert args.total_timesteps == 5 and args.learning_rate == 0.01
    assert args.tensorboard is False and args.progress_bar is True and args.target_kl is None
    assert env_kwargs(args) == {"n_agents": 10}
    defaults = parse_args(sac.Args, [])
    assert defaults == sac.Args() and defaults.num_swarms == 4 and defaults.net_arch == "256,256"
    with pytest.raises(SystemExit):
        parse_args(ppo.Args, ["--no-such-option", "1"])
    with pytest.raises(ValueError, match="env-kwargs"):
        env_kwargs(CommonArgs(env_kwargs="[1, 2]"))
    with pytest.raises(ValueError, match="env-kwargs"):
        env_kwargs(CommonArgs(env_kwargs="{oops"))
    assert net_arch("64, 32") == [64, 32]
    with pytest.raises(ValueError, match="net-arch"):
        net_arch("64,x")


@pytest.mark.parametrize("cls", [ppo.Args, sac.Args])
def test_every_option_is_documented(cls):
    import dataclasses

    docs = field_docs(cls)
    missing = [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)]
    assert not missing


def test_atomic_writes_never_leave_partial_files(tmp_path):
    target = tmp_path / "model.zip"

    class Good:
        def save(self, fh):
            fh.write(b"complete")

    class Crashes:
        def save(self, fh):
            fh.write(b"partial")
            raise RuntimeError("disk full")

    atomic_save(Good(), target)
    assert target.read_bytes() == b"complete"
    with pytest.raises(RuntimeError, match="disk full"):
        atomic_save(Crashes(), target)
    assert target.read_bytes() == b"complete"  # the old file survives intact
    assert not leftovers(tmp_path)
    atomic_write_json({"a": 1}, tmp_path / "c.json")
    atomic_write_json({"a": 2}, tmp_path / "c.json")
    assert json.loads((tmp_path / "c.json").read_text()) == {"a": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "model.zip"]


def test_bad_options_fail_early_without_creating_a_run(tmp_path):
    with pytest.raises(ValueError, match="--scenario"):
        ppo.main(["--runs-dir", str(tmp_path), "--scenario", "nope"])
    with pytest.raises(ValueError, match="--vec-env"):
        ppo.main(["--runs-dir", str(tmp_path), "--vec-env", "ray"])
    with pytest.raises(ValueError, match="n_agents"):
        sac.main(["--runs-dir", str(tmp_path), "--env-kwargs", '{"n_agents": -1}'])
    assert not list(tmp_path.iterdir())


def test_the_usage_line_names_the_command_a_user_types():
    import subprocess
    import sys

    for module in ("train.benchmark", "train.ppo", "train.jax_ppo"):
        out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                             text=True, check=True).stdout
        assert out.startswith(f"usage: python -m {module} "), (module, out[:80])


def test_help_renders_for_every_command_even_with_percent_signs(capsys):
    """argparse %-formats every help text: a docstring saying "95 %" must not break --help."""
    import dataclasses

    from train import benchmark, jax_ppo

    @dataclasses.dataclass
    class WithPercent:
        share: float = 0.5
        """the share of training at its end (20 % of it), in %"""

    for cls in (ppo.Args, sac.Args, benchmark.Args, jax_ppo.Args, WithPercent):
        with pytest.raises(SystemExit) as done:
            parse_args(cls, ["--help"])
        assert done.value.code == 0
        text = capsys.readouterr().out
        assert "--" in text, cls
    assert "(20 % of it), in %" in text
