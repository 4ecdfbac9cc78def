"""train.jax_ppo's side of the card: one JAX cell (IPPO or MAPPO, MLP) on one scenario is one
job that trains every seed of ``--jax-seeds`` in one vectorized program (:func:`_train_jax`),
and each seed's saved actor is the card's ``jax_<algorithm>/mlp`` row (:func:`_jax_policy`).

The trainer runs as its own process (``python -m train.jax_ppo``, :func:`config.jax_argv`): JAX
fixes its host devices when its backend starts, and its hang watchdog ends the process it runs
in (``os._exit``), which must not be a worker of the card. It writes the card's run layout
itself, ``runs/<scenario>__jax_<algorithm>_mlp__<seed>/`` (``params.npz`` and a
``result.json`` with its training fingerprint), checkpoints after every chunk and resumes from
the checkpoint when rerun; the card then evaluates each seed and rewrites its ``result.json``
with the evaluation, keeping the trainer's fingerprint, so that both skip a finished run.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from train.evaluate import PolicySpec

from .config import Args, jax_argv
from .sb3_runner import _Relabel

#: the repository root (``python -m train.jax_ppo`` runs from there)
ROOT = Path(__file__).resolve().parents[2]
#: XLA's CPU flag for one thread per program (one worker per core, as ``--torch-threads 1``;
#: also the same reduction order on every machine)
XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false"


def _train_jax(job: dict, args: Args, out: Path) -> Path:
    """Train the seeds of the JAX cell ``job`` (those not finished yet; the trainer skips the
    others and resumes an interrupted program from its checkpoint); returns the log file.
    A hang (train.jax_ppo's :data:`~train.jax_ppo.EXIT_HANG`) is retried once, from the
    checkpoint; any other failure raises, naming the log."""
    from train.jax_ppo import EXIT_HANG

    runs = (out / "runs").resolve()
    log = runs / ".jax_ppo" / f"{job['name']}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    # the trainer runs from ROOT: a folder under it is passed relative, so the runs' results
    # record no machine path
    rel = runs.relative_to(ROOT) if runs.is_relative_to(ROOT) else runs
    argv = [sys.executable, "-m", "train.jax_ppo",
            *jax_argv(args, job["scenario"], job["algorithm"], job["seeds"], rel)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    if XLA_ONE_THREAD not in env.get("XLA_FLAGS", ""):
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {XLA_ONE_THREAD}".strip()
    rc = None
    for _ in range(2):
        with open(log, "a") as f:
            f.write(f"$ {' '.join(argv)}\n")
            f.flush()
            rc = subprocess.run(argv, stdout=f, stderr=subprocess.STDOUT, env=env,
                                cwd=ROOT).returncode
        if rc != EXIT_HANG:
            break
    if rc != 0:
        tail = log.read_text().strip().splitlines()[-3:]
        raise RuntimeError(f"train.jax_ppo exited with status {rc} (log {log}): "
                           + " | ".join(tail))
    return log


def _jax_policy(job: dict, run_dir: Path):
    """The saved actor of one seed (``jax:<run_dir>``, train.jax_policy) as the cell's row."""
    return _Relabel(PolicySpec(f"jax:{run_dir}"), job["label"])
