"""The card's options and what they fix: the :class:`Args` dataclass (``--help``), the constants
(cells, table columns, :data:`QUICK`, the scenario parameters of every cell), their resolution
(:func:`_resolve`: ``--quick``, validation), the seed and swarm-size lists, the environment of
training and evaluation, the list of runs and their fingerprints (what a finished run was trained
and evaluated with), and the process settings (workers, torch threads, progress bar)."""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import swarm_marl
from swarm_marl.scenarios import get_scenario, scenario_versions
from train.evaluate import REFERENCE_POLICIES

#: BenchMARL's algorithms (one run per seed, MLP and GNN policies)
BENCHMARL_ALGORITHMS = ("mappo", "ippo", "masac")
#: train.jax_ppo's algorithms (one job per scenario trains every seed of the cell in one
#: vectorized program; MLP policies only)
JAX_ALGORITHMS = ("jax_ippo", "jax_mappo")
ALGORITHMS = (*BENCHMARL_ALGORITHMS, "sb3_ppo", *JAX_ALGORITHMS)
#: algorithms that have the ``mlp`` model only
MLP_ONLY = ("sb3_ppo", *JAX_ALGORITHMS)
MODELS = ("mlp", "gnn")
SCENARIOS = ("aggregation", "obstacles", "path_following", "rendezvous")
#: the reference policies evaluated beside the laws (train.evaluate's): ``random`` (uniform
#: actions; 0 of the aggregate score) and ``zero`` (the swarm stands still where it starts)
REFERENCES = REFERENCE_POLICIES
#: the suffix of the no-communication ablation's rows (``mappo/mlp+nocomm``): the same trained
#: weights evaluated with every message they send zeroed (see train.benchmark.evaluation.NoComm)
NOCOMM = "+nocomm"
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
    """The benchmark card: BenchMARL MAPPO/IPPO/MASAC × MLP/GNN, SB3 PPO and JAX IPPO/MAPPO (MLP)
    on every scenario, against the analytic laws (see the module docstring of train.benchmark)."""

    out: str = "results/card"
    """output folder (card.md, card.json, marl_eval/, plots/, runs/)"""
    scenarios: str = ",".join(SCENARIOS)
    """comma list of scenarios"""
    algorithms: str = ",".join(ALGORITHMS)
    """comma list of mappo, ippo, masac (BenchMARL), sb3_ppo (train.ppo), jax_ippo and jax_mappo
    (train.jax_ppo)"""
    models: str = ",".join(MODELS)
    """comma list of policy models: mlp, gnn (sb3_ppo, jax_ippo and jax_mappo have mlp only)"""
    seeds: str = "3"
    """training seeds of the BenchMARL and SB3 cells: N (0..N-1), A-B, or a comma list"""
    jax_seeds: str = "10"
    """training seeds of the JAX cells (same forms; 0: no JAX cells); every seed of a cell
    trains in one program, one job per scenario and algorithm"""
    jax_args: str = ""
    """further train.jax_ppo options of the JAX cells, e.g. --jax-args='--lr 3e-4 --epochs 10'
    (with '=': the value starts with --); default: its own defaults, which keep their lr 1e-3
    whatever --lr says; the card sets the scenario, seeds, budget, robots, horizon, env
    parameters, hidden sizes, devices and output itself"""
    frames: int = 130_000
    """training budget per run in frames (swarm-steps; SB3 gets frames * n_agents agent-steps);
    BenchMARL rounds it to whole iterations of --frames-per-batch"""
    jax_frames: int | None = None
    """training budget per JAX run in frames, on every scenario; default: the scenario's
    JAX_BUDGET_FACTOR × --frames, so 325,000 on aggregation (2.5), 650,000 on path_following
    and rendezvous (5) and 1,300,000 on obstacles (10) at the default 130,000: train.jax_ppo's
    IPPO on aggregation plateaus from about 200,000 frames (docs/jax.md), the obstacle and path
    tasks still rose by 0.05-0.12 of their score's range over the last fifth of 325,000, JAX
    MAPPO on obstacles by 0.225 over the last fifth of 650,000, JAX IPPO on rendezvous by 0.157
    over the last fifth of 325,000 (evaluation curve), and issue 22 asks every JAX cell to be
    trained to a plateau (the card's plateau figure checks it per cell)"""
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
    """learning rate of the BenchMARL and SB3 cells (BenchMARL's default is 5e-5; the JAX cells
    keep train.jax_ppo's, see --jax-args)"""
    mlp_cells: str = "64,64"
    """hidden layers of the MLP policies and of every critic (SB3's net_arch, train.jax_ppo's
    --hidden)"""
    gnn_layer: str = "transformer"
    """the GNN policies' message-passing layer (swarm_marl.envs.benchmarl_tasks.gnn_config):
    transformer (a robot's own features through their own weight, relative positions in the
    messages), graphconv (BenchMARL's default layer, mean aggregation) or gatv2 (an
    attention-weighted average of a robot's and its neighbours' features: the v0 card's, which
    does not learn at the card's budget; docs/tuning.md, seventh pass)"""
    gnn_head: str = "64,64"
    """hidden layers of the per-robot MLP head after the GNN layer ('': gnn_config's bare layer;
    with GATv2 its linear logits overflow the squashed Gaussian to NaN on rendezvous)"""
    ppo_epochs: int = 10
    """MAPPO/IPPO passes over each batch (BenchMARL's on_policy_n_minibatch_iters)"""
    ppo_minibatch: int = 50
    """MAPPO/IPPO minibatch size in frames: 50 frames (500 robot-steps) make 10 × 40 = 400
    gradient steps per 2000-frame batch, 0.2 per frame, about half SB3 PPO's 0.39 (issue 22's
    comparable update budget; docs/tuning.md's fifth pass: at SB3's own count, 25, MAPPO did no
    better and a run cost twice as long); BenchMARL's and the v0 card's: 400"""
    ppo_lambda: float = 0.95
    """MAPPO/IPPO GAE λ (SB3's; BenchMARL's default and the v0 card's: 0.9)"""
    ppo_normalize_advantage: bool = True
    """MAPPO/IPPO standardise the advantages of each minibatch (train.benchmarl_ppo; BenchMARL
    1.5's loss does not, and then MAPPO does not leave the level of random on aggregation)"""
    ppo_clip_grad: float = 0.5
    """MAPPO/IPPO gradient-norm clip (SB3's; BenchMARL's default and the v0 card's: 5)"""
    ppo_tanh_normal: bool = False
    """MAPPO/IPPO squash the Gaussian into the action bounds (BenchMARL's default and the v0
    card's); off (default, as SB3): a plain Gaussian whose out-of-range actions the env clips
    (and the evaluation too)"""
    ppo_orthogonal_init: bool = True
    """MAPPO/IPPO start from SB3's orthogonal init (gain √2 on hidden layers, 0.01 on the
    policy's output, 1 on the critic's, biases 0; train.benchmarl_ppo); off: PyTorch's default
    init, as BenchMARL and the v0 card"""
    ppo_state_independent_std: bool = True
    """MAPPO/IPPO's Gaussian scale is exp(log_std), one learned parameter per action entry
    initialised at 0 (SB3's); off: BenchMARL's scale from the policy's output (biased softplus),
    as the v0 card"""
    adam_eps: float = 1e-5
    """MAPPO/IPPO's Adam ε (SB3's; BenchMARL's and the v0 card's 1e-6); MASAC keeps
    BenchMARL's"""
    sac_steps: int = 70
    """MASAC gradient steps per iteration (off_policy_n_optimizer_steps)"""
    sac_batch: int = 256
    """MASAC minibatch size in frames (off_policy_train_batch_size)"""
    sac_alpha_init: float = 1.0
    """MASAC's initial entropy weight α (BenchMARL's 1.0); no value searched both moves and
    returns more than standing still at the card's budget (docs/tuning.md)"""
    sac_tau: float = 0.005
    """MASAC's Polyak weight of the target Q-nets' soft update (BenchMARL's polyak_tau)"""
    sac_share_param_critic: bool = True
    """MASAC's robots share one centralised Q-net (BenchMARL's share_param_critic): its one
    output, the same for every robot, is fit to every robot's own reward; off: one centralised
    Q-net per robot (each on the joint observation and action), each fit to its robot's
    reward"""
    sb3_num_swarms: int = 16
    """swarms of SB3's vectorized env"""
    sb3_n_steps: int = 128
    """SB3 PPO steps per rollout and swarm"""
    sb3_batch_size: int = 256
    """SB3 PPO minibatch size (agent-steps)"""
    sb3_n_epochs: int = 10
    """SB3 PPO passes over each rollout"""
    comm_ablation: bool = True
    """on a scenario with a message channel (rendezvous), also evaluate every learned run with
    the messages it sends zeroed (rows <cell>+nocomm; no training); --no-comm-ablation: a card
    without them (e.g. one written before them)"""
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
    seeds="2", jax_seeds="0", frames=200, n_agents=4, max_cycles=10, eval_episodes=2, scale_agents="4,8",
    scale_episodes=2, n_envs=10, frames_per_batch=100, curve_points=2, curve_episodes=2,
    ppo_epochs=1, ppo_minibatch=100, sac_steps=2, sac_batch=64, sb3_num_swarms=4, sb3_n_steps=8,
    sb3_batch_size=64, sb3_n_epochs=1,
    jax_args="--n-envs 2 --rollout-steps 10 --epochs 1 --minibatches 2 --chunks 1")
#: train.jax_ppo options the card sets itself (--jax-args may not name them)
JAX_CARD_OPTIONS = ("--scenario", "--algorithm", "--seeds", "--total-agent-steps", "--n-agents",
                    "--max-cycles", "--env-kwargs", "--hidden", "--devices", "--eval-episodes",
                    "--out", "--resume", "--no-resume", "--progress", "--no-progress")

#: options that change what a run trains (a result written with other values is trained again)
#: MASAC's options that BenchMARL fixes by default (alpha_init, polyak_tau): a MASAC run's
#: training fingerprint records them only where --sac-alpha-init / --sac-tau leave these
MASAC_DEFAULTS = {"sac_alpha_init": 1.0, "sac_tau": 0.005, "sac_share_param_critic": True}
#: MAPPO/IPPO's options added after runs were trained with BenchMARL's values: a MAPPO/IPPO
#: run's training fingerprint records them only where the options leave these
PPO_DEFAULTS = {"ppo_orthogonal_init": False, "ppo_state_independent_std": False,
                "adam_eps": 1e-6}
#: the GNN policies' options added after GNN runs were trained (with these values): a GNN run's
#: training fingerprint records them only where the options leave these
GNN_DEFAULTS = {"gnn_layer": "gatv2"}
#: the options of TRAIN_KEYS an SB3 run does not read (BenchMARL's), left out of its fingerprint
SB3_IGNORES = ("n_envs", "frames_per_batch", "curve_points", "curve_episodes", "gnn_head",
               "ppo_epochs", "ppo_minibatch", "ppo_lambda", "ppo_normalize_advantage",
               "ppo_clip_grad", "ppo_tanh_normal", "sac_steps", "sac_batch")
TRAIN_KEYS = ("frames", "n_agents", "max_cycles", "n_envs", "frames_per_batch", "curve_points",
              "curve_episodes", "lr", "mlp_cells", "gnn_head", "ppo_epochs", "ppo_minibatch",
              "ppo_lambda", "ppo_normalize_advantage", "ppo_clip_grad", "ppo_tanh_normal",
              "sac_steps", "sac_batch", "sb3_num_swarms", "sb3_n_steps", "sb3_batch_size",
              "sb3_n_epochs")


# ---------------------------------------------------------------------------------------------
# options
# ---------------------------------------------------------------------------------------------
def _resolve(args: Args, given: frozenset[str] | None = None) -> Args:
    """Apply --quick to the options not set (``given``: the fields the command line set, to
    any value; None: those equal to their defaults count as not set); validate the lists."""
    if args.quick:
        defaults = Args()
        args = dataclasses.replace(args, **{
            k: v for k, v in QUICK.items()
            if (k not in given if given is not None else getattr(args, k) == getattr(defaults, k))})
    for name, allowed in (("scenarios", SCENARIOS), ("algorithms", ALGORITHMS), ("models", MODELS)):
        bad = [x for x in _list(getattr(args, name)) if x not in allowed]
        if bad or not _list(getattr(args, name)):
            raise ValueError(f"--{name} must be a comma list of {list(allowed)}, got "
                             f"{getattr(args, name)!r}")
    if args.frames < 1 or args.frames_per_batch < 1 or args.n_envs < 1:
        raise ValueError("--frames, --frames-per-batch and --n-envs must be >= 1")
    if args.jax_frames is not None and args.jax_frames < 1:
        raise ValueError(f"--jax-frames must be >= 1 (or left out: the scenario's factor "
                         f"{JAX_BUDGET_FACTOR} x --frames), got {args.jax_frames}")
    if args.jobs < 0:
        raise ValueError(f"--jobs must be >= 0 (0: one per CPU core), got {args.jobs}")
    named = [o for o in JAX_CARD_OPTIONS
             if any(t == o or t.startswith(o + "=") for t in shlex.split(args.jax_args))]
    if named:
        raise ValueError(f"--jax-args may not set {named}: the card sets them (its own options "
                         "--seeds/--jax-seeds, --jax-frames, --n-agents, --max-cycles, --mlp-cells)")
    if has_jax_cells(args):
        from train.jax_ppo import check_args

        for algo in JAX_ALGORITHMS:
            check_args(jax_args(args, SCENARIOS[0], algo, [0], "."))
    if "gnn" in _list(args.models):
        from swarm_marl.envs.benchmarl_tasks import GNN_LAYERS

        if args.gnn_layer not in GNN_LAYERS:
            raise ValueError(f"--gnn-layer must be one of {', '.join(GNN_LAYERS)}, got "
                             f"{args.gnn_layer!r}")
    if not args.adam_eps > 0:  # also NaN
        raise ValueError(f"--adam-eps must be > 0, got {args.adam_eps}")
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
    """``(training, evaluation)`` fingerprints of a run: the options that fix what it trains
    and how it is evaluated. A JAX run's training fingerprint is train.jax_ppo's own
    (:func:`jax_fingerprint`), with which the trainer skips it too."""
    ev = {"eval_episodes": args.eval_episodes, "scale_agents": _scale_ns(args),
          "scale_episodes": args.scale_episodes, "eval_seed0": EVAL_SEED0,
          "metrics": EVAL_METRICS}
    if job["algorithm"] != "analytic" and comm_ablation(args, job["scenario"]):
        ev["comm_ablation"] = NOCOMM
    if job["algorithm"] in JAX_ALGORITHMS:
        return jax_fingerprint(args, job["scenario"], job["algorithm"], job["seed"]), ev
    train = {k: getattr(args, k) for k in TRAIN_KEYS}
    train.update({k: job[k] for k in ("scenario", "algorithm", "model", "seed")})
    train["scenario_version"] = scenario_version(args, job["scenario"])
    train["task_kwargs"] = job.get("task_kwargs")
    if job["algorithm"] == "sb3_ppo":  # BenchMARL's settings do not touch the SB3 run
        for k in SB3_IGNORES:
            train.pop(k)
    else:
        for k in ("sb3_num_swarms", "sb3_n_steps", "sb3_batch_size", "sb3_n_epochs"):
            train.pop(k)
    # recorded where they leave BenchMARL's values, so runs trained before the options keep
    # their fingerprints
    defaults = {"masac": MASAC_DEFAULTS, "mappo": PPO_DEFAULTS, "ippo": PPO_DEFAULTS}
    defaults = {**defaults.get(job["algorithm"], {}),
                **(GNN_DEFAULTS if job["model"] == "gnn" else {})}
    for k, default in defaults.items():
        if getattr(args, k) != default:
            train[k] = getattr(args, k)
    return train, ev


def _jobs(args: Args) -> list[dict]:
    """The card's units of training, in order: one per scenario × algorithm × model × seed,
    except the JAX cells: one job per scenario × algorithm over every seed of --jax-seeds
    (``seeds`` and ``names``: one run folder per seed)."""
    jobs = []
    for sc in _list(args.scenarios):
        base = _train_kwargs(args, sc)
        for algo in _list(args.algorithms):
            for model in _list(args.models):
                if algo in MLP_ONLY and model != "mlp":
                    continue
                cell = {"scenario": sc, "algorithm": algo, "model": model,
                        "label": f"{algo}/{model}", "task_kwargs": base}
                if algo in JAX_ALGORITHMS:
                    seeds = _seeds(args.jax_seeds)
                    if seeds:
                        jobs.append({**cell, "seeds": seeds, "name": f"{sc}__{algo}_{model}",
                                     "names": [f"{sc}__{algo}_{model}__{s}" for s in seeds]})
                    continue
                for seed in _seeds(args.seeds):
                    jobs.append({**cell, "seed": seed, "name": f"{sc}__{algo}_{model}__{seed}"})
    return jobs


def cell_labels(args: Args) -> list[str]:
    """Every row label of the learned cells, in the card's order: ``<algorithm>/<model>`` for
    each cell of --algorithms × --models (the MLP-only algorithms once), then, where the
    no-communication ablation runs (:func:`comm_ablation` on some scenario), the same labels
    with the :data:`NOCOMM` suffix."""
    labels = [f"{a}/{m}" for a in _list(args.algorithms) for m in _list(args.models)
              if not (a in MLP_ONLY and m != "mlp")
              and (a not in JAX_ALGORITHMS or _seeds(args.jax_seeds))]
    if any(comm_ablation(args, sc) for sc in _list(args.scenarios)):
        labels += [label + NOCOMM for label in labels]
    return labels


# ---------------------------------------------------------------------------------------------
# the message channel, the JAX cells, the update budget
# ---------------------------------------------------------------------------------------------
#: :func:`has_message_channel`'s answers per scenario
_CHANNELS: dict[str, bool] = {}


def has_message_channel(scenario: str) -> bool:
    """Whether the robots of ``scenario`` send messages in their actions (an action block
    ``message``, :meth:`Rendezvous.action_slices`) that others observe."""
    if scenario not in _CHANNELS:
        import swarm_marl

        env = swarm_marl.parallel_env(scenario)
        slices = getattr(env.scenario, "action_slices", None)
        _CHANNELS[scenario] = slices is not None and "message" in slices()
        env.close()
    return _CHANNELS[scenario]


def comm_ablation(args: Args, scenario: str) -> bool:
    """Whether the card evaluates the learned runs of ``scenario`` also without messages
    (``--comm-ablation`` and a scenario with a message channel)."""
    return bool(args.comm_ablation) and has_message_channel(env_name(args, scenario))


def _seed_text(seeds: list[int]) -> str:
    """train.jax_ppo's --seeds for exactly ``seeds`` (one seed s is ``s-s``: ``s`` alone
    means seeds 0..s-1)."""
    return f"{seeds[0]}-{seeds[0]}" if len(seeds) == 1 else ",".join(map(str, seeds))


def has_jax_cells(args: Args) -> bool:
    """Whether the card has JAX cells: a JAX algorithm in --algorithms and some --jax-seeds."""
    return bool(_seeds(args.jax_seeds)) and any(a in JAX_ALGORITHMS
                                                  for a in _list(args.algorithms))


#: the JAX cells' budget per run, in multiples of --frames, per scenario, where --jax-frames is
#: not given: the path task (horizon 1000) gets twice aggregation's (at 2.5 × the card's 130,000
#: frames its JAX cells still rose by 5-12 % of the score's range over the last fifth of
#: training, issue 22's plateau figure), the obstacle task four times (at 5 × JAX MAPPO still
#: rose by 22.5 % on its training episodes) and rendezvous twice (at 2.5 × JAX IPPO's
#: evaluation curve still rose by 15.7 %)
JAX_BUDGET_FACTOR = {"aggregation": 2.5, "obstacles": 10.0, "path_following": 5.0,
                     "rendezvous": 5.0}
#: the factor of a scenario the table does not name (a registered third-party scenario)
JAX_BUDGET_FACTOR_DEFAULT = 2.5


def jax_frames(args: Args, scenario: str) -> int:
    """Frames per JAX run on ``scenario``: ``--jax-frames``, or the scenario's
    :data:`JAX_BUDGET_FACTOR` × ``--frames`` (:data:`JAX_BUDGET_FACTOR_DEFAULT` for a
    scenario it does not name)."""
    return args.jax_frames if args.jax_frames is not None else \
        int(round(JAX_BUDGET_FACTOR.get(scenario, JAX_BUDGET_FACTOR_DEFAULT) * args.frames))


def jax_argv(args: Args, scenario: str, algorithm: str, seeds: list[int], runs: str | Path
             ) -> list[str]:
    """The train.jax_ppo command line of one JAX cell: the card's env (:func:`_train_kwargs`:
    n_agents, max_cycles, max_neighbors, the scenario's learner parameters), its budget
    (:func:`jax_frames` × n_agents agent-steps, rounded up to whole updates), its MLP sizes, the seeds,
    one host device (one worker per core, and the same grouping of the seeds on every machine),
    no evaluation of its own (the card evaluates), then --jax-args."""
    base = _train_kwargs(args, scenario)
    env_kwargs = {k: v for k, v in base.items() if k not in ("n_agents", "max_cycles")}
    argv = ["--scenario", scenario, "--algorithm", algorithm.removeprefix("jax_"),
            "--seeds", _seed_text(seeds),
            "--total-agent-steps", str(jax_frames(args, scenario) * args.n_agents),
            "--n-agents", str(args.n_agents), "--env-kwargs", json.dumps(env_kwargs),
            "--hidden", args.mlp_cells, "--devices", "1", "--eval-episodes", "0",
            "--out", str(runs), "--no-progress"]
    if "max_cycles" in base:
        argv += ["--max-cycles", str(base["max_cycles"])]
    return argv + shlex.split(args.jax_args)


def jax_args(args: Args, scenario: str, algorithm: str, seeds: list[int], runs: str | Path):
    """:class:`train.jax_ppo.Args` of :func:`jax_argv` (a ValueError where --jax-args holds
    something train.jax_ppo does not take)."""
    from train.cli import parse_args
    from train.jax_ppo import Args as JaxArgs

    try:
        return parse_args(JaxArgs, jax_argv(args, scenario, algorithm, seeds, runs))
    except SystemExit:  # argparse's answer to an unknown option (its message is on stderr)
        raise ValueError(f"--jax-args {args.jax_args!r}: not train.jax_ppo options (python -m "
                         "train.jax_ppo --help lists them)") from None


def jax_fingerprint(args: Args, scenario: str, algorithm: str, seed: int) -> dict:
    """train.jax_ppo's training fingerprint of one seed of a JAX cell (``train_fp`` in its
    ``result.json``)."""
    from train.jax_ppo import train_fingerprint

    return train_fingerprint(jax_args(args, scenario, algorithm, [seed], "."), seed)


def update_budget(args: Args, algorithm: str, scenario: str = SCENARIOS[0]) -> dict[str, Any]:
    """How much gradient computation a run of ``algorithm`` gets from the card's options.

    A gradient step is one optimizer step on one minibatch (every network of the algorithm
    steps once: actor and critic, and MASAC's temperature). Frames are swarm-steps of
    ``n_agents`` robots, each frame ``n_agents`` agent-steps of experience.

    * BenchMARL MAPPO/IPPO: ``ppo_epochs × ceil(frames_per_batch / minibatch)`` steps per
      iteration of ``frames_per_batch`` frames, minibatches of ``min(ppo_minibatch,
      frames_per_batch)`` frames (BenchMARL's loop);
    * BenchMARL MASAC: ``sac_steps`` steps per iteration, ``sac_batch`` frames each, sampled
      from the replay memory;
    * SB3 PPO: ``n_epochs × ceil(num_swarms · n_steps · n_agents / batch_size)`` steps per
      rollout of ``num_swarms · n_steps`` frames, ``batch_size`` agent-steps each (SB3's last
      minibatch of a pass holds the remainder);
    * JAX IPPO/MAPPO: ``epochs × minibatches`` steps per update of ``n_envs · rollout_steps``
      frames (train.jax_ppo's options, with --jax-args), ``n_envs · rollout_steps /
      minibatches`` frames each; their budget depends on ``scenario`` (:func:`jax_frames`), the
      rate does not.

    Returns ``grad_steps_per_frame``, ``frames_per_grad_step`` (the minibatch in frames),
    ``agent_steps_per_grad_step``, ``grad_steps_per_update``, ``frames_per_update``,
    ``updates`` (iterations of the whole budget), ``grad_steps`` (in all), ``epochs`` (passes
    over each frame collected; MASAC: the expected number of times a frame is sampled,
    ``grad_steps_per_frame × frames_per_grad_step``) and ``rule`` (the formula, in words).
    """
    n = args.n_agents
    if algorithm in ("mappo", "ippo"):
        fpb = args.frames_per_batch
        mb = min(args.ppo_minibatch, fpb)
        per_update, frames_update, mb_frames = args.ppo_epochs * -(-fpb // mb), fpb, mb
        updates = max(1, round(args.frames / fpb))
        rule = "ppo_epochs × ceil(frames_per_batch / ppo_minibatch) / frames_per_batch"
    elif algorithm == "masac":
        fpb = args.frames_per_batch
        per_update, frames_update, mb_frames = args.sac_steps, fpb, args.sac_batch
        updates = max(1, round(args.frames / fpb))
        rule = "sac_steps / frames_per_batch"
    elif algorithm == "sb3_ppo":
        frames_update = args.sb3_num_swarms * args.sb3_n_steps
        per_update = args.sb3_n_epochs * -(-frames_update * n // args.sb3_batch_size)
        mb_frames = args.sb3_batch_size / n
        updates = -(-args.frames // frames_update)
        rule = ("sb3_n_epochs × ceil(sb3_num_swarms · sb3_n_steps · n_agents / sb3_batch_size) "
                "/ (sb3_num_swarms · sb3_n_steps)")
    elif algorithm in JAX_ALGORITHMS:
        from train.jax_ppo import updates_per_chunk

        ja = jax_args(args, scenario, algorithm, [0], ".")
        frames_update = ja.n_envs * ja.rollout_steps
        per_update = ja.epochs * ja.minibatches
        mb_frames = frames_update / ja.minibatches
        per_chunk, chunks = updates_per_chunk(ja, n)
        updates = per_chunk * chunks
        rule = "epochs × minibatches / (n_envs · rollout_steps) (train.jax_ppo)"
    else:
        raise ValueError(f"no update budget for {algorithm!r}; one of {list(ALGORITHMS)}")
    per_frame = per_update / frames_update
    return {"grad_steps_per_frame": per_frame, "frames_per_grad_step": float(mb_frames),
            "agent_steps_per_grad_step": float(mb_frames * n),
            "grad_steps_per_update": int(per_update), "frames_per_update": int(frames_update),
            "updates": int(updates), "grad_steps": int(updates * per_update),
            "epochs": float(per_frame * mb_frames), "rule": rule}


def _show_progress(args: Args) -> bool:
    if args.quiet:
        return False
    return args.progress or sys.stderr.isatty()


def _set_threads(threads: int) -> None:
    """torch.set_num_threads (in this process, and in every worker when it starts)."""
    import torch

    if threads > 0:
        torch.set_num_threads(threads)


def exit_with_parent(parent: int) -> bool:
    """Have the kernel stop this process (SIGTERM) when its parent exits (Linux'
    ``PR_SET_PDEATHSIG``), and exit now if ``parent`` is already gone: a card's worker must not
    go on training after its card process was stopped, into run folders a restarted card trains
    too. Returns whether the signal is set (False off Linux, where nothing is done)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    import signal

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(1, int(signal.SIGTERM), 0, 0, 0) != 0:  # 1: PR_SET_PDEATHSIG
        return False
    if os.getppid() != parent:  # the parent exited before the signal was set
        os._exit(1)
    return True


def _worker_init(threads: int, parent: int) -> None:
    """Every card worker's start: torch's threads (:func:`_set_threads`) and an exit with the
    card process (:func:`exit_with_parent`)."""
    _set_threads(threads)
    exit_with_parent(parent)
