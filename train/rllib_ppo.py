"""PPO with RLlib on a swarm scenario: one policy shared by all agents, on one machine or a cluster.

Usage::

    python -m train.rllib_ppo --scenario aggregation --env-kwargs '{"n_agents": 10}' \\
        --iterations 50 --num-env-runners 2 --seed 1
    # on a Ray cluster (``ray start --head`` on one machine, ``ray start --address=<head>:6379``
    # on the others), the same command with the cluster's address:
    python -m train.rllib_ppo --address auto --num-env-runners 16 --iterations 200
    python -m train.rllib_ppo --resume runs/<name>/checkpoints/iter_000010 --iterations 100
    python -m train.rllib_ppo --help

The PettingZoo env (:func:`swarm_marl.parallel_env`) is wrapped in RLlib's
``ParallelPettingZooEnv`` and registered with ``ray.tune.registry.register_env``; every agent
maps to the one module ``"shared"`` (parameter sharing, as :mod:`train.ppo`). RLlib's new API
stack (the default of the pinned Ray): ``EnvRunner`` actors sample, ``Learner`` s update.

Writes ``runs/{scenario}__rllib_ppo__{seed}__{timestamp}/``: ``config.json``, ``results.json``
(one record per iteration: episode return, per-agent return, episode length, steps; rewritten
atomically after every iteration), periodic checkpoints ``checkpoints/iter_NNNNNN/`` and the
final ``checkpoint/`` (``Algorithm.save_to_path``; load with
``ray.rllib.algorithms.algorithm.Algorithm.from_checkpoint``).

Units: ``--train-batch-size`` counts env steps (one step of the whole swarm, i.e.
``n_agents`` agent steps); RLlib's ``episode_return_mean`` is the return summed over the
agents of an episode, ``agent_return_mean`` below is that divided per agent (the number
:mod:`train.ppo`'s evaluation reports).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import ray
from ray import cloudpickle
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import swarm_marl
from train.common import atomic_write_json, env_kwargs, make_run, net_arch, parse_args

__all__ = ["Args", "ENV_NAME", "MODULE_ID", "build_config", "main", "make_env", "summarize"]

ALGO = "rllib_ppo"
ENV_NAME = "swarm_marl"
"""name under which :func:`make_env` is registered with Ray Tune"""
MODULE_ID = "shared"
"""the RLModule every agent maps to"""


@dataclass
class Args:
    """PPO on a swarm scenario with RLlib (parameter sharing across agents)."""

    scenario: str = "aggregation"
    """registered scenario name (see swarm_marl.scenario_names())"""
    env_kwargs: str = "{}"
    """scenario parameters as a JSON object, e.g. '{"n_agents": 10, "max_cycles": 200}'"""
    seed: int = 1
    """seed of RLlib (torch on the learners, env runner i's env seeded from it)"""
    iterations: int = 10
    """training iterations in all (one iteration: sample a train batch, then update); a resumed
    run trains the difference between this and the checkpoint's count"""
    address: str | None = None
    """Ray cluster to join ('auto', or '<head-ip>:6379'); None starts a local Ray instance"""
    num_cpus: int | None = None
    """CPUs of the local Ray instance (None: all of the machine); ignored with --address"""
    num_env_runners: int = 2
    """EnvRunner actors sampling in parallel (0: sample in the driver process)"""
    num_envs_per_env_runner: int = 1
    """swarms (env copies) stepped by each EnvRunner"""
    num_cpus_per_env_runner: int = 1
    """CPUs reserved by each EnvRunner actor"""
    num_learners: int = 0
    """Learner actors (0: one learner in the driver process; >0: remote, data-parallel)"""
    num_gpus_per_learner: float = 0.0
    """GPUs of each learner (0: CPU)"""
    train_batch_size: int = 4000
    """env steps per iteration per learner (each env step holds n_agents agent steps)"""
    minibatch_size: int = 256
    """minibatch size of the SGD updates"""
    num_epochs: int = 10
    """passes over each train batch"""
    lr: float = 3e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_param: float = 0.2
    """PPO clipping parameter"""
    entropy_coeff: float = 0.0
    """entropy bonus coefficient"""
    vf_loss_coeff: float = 0.5
    """value loss coefficient"""
    grad_clip: float | None = 0.5
    """global gradient norm clipping (None: none)"""
    net_arch: str = "64,64"
    """hidden layer sizes of the policy and value networks, comma-separated"""
    checkpoint_freq: int = 10
    """save a checkpoint every this many iterations (0: never; the final one is always saved)"""
    runs_dir: str = "runs"
    """folder that holds one sub-folder per run"""
    run_name: str | None = None
    """run folder name; default '{scenario}__rllib_ppo__{seed}__{timestamp}' (or, with --resume
    from runs/<name>/checkpoints/iter_N, that run's folder)"""
    resume: str | None = None
    """checkpoint folder (Algorithm.save_to_path) to restore and continue"""
    verbose: int = 1
    """0: silent; 1: one line per iteration"""


def _validate(args: Args) -> None:
    if args.scenario not in swarm_marl.scenario_names():
        raise ValueError(f"--scenario must be one of {swarm_marl.scenario_names()}, got "
                         f"{args.scenario!r}")
    for name, low in (("iterations", 1), ("num_env_runners", 0), ("num_envs_per_env_runner", 1),
                      ("num_cpus_per_env_runner", 0), ("num_learners", 0),
                      ("train_batch_size", 1), ("minibatch_size", 1), ("num_epochs", 1),
                      ("checkpoint_freq", 0)):
        value = getattr(args, name)
        if value < low:
            raise ValueError(f"--{name.replace('_', '-')} must be >= {low}, got {value}")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be >= 1 or None, got {args.num_cpus}")
    # a bad scenario parameter fails here, naming it, rather than inside a remote env runner
    swarm_marl.parallel_env(args.scenario, **env_kwargs(args)).close()


# ---------------------------------------------------------------------------------------------
# environment and algorithm
# ---------------------------------------------------------------------------------------------
def make_env(env_config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """RLlib env creator: ``env_config = {"scenario": name, **scenario_kwargs}``.

    ``env_config`` is RLlib's ``EnvContext`` (a dict carrying ``worker_index`` and
    ``vector_index`` as attributes); its items are the keyword arguments of
    :func:`swarm_marl.parallel_env`.
    """
    kwargs = dict(env_config)
    scenario = kwargs.pop("scenario", "aggregation")
    return ParallelPettingZooEnv(swarm_marl.parallel_env(scenario, **kwargs))


def _shared_module(agent_id: str, *args: Any, **kwargs: Any) -> str:
    """Policy mapping: every agent to the one shared module."""
    return MODULE_ID


def build_config(args: Args) -> PPOConfig:
    """The ``PPOConfig`` of ``args``: the registered env, one shared module, the PPO settings."""
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": args.scenario, **env_kwargs(args)})
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_shared_module)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={MODULE_ID: RLModuleSpec()}),
                   model_config={"fcnet_hiddens": net_arch(args.net_arch)})
        .env_runners(num_env_runners=args.num_env_runners,
                     num_envs_per_env_runner=args.num_envs_per_env_runner,
                     num_cpus_per_env_runner=args.num_cpus_per_env_runner)
        .learners(num_learners=args.num_learners, num_gpus_per_learner=args.num_gpus_per_learner)
        .training(train_batch_size_per_learner=args.train_batch_size,
                  minibatch_size=args.minibatch_size, num_epochs=args.num_epochs, lr=args.lr,
                  gamma=args.gamma, lambda_=args.gae_lambda, clip_param=args.clip_param,
                  entropy_coeff=args.entropy_coeff, vf_loss_coeff=args.vf_loss_coeff,
                  grad_clip=args.grad_clip)
        .debugging(seed=args.seed)
    )


def _finite(x: Any) -> float | None:
    """``float(x)``, or ``None`` where RLlib has no value (no episode ended) or it is NaN."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def summarize(result: Mapping[str, Any]) -> dict[str, Any]:
    """The per-iteration record of ``results.json`` from one ``Algorithm.train()`` result.

    Keys: ``iteration``, ``env_steps`` (lifetime), ``episodes`` (ended this iteration),
    ``episode_return_mean`` (summed over agents, RLlib's), ``agent_return_mean`` (mean over
    agents of their episode returns), ``episode_len_mean``, ``time_this_iter_s``. A value
    RLlib did not report (no episode ended in the iteration) is ``None``, never NaN.
    """
    er = result.get("env_runners", {})
    agent_means = [v for v in (_finite(x) for x in
                               er.get("agent_episode_returns_mean", {}).values()) if v is not None]
    return {
        "iteration": int(result["training_iteration"]),
        "env_steps": int(result.get("num_env_steps_sampled_lifetime",
                                    er.get("num_env_steps_sampled_lifetime", 0))),
        "episodes": int(er.get("num_episodes", 0)),
        "episode_return_mean": _finite(er.get("episode_return_mean")),
        "agent_return_mean": sum(agent_means) / len(agent_means) if agent_means else None,
        "episode_len_mean": _finite(er.get("episode_len_mean")),
        "time_this_iter_s": _finite(result.get("time_this_iter_s")),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Train; returns ``{"run_dir", "checkpoint", "iterations", "results"}``."""
    args = parse_args(Args, argv)
    _validate(args)
    paths = make_run(args, ALGO)

    # workers unpickle the env creator and the mapping function: send this module's code by
    # value, so that a cluster node needs swarm_marl and ray installed, not this repository
    if __name__ != "__main__":
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    started_ray = not ray.is_initialized()
    if started_ray:
        if args.address is None:
            ray.init(num_cpus=args.num_cpus, log_to_driver=args.verbose > 0)
        else:
            ray.init(address=args.address, log_to_driver=args.verbose > 0)
    algo = None
    try:
        register_env(ENV_NAME, make_env)
        # seeding: RLlib seeds torch on the learners and each env runner's env from args.seed
        algo = build_config(args).build_algo()
        results: list[dict[str, Any]] = []
        results_path = paths.root / "results.json"
        if args.resume:
            algo.restore_from_path(str(Path(args.resume).resolve()))
            if results_path.exists():
                results = [r for r in json.loads(results_path.read_text())["results"]
                           if r["iteration"] <= algo.iteration]
        atomic_write_json({"algo": ALGO, "run_name": paths.name,
                           "args": dataclasses.asdict(args), "env_kwargs": env_kwargs(args),
                           "ray_version": ray.__version__,
                           "swarm_marl_version": swarm_marl.__version__,
                           "resumed_from": args.resume, "start_iteration": algo.iteration,
                           "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, paths.config)
        while algo.iteration < args.iterations:
            record = summarize(algo.train())
            results.append(record)
            atomic_write_json({"run_name": paths.name, "results": results}, results_path)
            if args.verbose:
                ret = record["agent_return_mean"]
                print(f"iter {record['iteration']:4d}  env steps {record['env_steps']:8d}  "
                      f"agent return {'n/a' if ret is None else f'{ret:9.3f}'}  "
                      f"({record['time_this_iter_s'] or 0.0:.1f} s)", flush=True)
            if args.checkpoint_freq and record["iteration"] % args.checkpoint_freq == 0:
                algo.save_to_path(str((paths.checkpoints /
                                       f"iter_{record['iteration']:06d}").resolve()))
        checkpoint = algo.save_to_path(str((paths.root / "checkpoint").resolve()))
        iterations = int(algo.iteration)
    finally:
        if algo is not None:
            algo.stop()
        if started_ray:
            ray.shutdown()
    if args.verbose:
        print(f"saved {checkpoint} ({iterations} iterations)")
    return {"run_dir": str(paths.root), "checkpoint": str(checkpoint),
            "iterations": iterations, "results": results}


if __name__ == "__main__":
    main(sys.argv[1:])
