"""Stable-Baselines3's side of the card: one SB3 PPO run through the :mod:`train.ppo` route
(:func:`_train_sb3`: one policy for every robot, ``frames · n_agents`` timesteps) and its saved
model as the card's ``sb3_ppo/mlp`` row (:func:`_sb3_policy`)."""

from __future__ import annotations

import json
import shutil
import time
import warnings
from pathlib import Path

from train.evaluate import PolicySpec

from .config import Args


class _Relabel:
    """A policy under another row name (SB3's ``ppo:PATH`` becomes ``sb3_ppo/mlp``)."""

    def __init__(self, inner, label: str) -> None:
        self.inner, self.label = inner, label

    def build(self, env, seed):
        return self.inner.build(env, seed)


def _train_sb3(job: dict, args: Args, run_dir: Path) -> dict:
    from train.compare import learning_curve
    from train.ppo import main as ppo_main

    n = args.n_agents
    shutil.rmtree(run_dir / "tb", ignore_errors=True)
    argv = ["--scenario", job["scenario"], "--env-kwargs", json.dumps(job["task_kwargs"]),
            "--num-swarms", str(args.sb3_num_swarms), "--seed", str(job["seed"]),
            "--total-timesteps", str(args.frames * n), "--runs-dir", str(run_dir.parent),
            "--run-name", run_dir.name, "--verbose", "0", "--checkpoint-freq", "0",
            "--learning-rate", str(args.lr), "--net-arch", args.mlp_cells,
            "--n-steps", str(args.sb3_n_steps), "--batch-size", str(args.sb3_batch_size),
            "--n-epochs", str(args.sb3_n_epochs), "--torch-threads", str(args.torch_threads)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.time()
        model = ppo_main(argv)
        train_s = time.time() - t0
    steps, values = learning_curve(run_dir)
    curve = {"frames": [float(s) / n for s in steps], "return": [float(v) for v in values],
             "kind": "training episodes (rollout/ep_rew_mean), stochastic actions"}
    return {"train_s": train_s, "frames": int(model.num_timesteps) // n, "curve": curve}


def _sb3_policy(job: dict, run_dir: Path):
    return _Relabel(PolicySpec(f"ppo:{run_dir / 'model.zip'}"), job["label"])
