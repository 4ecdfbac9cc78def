"""The card's options and what they fix: the :class:`Args` dataclass (``--help``), the constants
(cells, table columns, :data:`QUICK`, the scenario parameters of every cell), their resolution
(:func:`_resolve`: ``--quick``, validation), the seed and swarm-size lists, the environment of
training and evaluation, the list of runs and their fingerprints (what a finished run was trained
and evaluated with), and the process settings (workers, torch threads, progress bar)."""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from typing import Any

import swarm_marl
from swarm_marl.scenarios import get_scenario, scenario_versions
from train.evaluate import REFERENCE_POLICIES

ALGORITHMS = ("mappo", "ippo", "masac", "sb3_ppo")
MODELS = ("mlp", "gnn")
SCENARIOS = ("aggregation", "obstacles", "path_following", "rendezvous")
#: the reference policies evaluated beside the laws (train.evaluate's): ``random`` (uniform
#: actions; 0 of the aggregate score) and ``zero`` (the swarm stands still where it starts)
REFERENCES = REFERENCE_POLICIES
#: first evaluation seed (train.compare's convention); episode i of every policy uses 1000 + i
EVAL_SEED0 = 1000
#: table columns, in order (those a scenario does not report are dropped)
COLUMNS = ["success", "cost", "return", "radius_final", "e_norm_final", "min_distance",
           "collisions", "connected_frac", "lambda2_mean", "effort", "converge_steps",
           "min_clearance", "contacts", "reached_goal", "time_to_goal", "cross_track",
           "along_track", "consensus_error"]
SCALE_COLUMNS = ["success", "cost", "return", "radius_final", "collisions", "connected_frac",
                 "min_clearance", "contacts", "reached_goal", "cross_track", "along_track",
                 "consensus_error"]
BOOTSTRAP = 2000
#: scenario parameters the card sets on top of n_agents, max_cycles and max_neighbors, for
#: every cell (learned and analytic alike): each scenario's LEARNER_PARAMS, as BenchMARL's
#: SwarmTask applies them (rendezvous' message actions bounded by 10 instead of 1e6; see
#: swarm_marl.scenarios.rendezvous.LEARNER_MESSAGE_BOUND for why)
SCENARIO_PARAMS: dict[str, dict[str, Any]] = {
    name: dict(get_scenario(name).LEARNER_PARAMS) for name in swarm_marl.scenario_names()
    if get_scenario(name).LEARNER_PARAMS}


@dataclass
class Args:
    """The benchmark card: BenchMARL MAPPO/IPPO/MASAC × MLP/GNN and SB3 PPO on every scenario,
    against the analytic laws (see the module docstring of train.benchmark)."""

    out: str = "results/card"
    """output folder (card.md, card.json, marl_eval/, plots/, runs/)"""
    scenarios: str = ",".join(SCENARIOS)
    """comma list of scenarios"""
    algorithms: str = ",".join(ALGORITHMS)
    """comma list of mappo, ippo, masac (BenchMARL) and sb3_ppo (train.ppo)"""
    models: str = ",".join(MODELS)
    """comma list of policy models: mlp, gnn (sb3_ppo has mlp only)"""
    seeds: str = "3"
    """training seeds: N (0..N-1), A-B, or a comma list"""
    frames: int = 130_000
    """training budget per run in frames (swarm-steps; SB3 gets frames * n_agents agent-steps);
    BenchMARL rounds it to whole iterations of --frames-per-batch"""
    n_agents: int = 10
    """robots per swarm in training and in the main evaluation"""
    max_cycles: int | None = None
    """episode length in steps (training and evaluation); default: each scenario's own horizon,
    which its best law finishes within (aggregation 500, obstacles 1000, path_following 1000,
    rendezvous 500)"""
    scenario_version: int | None = None
    """the scenario version of every cell (default: each scenario's latest); an earlier version
    only rewrites a card from its finished runs (--no-train), e.g. the committed v0 card"""
    eval_episodes: int = 10
    """evaluation episodes per policy at n_agents (seeds 1000, 1001, ...)"""
    scale_agents: str = "10,30,100"
    """comma list of swarm sizes for the scale-generalization evaluation"""
    scale_episodes: int = 5
    """evaluation episodes per policy at every other size of --scale-agents"""
    n_envs: int = 10
    """swarms collected in parallel by BenchMARL (on- and off-policy)"""
    frames_per_batch: int = 2000
    """frames collected per BenchMARL iteration (one policy update for MAPPO/IPPO)"""
    curve_points: int = 10
    """about this many in-training evaluations per BenchMARL run (the sample-efficiency curve)"""
    curve_episodes: int = 10
    """episodes of each in-training evaluation"""
    lr: float = 3e-4
    """learning rate of every algorithm (BenchMARL's default is 5e-5)"""
    mlp_cells: str = "64,64"
    """hidden layers of the MLP policies and of every critic (and SB3's net_arch)"""
    gnn_head: str = "64,64"
    """hidden layers of the per-robot MLP head after the GNN layer ('': gnn_config's bare GATv2
    layer, whose linear logits overflow the squashed Gaussian to NaN on rendezvous)"""
    ppo_epochs: int = 10
    """MAPPO/IPPO passes over each batch (BenchMARL's on_policy_n_minibatch_iters)"""
    ppo_minibatch: int = 400
    """MAPPO/IPPO minibatch size in frames"""
    ppo_lambda: float = 0.9
    """MAPPO/IPPO GAE λ (BenchMARL's default)"""
    ppo_normalize_advantage: bool = True
    """MAPPO/IPPO standardise the advantages of each minibatch (train.benchmarl_ppo; BenchMARL
    1.5's loss does not, and then MAPPO does not leave the level of random on aggregation)"""
    ppo_clip_grad: float = 5.0
    """MAPPO/IPPO gradient-norm clip (BenchMARL's default)"""
    ppo_tanh_normal: bool = True
    """MAPPO/IPPO squash the Gaussian into the action bounds (BenchMARL's default); off: a plain
    Gaussian whose out-of-range actions the env clips (and the evaluation too)"""
    sac_steps: int = 70
    """MASAC gradient steps per iteration (off_policy_n_optimizer_steps)"""
    sac_batch: int = 256
    """MASAC minibatch size in frames (off_policy_train_batch_size)"""
    sb3_num_swarms: int = 16
    """swarms of SB3's vectorized env"""
    sb3_n_steps: int = 128
    """SB3 PPO steps per rollout and swarm"""
    sb3_batch_size: int = 256
    """SB3 PPO minibatch size (agent-steps)"""
    sb3_n_epochs: int = 10
    """SB3 PPO passes over each rollout"""
    train: bool = True
    """train the runs not finished yet; --no-train writes the card from the finished runs only
    (a long card can be read while it runs; the others are listed in card.md as pending)"""
    torch_threads: int = 1
    """torch.set_num_threads of every run (one is fastest for these small networks on a shared
    CPU)"""
    jobs: int = 0
    """runs trained at once, each in its own worker process (0: one per CPU core, at most one
    per 5 GiB of memory: a MASAC run on rendezvous keeps about 4 GB of replay memory; 1: one
    after the other in this process). Every run seeds itself, so the results do not depend on
    it"""
    quick: bool = False
    """tiny budget for a smoke test: every option left at its default takes its QUICK value"""
    progress: bool = False
    """force the progress bar (default: shown when stderr is a terminal)"""
    quiet: bool = False
    """no progress bar and no per-run messages"""


#: what --quick puts in place of the options left at their defaults
QUICK: dict[str, Any] = dict(
    seeds="2", frames=200, n_agents=4, max_cycles=10, eval_episodes=2, scale_agents="4,8",
    scale_episodes=2, n_envs=10, frames_per_batch=100, curve_points=2, curve_episodes=2,
    ppo_epochs=1, ppo_minibatch=100, sac_steps=2, sac_batch=64, sb3_num_swarms=4, sb3_n_steps=8,
    sb3_batch_size=64, sb3_n_epochs=1)

#: options that change what a run trains (a result written with other values is trained again)
TRAIN_KEYS = ("frames", "n_agents", "max_cycles", "n_envs", "frames_per_batch", "curve_points",
              "curve_episodes", "lr", "mlp_cells", "gnn_head", "ppo_epochs", "ppo_minibatch",
              "ppo_lambda", "ppo_normalize_advantage", "ppo_clip_grad", "ppo_tanh_normal",
              "sac_steps", "sac_batch", "sb3_num_swarms", "sb3_n_steps", "sb3_batch_size",
              "sb3_n_epochs")


# ---------------------------------------------------------------------------------------------
# options
# ---------------------------------------------------------------------------------------------
def _resolve(args: Args) -> Args:
    """Apply --quick to the options left at their defaults; validate the lists."""
    if args.quick:
        defaults = Args()
        args = dataclasses.replace(args, **{k: v for k, v in QUICK.items()
                                            if getattr(args, k) == getattr(defaults, k)})
    for name, allowed in (("scenarios", SCENARIOS), ("algorithms", ALGORITHMS), ("models", MODELS)):
        bad = [x for x in _list(getattr(args, name)) if x not in allowed]
        if bad or not _list(getattr(args, name)):
            raise ValueError(f"--{name} must be a comma list of {list(allowed)}, got "
                             f"{getattr(args, name)!r}")
    if args.frames < 1 or args.frames_per_batch < 1 or args.n_envs < 1:
        raise ValueError("--frames, --frames-per-batch and --n-envs must be >= 1")
    if args.jobs < 0:
        raise ValueError(f"--jobs must be >= 0 (0: one per CPU core), got {args.jobs}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise ValueError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    if args.scenario_version is not None:
        for sc in _list(args.scenarios):
            versions = scenario_versions(sc)
            if args.scenario_version not in versions:
                raise ValueError(f"--scenario-version must be one of {versions} for {sc!r}, got "
                                 f"{args.scenario_version}")

    return args


#: memory per worker that --jobs 0 plans for: a MASAC run on rendezvous keeps a replay memory
#: of about 4 GB at the default budget
WORKER_MEMORY = 5 << 30


def _default_jobs() -> int:
    """One worker per CPU core, at most one per :data:`WORKER_MEMORY` of physical memory."""
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # no sysconf (Windows): cores only
        return _cpus()
    return max(1, min(_cpus(), memory // WORKER_MEMORY))


def _n_workers(args: Args, todo: int) -> int:
    """Worker processes for ``todo`` pending tasks: ``--jobs`` (0: :func:`_default_jobs`), at
    most one per task."""
    jobs = args.jobs or _default_jobs()
    return max(1, min(jobs, todo))


def _list(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def _seeds(text: str) -> list[int]:
    text = text.strip()
    if "," in text:
        return [int(s) for s in text.split(",") if s.strip()]
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return list(range(int(text)))


def _cells(text: str) -> list[int]:
    return [int(s) for s in _list(text)]


def _train_kwargs(args: Args, scenario: str) -> dict[str, Any]:
    """The scenario parameters of training and of the main evaluation (with
    :data:`SCENARIO_PARAMS`)."""
    n = args.n_agents
    horizon = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    return {"n_agents": n, **horizon, "max_neighbors": min(n - 1, 16),
            **SCENARIO_PARAMS.get(scenario, {})}


def scenario_version(args: Args, scenario: str) -> int:
    """The version of ``scenario`` the card runs (``--scenario-version`` or the latest)."""
    return get_scenario(scenario).version if args.scenario_version is None else \
        args.scenario_version


def env_name(args: Args, scenario: str) -> str:
    """The registered name the card's environments of ``scenario`` are built from: the
    scenario's own (its latest version) or ``<scenario>_v<N>`` with ``--scenario-version``."""
    return scenario if args.scenario_version is None else f"{scenario}_v{args.scenario_version}"


#: what an evaluation records, in the evaluation fingerprint: 2 = success and safety cost per
#: episode (docs/theory.md §7.7) beside the return; runs evaluated before are re-evaluated from
#: their weights, not retrained
EVAL_METRICS = 2


def _scale_ns(args: Args) -> list[int]:
    return sorted({args.n_agents, *_cells(args.scale_agents)})


def _eval_kwargs(base: dict, n: int) -> dict:
    """The env of the evaluation at n: the training parameters (``max_neighbors`` included) with
    n robots; λ2 (a dense eigen-decomposition per step) only at the training n."""
    return {**base, "n_agents": n} if n == base["n_agents"] else \
        {**base, "n_agents": n, "compute_lambda2": False}


def _eval_seeds(args: Args, n: int) -> list[int]:
    k = args.eval_episodes if n == args.n_agents else args.scale_episodes
    return list(range(EVAL_SEED0, EVAL_SEED0 + k))


def _cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def _fingerprints(args: Args, job: dict) -> tuple[dict, dict]:
    train = {k: getattr(args, k) for k in TRAIN_KEYS}
    train.update({k: job[k] for k in ("scenario", "algorithm", "model", "seed")})
    train["scenario_version"] = scenario_version(args, job["scenario"])
    train["task_kwargs"] = job.get("task_kwargs")
    if job["algorithm"] == "sb3_ppo":  # BenchMARL's settings do not touch the SB3 run
        for k in ("n_envs", "frames_per_batch", "curve_points", "curve_episodes", "gnn_head",
                  "ppo_epochs", "ppo_minibatch", "sac_steps", "sac_batch"):
            train.pop(k)
    else:
        for k in ("sb3_num_swarms", "sb3_n_steps", "sb3_batch_size", "sb3_n_epochs"):
            train.pop(k)
    ev = {"eval_episodes": args.eval_episodes, "scale_agents": _scale_ns(args),
          "scale_episodes": args.scale_episodes, "eval_seed0": EVAL_SEED0,
          "metrics": EVAL_METRICS}
    return train, ev


def _jobs(args: Args) -> list[dict]:
    jobs = []
    for sc in _list(args.scenarios):
        base = _train_kwargs(args, sc)
        for algo in _list(args.algorithms):
            for model in _list(args.models):
                if algo == "sb3_ppo" and model != "mlp":
                    continue
                for seed in _seeds(args.seeds):
                    jobs.append({"scenario": sc, "algorithm": algo, "model": model, "seed": seed,
                                 "label": f"{algo}/{model}", "task_kwargs": base,
                                 "name": f"{sc}__{algo}_{model}__{seed}"})
    return jobs


def _show_progress(args: Args) -> bool:
    if args.quiet:
        return False
    return args.progress or sys.stderr.isatty()


def _set_threads(threads: int) -> None:
    """torch.set_num_threads (in this process, and in every worker when it starts)."""
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
