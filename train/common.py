"""Shared plumbing of the training scripts: config parsing, run folders, atomic saves, vec envs.

The scripts (:mod:`train.ppo`, :mod:`train.sac`) keep CleanRL's shape: one ``@dataclass`` of
documented fields, a flat ``main()``, a seeding block, a run name that contains the seed. This
module holds what they share, so that each script reads top to bottom:

* :func:`parse_args` builds an ``argparse`` parser from a dataclass: one ``--kebab-case``
  option per field, its help taken from the attribute docstring under the field (what tyro
  does, without the dependency), booleans as ``--flag/--no-flag``.
* :func:`make_run` creates ``runs/<scenario>__<algo>__<seed>__<timestamp>/`` with ``tb/``
  (TensorBoard), ``checkpoints/``, ``config.json`` and, at the end, ``model.zip``.
* :func:`atomic_save` / :func:`atomic_write_json` write to a temporary file in the same folder
  then ``os.replace`` it, so a crash never leaves a truncated checkpoint;
  :class:`AtomicCheckpointCallback` is SB3's ``CheckpointCallback`` made atomic and counted in
  timesteps.
* :func:`make_vec_env` builds the native batched VecEnv (:func:`swarm_marl.sb3_vec_env`) or
  the generic SuperSuit one (:func:`supersuit_vec_env`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from stable_baselines3.common.callbacks import CheckpointCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

import swarm_marl
from swarm_marl.envs.batched import BatchedSwarmEnv
from swarm_marl.envs.sb3 import sb3_vec_env
from train.common_io import atomic_write

__all__ = [
    "AtomicCheckpointCallback",
    "CommonArgs",
    "RunPaths",
    "SeedableSB3VecEnvWrapper",
    "atomic_save",
    "atomic_save_replay_buffer",
    "atomic_write_json",
    "config_record",
    "env_kwargs",
    "evaluate_returns",
    "field_docs",
    "make_run",
    "make_vec_env",
    "net_arch",
    "parse_args",
    "remaining_timesteps",
    "sb3_policy",
    "start_run",
    "supersuit_vec_env",
    "train_and_save",
]

VEC_ENVS = ("native", "supersuit")


@dataclass
class CommonArgs:
    """Options every training script takes."""

    scenario: str = "aggregation"
    """registered scenario name (see swarm_marl.scenario_names())"""
    env_kwargs: str = "{}"
    """scenario parameters as a JSON object, e.g. '{"n_agents": 10, "max_cycles": 200}'"""
    num_swarms: int = 8
    """B, swarms simulated together; the VecEnv has B * n_agents slots (one per agent)"""
    vec_env: str = "native"
    """'native' (swarm_marl.sb3_vec_env: batched, fast) or 'supersuit' (generic PettingZoo
    route: pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1, B copies, wrapped in VecMonitor)"""
    seed: int = 1
    """seed of torch, of the algorithm and of the environments"""
    total_timesteps: int = 100_000
    """agent-steps to train for in all (SB3 counts one timestep per slot per step); a resumed
    run trains the difference between this and the checkpoint's count"""
    torch_deterministic: bool = True
    """set torch.backends.cudnn.deterministic (as CleanRL; CPU runs are deterministic anyway)"""
    device: str = "cpu"
    """torch device ('cpu', 'cuda', 'auto')"""
    torch_threads: int = 1
    """torch.set_num_threads (0: torch's default). One thread is fastest for these small MLPs
    on CPU, and much faster than the default when other processes share the cores"""
    net_arch: str = "64,64"
    """hidden layer sizes of the policy and value networks, comma-separated"""
    runs_dir: str = "runs"
    """folder that holds one sub-folder per run"""
    run_name: str | None = None
    """run folder name; default '{scenario}__{algo}__{seed}__{timestamp}' (or, with --resume
    from runs/<name>/checkpoints/, that run's folder)"""
    checkpoint_freq: int = 50_000
    """save a checkpoint every this many timesteps (0: never; the final model is always saved)"""
    tensorboard: bool = True
    """log to TensorBoard under runs/<name>/tb"""
    progress_bar: bool = False
    """show SB3's progress bar (needs tqdm and rich)"""
    resume: str | None = None
    """path of a checkpoint .zip to load and continue (reset_num_timesteps=False)"""
    verbose: int = 1
    """SB3 verbosity (0: silent, 1: training logs)"""


# ---------------------------------------------------------------------------------------------
# command line from a dataclass (train.cli, re-exported: the scripts import it from here)
# ---------------------------------------------------------------------------------------------
from train.cli import field_docs, parse_args  # noqa: E402,F401


def _in_root(name: str) -> property:
    """The read-only path ``root / name`` of a :class:`RunPaths`."""
    return property(lambda self: self.root / name, doc=f"``root / {name!r}``")


@dataclass
class RunPaths:
    """Where a run writes: ``root/{tb, checkpoints, model.zip, config.json}``."""

    name: str
    root: Path

    tb = _in_root("tb")
    checkpoints = _in_root("checkpoints")
    model = _in_root("model.zip")
    config = _in_root("config.json")


def start_run(args: CommonArgs, algo: str) -> tuple[VecEnv, RunPaths, str | None]:
    """The shared opening of the training scripts: seed torch (numpy is seeded through the env,
    the algorithm through its ``seed=``), build the VecEnv (validating the scenario first), create
    the run folder; returns ``(venv, paths, tensorboard_dir or None)``."""
    import torch

    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    if args.torch_threads > 0:
        torch.set_num_threads(args.torch_threads)
    venv = make_vec_env(args)
    paths = make_run(args, algo)
    return venv, paths, (str(paths.tb) if args.tensorboard else None)


def make_run(args: CommonArgs, algo: str) -> RunPaths:
    """Create the run folder (``{scenario}__{algo}__{seed}__{timestamp}`` unless named).

    With ``args.resume`` pointing into ``<run>/checkpoints/`` of an existing run (a folder
    holding ``config.json``) and no ``run_name``, the run continues in that folder.
    """
    name = args.run_name
    root = None
    if name is None and args.resume:
        ckpt_dir = Path(args.resume).resolve().parent
        if ckpt_dir.name == "checkpoints" and (ckpt_dir.parent / "config.json").exists():
            root = ckpt_dir.parent
            name = root.name
    if name is None:
        name = f"{args.scenario}__{algo}__{args.seed}__{int(time.time())}"
    if root is None:
        root = Path(args.runs_dir) / name
    paths = RunPaths(name, root)
    paths.checkpoints.mkdir(parents=True, exist_ok=True)
    return paths


def _atomic_target(path: Path, write) -> Path:
    return atomic_write(path, write)


def atomic_save(model, path: str | os.PathLike) -> Path:
    """``model.save`` to a temporary file next to ``path``, then ``os.replace`` it into place."""
    return _atomic_target(Path(path), model.save)


def atomic_save_replay_buffer(model, path: str | os.PathLike) -> Path:
    """``model.save_replay_buffer`` written atomically (off-policy algorithms)."""
    return _atomic_target(Path(path), model.save_replay_buffer)


def atomic_write_json(obj: Any, path: str | os.PathLike) -> Path:
    """Write ``obj`` as indented JSON atomically."""
    data = (json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n").encode()
    return _atomic_target(Path(path), lambda fh: fh.write(data))


class AtomicCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback``, counted in timesteps and writing each file atomically.

    Args:
        save_freq_timesteps: save every this many timesteps (rounded to whole VecEnv steps).
        save_path: folder of the checkpoints (``{name_prefix}_{timesteps}_steps.zip``).
        num_envs: slots of the VecEnv (one VecEnv step is ``num_envs`` timesteps).
        name_prefix: file name prefix.
        save_replay_buffer: also save the replay buffer (``..._replay_buffer_...pkl``).
    """

    def __init__(self, save_freq_timesteps: int, save_path: str | os.PathLike, num_envs: int,
                 name_prefix: str = "model", save_replay_buffer: bool = False,
                 verbose: int = 0) -> None:
        if save_freq_timesteps < 1:
            raise ValueError(f"save_freq_timesteps must be >= 1, got {save_freq_timesteps}")
        super().__init__(max(save_freq_timesteps // num_envs, 1), str(save_path), name_prefix,
                         save_replay_buffer=save_replay_buffer, verbose=verbose)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            path = atomic_save(self.model, self._checkpoint_path(extension="zip"))
            if self.verbose >= 2:
                print(f"Saving model checkpoint to {path}")
            if self.save_replay_buffer and getattr(self.model, "replay_buffer", None) is not None:
                atomic_save_replay_buffer(self.model,
                                          self._checkpoint_path("replay_buffer_", extension="pkl"))
        return True


def remaining_timesteps(total: int, done: int) -> int:
    """Timesteps left to train when ``done`` are already in the model (never negative)."""
    return max(int(total) - int(done), 0)


def train_and_save(model, venv: VecEnv, args: CommonArgs, algo: str, paths: RunPaths,
                   **checkpoint_kwargs: Any):
    """The shared end of the SB3 training scripts, once ``model`` is built or loaded: write
    ``config.json``, train the timesteps left with atomic checkpoints (``checkpoint_kwargs`` go
    to :class:`AtomicCheckpointCallback`), save the final model atomically, close ``venv``;
    returns ``model``."""
    atomic_write_json(config_record(args, algo, paths, num_envs=venv.num_envs,
                                    resumed_from=args.resume,
                                    start_timesteps=model.num_timesteps), paths.config)

    callbacks = []
    if args.checkpoint_freq > 0:
        callbacks.append(AtomicCheckpointCallback(args.checkpoint_freq, paths.checkpoints,
                                                  venv.num_envs, name_prefix=algo,
                                                  **checkpoint_kwargs))
    if model.tensorboard_log is None:
        # without tensorboard, SB3's learn() would log through a logger whose folder is a new
        # empty SB3-<date> directory in the system's temp dir, one per run: log to stdout
        # (verbose) or nowhere, with no folder
        from stable_baselines3.common.logger import HumanOutputFormat, Logger

        model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)] if model.verbose else []))
    steps = remaining_timesteps(args.total_timesteps, model.num_timesteps)
    if steps > 0:
        model.learn(total_timesteps=steps, callback=callbacks, tb_log_name=algo,
                    reset_num_timesteps=not args.resume, progress_bar=args.progress_bar)
    atomic_save(model, paths.model)
    venv.close()
    if args.verbose:
        print(f"saved {paths.model} ({model.num_timesteps} timesteps)")
    return model


# ---------------------------------------------------------------------------------------------
# environments
# ---------------------------------------------------------------------------------------------
def env_kwargs(args: CommonArgs) -> dict[str, Any]:
    """``args.env_kwargs`` parsed from JSON (a clear error naming the option otherwise)."""
    try:
        kw = json.loads(args.env_kwargs) if args.env_kwargs else {}
    except json.JSONDecodeError as exc:
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}: "
                         f"{exc}") from None
    if not isinstance(kw, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    return kw


def net_arch(text: str) -> list[int]:
    """``"64,64"`` -> ``[64, 64]`` (hidden sizes, each >= 1)."""
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--net-arch must be comma-separated integers, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise ValueError(f"--net-arch must list positive layer sizes, got {text!r}")
    return sizes


class SeedableSB3VecEnvWrapper(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with a working ``seed()``.

    ``concat_vec_envs_v1(..., base_class="stable_baselines3")`` returns an ``SB3VecEnvWrapper``
    whose ``seed()`` forwards to ``ConcatVecEnv``, which has none, so ``PPO(seed=...)`` raises
    ``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'``. Here ``seed(s)`` keeps
    ``s`` for the next ``reset()``, which seeds copy ``i`` with ``s + i`` (SuperSuit's rule).
    """

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self._next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._next_seed = seed
        return [seed] * self.num_envs

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        # ConcatVecEnv has no get_attr: answer render_mode (read by every VecEnvWrapper)
        if attr_name == "render_mode":
            return [self.render_mode] * self.num_envs
        return super().get_attr(attr_name, indices)

    def reset(self, seed: int | None = None, options: dict | None = None):
        seed = self._next_seed if seed is None else seed
        self._next_seed = None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations


def supersuit_vec_env(scenario: str, num_copies: int, seed: int | None = None,
                      monitor: bool = True, **kwargs: Any) -> VecEnv:
    """The generic route: the PettingZoo env through SuperSuit, ``num_copies`` swarms.

    ``pettingzoo_env_to_vec_env_v1(swarm_marl.parallel_env(scenario, **kwargs))`` then
    ``concat_vec_envs_v1(num_copies, num_cpus=1)``, wrapped as :class:`SeedableSB3VecEnvWrapper`
    (so ``PPO(seed=...)`` works) and, when ``monitor``, in ``VecMonitor`` (SuperSuit adds no
    ``"episode"`` infos). Note that SuperSuit sets no ``"TimeLimit.truncated"``, so SB3 does
    not bootstrap at ``max_cycles`` on this route.
    """
    import supersuit as ss

    venv = ss.pettingzoo_env_to_vec_env_v1(swarm_marl.parallel_env(scenario, **kwargs))
    venv = SeedableSB3VecEnvWrapper(ss.concat_vec_envs_v1(venv, num_copies, num_cpus=1,
                                                          base_class="gymnasium"))
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv


def make_vec_env(args: CommonArgs) -> VecEnv:
    """The training VecEnv for ``args`` (``--vec-env native`` or ``supersuit``)."""
    if args.vec_env not in VEC_ENVS:
        raise ValueError(f"--vec-env must be one of {list(VEC_ENVS)}, got {args.vec_env!r}")
    if args.scenario not in swarm_marl.scenario_names():
        raise ValueError(f"--scenario must be one of {swarm_marl.scenario_names()}, got "
                         f"{args.scenario!r}")
    kw = env_kwargs(args)
    if args.vec_env == "native":
        return sb3_vec_env(args.scenario, num_swarms=args.num_swarms, seed=args.seed, **kw)
    return supersuit_vec_env(args.scenario, args.num_swarms, seed=args.seed, **kw)


def evaluate_returns(policy: Callable[[np.ndarray], np.ndarray], scenario: str,
                     seeds: Sequence[int], num_swarms: int = 8,
                     **scenario_kwargs: Any) -> np.ndarray:
    """Mean per-agent return of one episode of each of ``num_swarms`` swarms, per seed.

    Args:
        policy: maps observations ``(M, obs_dim)`` to actions ``(M, dim)`` in ``[-1, 1]``.
        scenario: registered scenario name.
        seeds: evaluation seeds; seed ``s`` runs ``BatchedSwarmEnv(seed=s)``, so the starts are
            the same for every policy evaluated on ``s``.
        num_swarms: swarms per seed.
        **scenario_kwargs: scenario parameters.

    Returns:
        ``(len(seeds),)`` mean over agents and swarms of the first-episode return.
    """
    out = []
    for s in seeds:
        env = BatchedSwarmEnv(scenario, num_swarms=num_swarms, seed=int(s), **scenario_kwargs)
        obs, _ = env.reset()
        b, n = env.num_swarms, env.n_agents
        ret = np.zeros((b, n))
        running = np.ones(b, bool)
        while running.any():
            act = np.asarray(policy(obs.reshape(b * n, -1)), dtype=float).reshape(b, n, -1)
            step = env.step(act)
            ret += step.reward * running[:, None]
            running &= ~step.done
            obs = step.obs
        out.append(ret.mean())
    return np.asarray(out)


def sb3_policy(model, deterministic: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """An SB3 model as a ``policy(obs) -> actions`` function (actions clipped to [-1, 1])."""
    def act(obs: np.ndarray) -> np.ndarray:
        return np.clip(model.predict(obs, deterministic=deterministic)[0], -1.0, 1.0)

    return act


def config_record(args: CommonArgs, algo: str, paths: RunPaths, **extra: Any) -> dict[str, Any]:
    """What ``config.json`` holds: the parsed args plus run facts."""
    return {"algo": algo, "run_name": paths.name, "args": dataclasses.asdict(args),
            "env_kwargs": env_kwargs(args), "swarm_marl_version": swarm_marl.__version__,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **extra}
