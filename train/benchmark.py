"""The benchmark card: BenchMARL's MAPPO, IPPO and MASAC, each with an MLP and a GNN policy, and
SB3 PPO, on every scenario, evaluated on the same seeded episodes as the thesis' analytic laws.

    python -m train.benchmark                          # the whole card (results/card: 158 min, 2 cores)
    python -m train.benchmark --quick --out /tmp/card  # every cell on a tiny budget (~1-2 min)
    python -m train.benchmark --scenarios aggregation,obstacles --algorithms mappo,masac \\
        --models gnn --seeds 5 --frames 300000
    python -m train.benchmark --help                   # every option, with its default

Cells
-----
One run per scenario × algorithm × model × training seed (seeds ``0 .. S-1``):

* ``mappo``, ``ippo``, ``masac`` (BenchMARL, through
  :class:`swarm_marl.envs.benchmarl_tasks.SwarmTask` on the native TorchRL env), each with two
  policies: ``mlp`` (BenchMARL's ``MlpConfig``) and ``gnn``
  (:func:`swarm_marl.envs.benchmarl_tasks.gnn_config` at the scenario's visibility radius: a
  GATv2 layer on the visibility graph built from ``("agents", "pos")``, followed by a per-robot
  MLP head, ``--gnn-head``). The critics are MLPs (centralised for MAPPO and MASAC, local for
  IPPO). Parameters are shared by all robots, so one policy serves any n.
* ``sb3_ppo`` (model ``mlp`` only): the existing :mod:`train.ppo` route (Stable-Baselines3, one
  policy for every robot), the continuity row with the project's earlier results.

Every run of a scenario sees the same environment: ``n_agents`` robots (default 10),
``max_cycles`` steps per episode (default 200), ``max_neighbors`` = ``min(n_agents - 1, 16)``
neighbour slots, the scenario's other defaults, and on ``rendezvous`` ``message_bound=10``
(:data:`SCENARIO_PARAMS`: the default bound of the message actions, 1e6, makes a learner's
squashed Gaussian broadcast messages of ~1e5 that the receivers observe; the consensus law's
returns and consensus error are the same with 10 at n = 10, 30 and 100).

Why the GNN has a head: ``gnn_config``'s bare GATv2 layer (``--gnn-head ''``) maps the
observation linearly to the action distribution's parameters; on ``rendezvous`` (the ``round``
counter up to 200, 9 × 35 message entries) the first MAPPO iteration drives its weights to NaN.
With the Tanh MLP head (as in the MLP policy) every scenario trains.

Budget and training settings
----------------------------
``--frames`` is the budget of every run, counted as BenchMARL counts: one frame is one step of
one swarm of n robots (SB3 counts agent-steps, so its run gets ``frames · n_agents`` timesteps:
the same experience). BenchMARL runs collect ``--frames-per-batch`` frames per iteration from
``--n-envs`` swarms (2000 = 10 swarms × one 200-step episode) and evaluate ``--curve-episodes``
episodes every ``iterations / --curve-points`` iterations (the curves). BenchMARL's defaults are
kept except where a 2-core CPU budget or learning at all needs otherwise (all are options):

* MAPPO and IPPO standardise each minibatch's advantages (:mod:`train.benchmarl_ppo`;
  ``--no-ppo-normalize-advantage`` restores BenchMARL 1.5's loss). Without it MAPPO does not
  leave the level of ``random`` on ``aggregation``: same seed, 2000-frame iterations, 10 passes
  of 200-frame minibatches, its training episodes averaged -88 over the last ten of 80
  iterations (160k frames) against -63 with it (both -83 over the first ten; random: -77, the
  best law: -42, both from the README's SB3 table);
* learning rate 3e-4 (SB3's; BenchMARL's 5e-5 barely moves in a budget this small), MLPs of 64-64
  cells (SB3's ``net_arch``, so the SB3 row has the same network);
* PPO iterations of 2000 frames (BenchMARL: 6000), so that a run makes 65 policy updates, each 10
  passes over the batch in minibatches of 400 frames (50 gradient steps; BenchMARL: 45 passes of
  400, 675 steps per 6000 frames);
* MASAC 70 gradient steps of 256 frames per 2000-frame iteration (about 9 uses of each frame;
  BenchMARL: 1000 steps of 128 per 6000) with a replay memory of ``min(frames, 10^6)`` frames
  (every frame of the run; on rendezvous, 396 observation floats per robot, about 4 GB at the
  default budget);
* one torch thread per run.

Runs train in ``--jobs`` worker processes (default: one per CPU core), each with
``--torch-threads`` threads (default 1). The default ``--frames 130000`` card took 158 min of
wall time on 2 cores here, in two sittings (68 runs as three processes, then 16 as two); its
runs' own timers sum to 385 min of training and 18 min of evaluation. The evaluation costs
about 10 s per learned run (10 episodes at n = 10, 5 each at 30 and 100) and 10-60 s per
scenario for the laws. ``card.md`` reports the wall time each run took, and the total.

Evaluation on the same footing as the analytic laws
---------------------------------------------------
Every trained policy, every analytic law applicable to the scenario
(:func:`train.compare.applicable_baselines`), ``random`` and ``zero`` (:data:`REFERENCES`) play
the same seeded episodes
(seeds 1000, 1001, ...: ``env.reset(seed=s)`` draws the same start for all of them) of the
PettingZoo env through :func:`train.evaluate.evaluate`, so every number comes from the same
metric definitions (return; swarm radius, collisions, connectivity; minimum clearance and
contacts; cross/along-track error; consensus error; see ``python -m train.evaluate --help``).
A BenchMARL policy acts through :class:`BenchmarlPolicy`: its trained weights in a policy rebuilt
for the episode's n, deterministic actions (``ExplorationType.DETERMINISTIC``), the robots'
observations from the PettingZoo env with their positions (``env.positions``) as
``("agents", "pos")`` (the GNN's visibility graph), as the TorchRL env lays them out in training
(``tests/test_benchmark_card.py`` checks that it gives the actions of BenchMARL's own policy).
``card.json`` keeps, per episode, a digest of the first observation every policy was shown and
of the start positions: they are the same for every policy on a seed.

The tables give mean ± 95 % CI (Student t, :func:`train.evaluate.summarize`): over training seeds
for the learned rows (each seed's value is its mean over the evaluation episodes; the
``episodes`` column then counts seeds), over the evaluation episodes for the laws, ``random``
and ``zero``.
The learning curves are BenchMARL's own evaluations during training (its ``create_json``
output: ``--curve-episodes`` unseeded episodes, deterministic actions); SB3's curve is its
training episodes' return (``rollout/ep_rew_mean``, stochastic actions).

Scale generalization
--------------------
The policies trained at ``n_agents`` play ``--scale-agents`` robots (default 10, 30, 100;
``--scale-episodes`` episodes each, λ2 not computed) next to the laws at the same n. Every env of
a scenario keeps the training ``max_neighbors``, so the observation layout is the training one
and the GNN and the MLP both take any n. :func:`scale_reason` compares the layouts field by
field; a cell where they differ is reported as not applicable, naming the fields: on
``rendezvous`` the observation carries the robot's one-hot id (n entries) and the consensus
messages (3n + 2m + 1 floats each, n - 1 message slots), and the action holds a message of
that size, so no learned policy runs there at another n. A law that needs one neighbour slot
per robot (``gazi_passino``) gets ``max_neighbors = n - 1`` at that n (same seeded starts; the
card says so under the table).

Aggregate score
---------------
Per task, a run's mean evaluation return is normalised to ``(R - R_random) / (R_best_law -
R_random)``: 0 is ``random``, 1 the best analytic law on that task (both on the same seeded
episodes). The aggregate of an algorithm × model is the mean over tasks of its mean over seeds;
its 95 % interval is a stratified bootstrap (2000 resamples of the seeds within each task, numpy).
``zero`` (every action 0: the swarm stands still where it starts) has a row too, resampled over
its episodes: the level a policy that learned not to move gets.
BenchMARL's ``benchmarl.eval_results`` is not used: it needs ``id-marl-eval``, which pins
``pandas==1.4.4`` (no wheel for Python 3.11; its source build fails here), and ``rliable`` 1.2,
the interval library under it, fails to import beside pandas 3 (its ``arch`` 7.2 dependency
raises a ``TypeError`` at import). The marl-eval JSON files are written all the same, for
marl-eval where it installs.

Outputs (under ``--out``, default ``results/card``)
---------------------------------------------------
* ``card.md``: the budget (frames and wall time per run and in total), one table per scenario at
  the training n with its curves and trajectories, the aggregate score, the scale tables.
* ``card.json``: the same numbers, every episode's metrics and start digests, the config, the
  package versions.
* ``marl_eval/<scenario>__<algorithm>_<model>__<seed>.json``: BenchMARL's marl-eval JSON of each
  run (``create_json=True``), its algorithm key renamed ``<algorithm>_<model>`` so that the MLP
  and GNN runs merge; ``marl_eval/all.json``: the card's runs merged.
* ``plots/<scenario>_curves.png`` (sample efficiency: mean evaluation return vs frames, the laws
  and random as horizontal lines), ``plots/<scenario>_trajectories.png`` (every policy from the
  same seeded start), ``plots/<scenario>_scale.png`` (return vs n),
  ``plots/aggregate_score.png``.
* ``runs/<scenario>__<algorithm>_<model>__<seed>/``: ``result.json``, the weights
  (``policy.pt``, or SB3's ``model.zip``), ``trajectory.npz``, BenchMARL's folder (csv logs) or
  SB3's TensorBoard logs; ``runs/<scenario>__analytic/result.json``: the laws' and random's
  episodes.

Resuming: each finished run writes its ``result.json`` atomically, last; a rerun skips every run
whose result was written with the same settings (an interrupted run starts again). When only the
evaluation settings changed, the saved weights are evaluated again without training. A run whose
training raises (e.g. NaN actions) is recorded as failed, listed in ``card.md`` and skipped on a
rerun (delete its folder to try again); the card goes on. Every file is written atomically
(:mod:`train.common_io`). ``--no-train`` writes the card from the runs finished so far, without
training the others (listed in ``card.md`` as pending): a long card can be read while it runs,
e.g. from another process on the same ``--out``.

``--quick`` replaces every option left at its default by a tiny value (:data:`QUICK`: 2 seeds,
4 robots, 10-step episodes, 2 iterations of 100 frames, 2 evaluation episodes, scale n = 4, 8):
every cell runs end to end in well under a minute here, numbers meaningless. Progress bar (one
over all runs): shown when stderr is a terminal; ``--progress`` forces it, ``--quiet`` hides it
and the per-run lines.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import os
import platform
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

import swarm_marl
from swarm_marl.scenarios import get_scenario
from train.common import atomic_write_json, parse_args
from train.common_io import atomic_write, atomic_write_text
from train.evaluate import REFERENCE_POLICIES, PolicySpec, evaluate, markdown_table, summarize

__all__ = ["Args", "BenchmarlPolicy", "QUICK", "main", "scale_reason"]

ALGORITHMS = ("mappo", "ippo", "masac", "sb3_ppo")
MODELS = ("mlp", "gnn")
SCENARIOS = ("aggregation", "obstacles", "path_following", "rendezvous")
#: the reference policies evaluated beside the laws (train.evaluate's): ``random`` (uniform
#: actions; 0 of the aggregate score) and ``zero`` (the swarm stands still where it starts)
REFERENCES = REFERENCE_POLICIES
#: first evaluation seed (train.compare's convention); episode i of every policy uses 1000 + i
EVAL_SEED0 = 1000
#: table columns, in order (those a scenario does not report are dropped)
COLUMNS = ["return", "radius_final", "e_norm_final", "min_distance", "collisions",
           "connected_frac", "lambda2_mean", "effort", "converge_steps", "min_clearance", "contacts",
           "reached_goal", "time_to_goal", "cross_track", "along_track", "consensus_error"]
SCALE_COLUMNS = ["return", "radius_final", "collisions", "connected_frac", "min_clearance",
                 "contacts", "reached_goal", "cross_track", "along_track", "consensus_error"]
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
    max_cycles: int = 200
    """episode length in steps (training and evaluation)"""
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
    return {"n_agents": n, "max_cycles": args.max_cycles, "max_neighbors": min(n - 1, 16),
            **SCENARIO_PARAMS.get(scenario, {})}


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


# ---------------------------------------------------------------------------------------------
# scale generalization: is the observation layout independent of n?
# ---------------------------------------------------------------------------------------------
_REASONS: dict[tuple, str | None] = {}


def scale_reason(scenario: str, base: dict, n: int) -> str | None:
    """``None`` when a policy trained with the env ``base`` can act at n robots (same
    observation and action layout with the same ``max_neighbors``), else why not."""
    key = (scenario, json.dumps(base, sort_keys=True), n)
    if key in _REASONS:
        return _REASONS[key]
    reason = None
    if base["max_neighbors"] > n - 1:
        reason = (f"{n} robots have fewer than the {base['max_neighbors']} neighbour slots of "
                  "the training layout")
    elif n != base["n_agents"]:
        e0 = swarm_marl.parallel_env(scenario, **base)
        e1 = swarm_marl.parallel_env(scenario, **_eval_kwargs(base, n))
        f0 = {f.name: tuple(f.shape) for f in e0.observation_layout.fields}
        f1 = {f.name: tuple(f.shape) for f in e1.observation_layout.fields}
        changed = [f"{k} {_shape(f0.get(k))} -> {_shape(f1.get(k))}"
                   for k in sorted(set(f0) | set(f1)) if f0.get(k) != f1.get(k)]
        a0 = e0.action_space(e0.possible_agents[0]).shape
        a1 = e1.action_space(e1.possible_agents[0]).shape
        if a0 != a1:
            changed.append(f"action {_shape(a0)} -> {_shape(a1)}")
        if changed:
            reason = (f"observation/action layout depends on n (max_neighbors fixed at "
                      f"{base['max_neighbors']}): " + ", ".join(changed))
        e0.close()
        e1.close()
    _REASONS[key] = reason
    return reason


def _shape(s) -> str:
    return "absent" if s is None else "×".join(str(x) for x in s) or "()"


# ---------------------------------------------------------------------------------------------
# BenchMARL
# ---------------------------------------------------------------------------------------------
def _mlp(args: Args, cells: str | None = None):
    from benchmarl.models import MlpConfig

    cfg = MlpConfig.get_from_yaml()
    cfg.num_cells = _cells(args.mlp_cells if cells is None else cells)
    return cfg


def _gnn(args: Args, visibility_radius: float):
    """:func:`~swarm_marl.envs.benchmarl_tasks.gnn_config` (a GATv2 layer on the visibility
    graph), followed by a per-robot MLP head of ``args.gnn_head`` cells (Tanh) unless empty."""
    from benchmarl.models import SequenceModelConfig

    from swarm_marl.envs.benchmarl_tasks import gnn_config

    gnn = gnn_config(visibility_radius)
    head = _cells(args.gnn_head)
    if not head:
        return gnn
    return SequenceModelConfig(model_configs=[gnn, _mlp(args, args.gnn_head)],
                               intermediate_sizes=[head[0]])


def _experiment(algorithm: str, model: str, scenario: str, task_kwargs: dict, seed: int,
                args: Args, folder: Path, frames: int, policy_only: bool = False):
    """A BenchMARL ``Experiment`` of the card's settings (``policy_only``: the smallest one that
    builds the policy for ``task_kwargs``, nothing collected, logged or evaluated)."""
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
    from benchmarl.experiment import Experiment, ExperimentConfig

    from swarm_marl.envs.benchmarl_tasks import SwarmTask

    algo_cfg = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[algorithm]
    algorithm_config = algo_cfg.get_from_yaml()
    task = SwarmTask[scenario.upper()].get_task(dict(task_kwargs))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.lr = args.lr
    if algorithm in ("mappo", "ippo"):
        from train.benchmarl_ppo import from_benchmarl

        algorithm_config = from_benchmarl(
            algorithm_config, lmbda=args.ppo_lambda, use_tanh_normal=bool(args.ppo_tanh_normal),
            normalize_advantage=bool(args.ppo_normalize_advantage))
        cfg.clip_grad_val = args.ppo_clip_grad
    cfg.render = False
    cfg.checkpoint_interval, cfg.checkpoint_at_end = 0, False
    cfg.save_folder = str(folder)
    if policy_only:
        cfg.loggers, cfg.create_json, cfg.evaluation = [], False, False
        cfg.evaluation_episodes = 1
        fpb, envs = 1, 1
        cfg.off_policy_memory_size = 16
    else:
        cfg.loggers, cfg.create_json, cfg.evaluation = ["csv"], True, True
        cfg.evaluation_episodes = args.curve_episodes
        fpb, envs = args.frames_per_batch, args.n_envs
        cfg.off_policy_memory_size = min(frames, 1_000_000)
    iters = max(1, round(frames / fpb))
    cfg.max_n_frames = iters * fpb
    cfg.evaluation_interval = fpb * max(1, iters // max(args.curve_points, 1))
    cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = fpb
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = envs
    cfg.on_policy_n_minibatch_iters = args.ppo_epochs
    cfg.on_policy_minibatch_size = min(args.ppo_minibatch, fpb)
    cfg.off_policy_n_optimizer_steps = args.sac_steps
    cfg.off_policy_train_batch_size = args.sac_batch
    radius = swarm_marl.parallel_env(scenario, **task_kwargs).params.visibility_radius
    model_cfg = _mlp(args) if model == "mlp" else _gnn(args, radius)
    return Experiment(task=task, algorithm_config=algorithm_config, model_config=model_cfg,
                      critic_model_config=_mlp(args), seed=seed, config=cfg)


class BenchmarlPolicy:
    """A trained BenchMARL policy as a :func:`train.evaluate.run_episode` policy.

    ``build(env, seed)`` returns ``act(observations) -> actions`` for a PettingZoo env of any n
    whose observation layout is the training one: the policy module is rebuilt for that n (the
    parameters, shared by all robots, do not depend on n) with the trained weights; it acts
    deterministically on the robots' observations, with their positions ``env.positions`` as
    ``("agents", "pos")`` (the GNN's visibility graph) and velocities as ``("agents", "vel")``,
    as the TorchRL env lays them out in training. Robots that finished keep their last
    observation from the engine, as in training.

    Args:
        label: row name, e.g. ``"mappo/gnn"``.
        algorithm, model, scenario: the cell.
        task_kwargs: the scenario parameters of training.
        state_dict: the trained policy's ``state_dict()``.
        args: the card's options (network sizes).
    """

    def __init__(self, label: str, algorithm: str, model: str, scenario: str, task_kwargs: dict,
                 state_dict: dict, args: Args) -> None:
        self.label = label
        self.algorithm, self.model, self.scenario = algorithm, model, scenario
        self.task_kwargs = dict(task_kwargs)
        self.state_dict = state_dict
        self.args = args
        self._modules: dict[int, Any] = {}

    def module(self, n: int):
        """The policy module for n robots, with the trained weights."""
        if n not in self._modules:
            with tempfile.TemporaryDirectory(prefix="card_policy_") as tmp, _silent():
                exp = _experiment(self.algorithm, self.model, self.scenario,
                                  _eval_kwargs(self.task_kwargs, n) | {"compute_lambda2": False},
                                  0, self.args, Path(tmp), 1, policy_only=True)
                policy = exp.policy
                policy.load_state_dict(self.state_dict)
                try:
                    exp.close()
                except Exception:  # noqa: BLE001 - nothing was collected; closing is tidiness
                    pass
            policy.eval()
            self._modules[n] = policy
        return self._modules[n]

    def build(self, env, seed: int) -> Callable[[dict], dict]:
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        n = env.params.n_agents
        module = self.module(n)
        index = env._index
        space = env.action_space(env.possible_agents[0])
        # an unsquashed Gaussian's mean may leave the bounds: clipped as the env clips in training
        low, high = space.low, space.high

        def act(obs: dict) -> dict:
            x = np.array(env.engine.obs[0], dtype=np.float32)
            for a, o in obs.items():
                x[index[a]] = o
            # as the TorchRL env lays them out; a GNN finds ("agents", "pos") in the input by
            # name (it is not an observation in the task's spec), an MLP reads only the
            # observation
            group = {"observation": torch.from_numpy(x)[None],
                     "pos": torch.as_tensor(env.positions, dtype=torch.float32)[None],
                     "vel": torch.as_tensor(env.velocities, dtype=torch.float32)[None]}
            td = TensorDict({"agents": TensorDict(group, batch_size=[1, n])}, batch_size=[1])
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                action = np.clip(module(td).get(("agents", "action"))[0].numpy(), low, high)
            return {a: action[index[a]] for a in obs}

        return act


class _Relabel:
    """A policy under another row name (SB3's ``ppo:PATH`` becomes ``sb3_ppo/mlp``)."""

    def __init__(self, inner, label: str) -> None:
        self.inner, self.label = inner, label

    def build(self, env, seed):
        return self.inner.build(env, seed)


class _Recorded:
    """Wraps a policy; keeps a digest of the start (positions) and of the first observation it
    is shown on each seed."""

    def __init__(self, inner) -> None:
        self.inner, self.label = inner, inner.label
        self.starts: dict[int, str] = {}
        self.positions: dict[int, str] = {}

    def build(self, env, seed):
        self.positions[seed] = _digest({"pos": env.positions})
        act = self.inner.build(env, seed)

        def first(obs):
            if seed not in self.starts:
                self.starts[seed] = _digest(obs)
            return act(obs)

        return first


def _digest(obs: dict) -> str:
    arr = np.stack([np.asarray(obs[a], np.float32) for a in sorted(obs)])
    return hashlib.sha1(arr.tobytes()).hexdigest()[:16]


class _silent:
    """Silence BenchMARL's per-run progress bar, torchrl's INFO logs and library warnings."""

    def __enter__(self):
        import benchmarl.experiment.experiment as bexp

        self._bexp, self._tqdm = bexp, bexp.tqdm
        bexp.tqdm = lambda *a, **k: self._tqdm(*a, **{**k, "disable": True})
        self._log = logging.getLogger("torchrl")
        self._level = self._log.level
        self._log.setLevel(logging.WARNING)
        self._warn = warnings.catch_warnings()
        self._warn.__enter__()
        warnings.simplefilter("ignore")
        return self

    def __exit__(self, *exc):
        self._warn.__exit__(*exc)
        self._log.setLevel(self._level)
        self._bexp.tqdm = self._tqdm
        return False


def _train_benchmarl(job: dict, args: Args, run_dir: Path) -> dict:
    """Train one BenchMARL run; returns the policy's state_dict, the curve, the marl-eval JSON."""
    folder = run_dir / "benchmarl"
    shutil.rmtree(folder, ignore_errors=True)  # what an interrupted attempt left
    folder.mkdir(parents=True)
    with _silent():
        exp = _experiment(job["algorithm"], job["model"], job["scenario"], job["task_kwargs"],
                          job["seed"], args, folder, args.frames)
        t0 = time.time()
        exp.run()
        train_s = time.time() - t0
    marl = json.loads((Path(exp.folder_name) / f"{exp.name}.json").read_text())
    run = marl["swarm_marl"][job["scenario"]][exp.algorithm_name][f"seed_{job['seed']}"]
    steps = sorted((v for k, v in run.items() if k.startswith("step_")),
                   key=lambda v: v["step_count"])
    curve = {"frames": [int(s["step_count"]) for s in steps],
             "return": [float(np.mean(s["return"])) for s in steps]}
    # the algorithm key names the model too, so that the card's files merge
    renamed = {"swarm_marl": {job["scenario"]: {f"{job['algorithm']}_{job['model']}": {
        f"seed_{job['seed']}": run}}}}
    return {"state_dict": exp.policy.state_dict(), "train_s": train_s,
            "frames": int(exp.total_frames), "curve": curve, "marl_eval": renamed,
            "benchmarl_folder": str(Path(exp.folder_name).relative_to(run_dir))}


def _load_benchmarl_policy(job: dict, args: Args, run_dir: Path) -> BenchmarlPolicy:
    import torch

    state = torch.load(run_dir / "policy.pt", map_location="cpu", weights_only=True)
    return BenchmarlPolicy(job["label"], job["algorithm"], job["model"], job["scenario"],
                           job["task_kwargs"], state, args)


# ---------------------------------------------------------------------------------------------
# SB3 PPO (the train.ppo route)
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# evaluation
# ---------------------------------------------------------------------------------------------
def _evaluate_all(scenario: str, policy, base: dict, args: Args, learned: bool) -> dict:
    """Episodes of ``policy`` at every n of the card: ``{"episodes": {n: rows}, "starts":
    {n: {seed: digest}}, "not_applicable": {n: reason}}`` (n as strings, JSON keys)."""
    out: dict[str, dict] = {"episodes": {}, "starts": {}, "start_positions": {},
                            "env_kwargs": {}, "not_applicable": {}, "eval_failed": {}}
    for n in _scale_ns(args):
        reason = scale_reason(scenario, base, n) if learned else None
        if reason:
            out["not_applicable"][str(n)] = reason
            continue
        kw = _eval_kwargs(base, n)
        rec = _Recorded(policy)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                rows = evaluate(scenario, [rec], _eval_seeds(args, n), kw, progress=False)
            except ValueError as exc:
                if learned and n != base["n_agents"]:  # e.g. NaN actions far from training
                    out["eval_failed"][str(n)] = f"{type(exc).__name__}: {exc}"[:400]
                    continue
                if learned or kw["max_neighbors"] == n - 1:
                    raise
                # a law that needs a slot per robot (gazi_passino) sees every robot: the same
                # seeded start (positions), a longer observation
                kw = {**kw, "max_neighbors": n - 1}
                rec = _Recorded(policy)
                rows = evaluate(scenario, [rec], _eval_seeds(args, n), kw, progress=False)
        out["episodes"][str(n)] = rows
        out["starts"][str(n)] = {str(s): d for s, d in rec.starts.items()}
        out["start_positions"][str(n)] = {str(s): d for s, d in rec.positions.items()}
        out["env_kwargs"][str(n)] = kw
    return out


def _rollout(scenario: str, policy, seed: int, kwargs: dict) -> np.ndarray:
    """Positions ``(T + 1, n, d)`` of one seeded episode."""
    env = swarm_marl.parallel_env(scenario, **kwargs)
    obs, _ = env.reset(seed=seed)
    act = policy.build(env, seed)
    traj = [env.positions]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while env.agents:
            obs, *_ = env.step(act({a: obs[a] for a in env.agents}))
            traj.append(env.positions)
    env.close()
    return np.stack(traj)


def _save_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def _save_torch(path: Path, obj) -> None:
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


# ---------------------------------------------------------------------------------------------
# one run, resumable
# ---------------------------------------------------------------------------------------------
def _fingerprints(args: Args, job: dict) -> tuple[dict, dict]:
    train = {k: getattr(args, k) for k in TRAIN_KEYS}
    train.update({k: job[k] for k in ("scenario", "algorithm", "model", "seed")})
    train["task_kwargs"] = job.get("task_kwargs")
    if job["algorithm"] == "sb3_ppo":  # BenchMARL's settings do not touch the SB3 run
        for k in ("n_envs", "frames_per_batch", "curve_points", "curve_episodes", "gnn_head",
                  "ppo_epochs", "ppo_minibatch", "sac_steps", "sac_batch"):
            train.pop(k)
    else:
        for k in ("sb3_num_swarms", "sb3_n_steps", "sb3_batch_size", "sb3_n_epochs"):
            train.pop(k)
    ev = {"eval_episodes": args.eval_episodes, "scale_agents": _scale_ns(args),
          "scale_episodes": args.scale_episodes, "eval_seed0": EVAL_SEED0}
    return train, ev


def _run(job: dict, args: Args, out: Path, work: bool = True) -> tuple[dict | None, str]:
    """Train (unless done) and evaluate one run; returns its result and what was done
    (``"skipped"``, ``"evaluated"``, ``"trained"`` or ``"failed"``: training raised, e.g. on
    NaN actions; the result then holds ``failed``, the error, and a rerun skips it too: delete
    the run's folder to try again; with ``--no-train``, ``(None, "pending")`` for a run whose
    training has not finished with the current settings). With ``work=False`` a run that needs
    training or evaluation is left alone: ``(None, "todo")``."""
    run_dir = out / "runs" / job["name"]
    path = run_dir / "result.json"
    train_fp, eval_fp = _fingerprints(args, job)
    old = json.loads(path.read_text()) if path.exists() else None
    if not args.train and (old is None or old.get("train_fp") != train_fp):
        return None, "pending"
    if old is not None and old.get("train_fp") == train_fp and (
            old.get("eval_fp") == eval_fp or "failed" in old):
        return old, "skipped"
    if not work:
        return None, "todo"
    facts = {**{k: job[k] for k in ("scenario", "algorithm", "model", "seed", "label")},
             "train_fp": train_fp, "eval_fp": eval_fp, "task_kwargs": job["task_kwargs"]}
    sb3 = job["algorithm"] == "sb3_ppo"
    weights = run_dir / ("model.zip" if sb3 else "policy.pt")
    if old is not None and old.get("train_fp") == train_fp and weights.exists():
        result = {k: old[k] for k in ("train_s", "frames", "curve", "benchmarl_folder")
                  if k in old}
        policy = _sb3_policy(job, run_dir) if sb3 else _load_benchmarl_policy(job, args, run_dir)
        done = "evaluated"
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        for stale in ("result.json", "policy.pt", "trajectory.npz"):
            (run_dir / stale).unlink(missing_ok=True)
        (out / "marl_eval" / f"{job['name']}.json").unlink(missing_ok=True)
        t0 = time.time()
        try:
            if sb3:
                result = _train_sb3(job, args, run_dir)
                policy = _sb3_policy(job, run_dir)
            else:
                result = _train_benchmarl(job, args, run_dir)
                _save_torch(weights, result.pop("state_dict"))
                atomic_write_json(result.pop("marl_eval"),
                                  out / "marl_eval" / f"{job['name']}.json")
                policy = _load_benchmarl_policy(job, args, run_dir)
        except Exception as exc:  # noqa: BLE001 - one diverged run must not end a 3-hour card
            failed = {**facts, "failed": f"{type(exc).__name__}: {exc}"[:400],
                      "train_s": time.time() - t0, "eval_s": 0.0}
            atomic_write_json(failed, path)
            return failed, "failed"
        done = "trained"
    t0 = time.time()
    ev = _evaluate_all(job["scenario"], policy, job["task_kwargs"], args, learned=True)
    traj = _rollout(job["scenario"], policy, EVAL_SEED0, job["task_kwargs"])
    _save_npz(run_dir / "trajectory.npz", positions=traj, seed=np.array(EVAL_SEED0))
    result.update(ev)
    result.update(facts, eval_s=time.time() - t0, weights=weights.name,
                  written=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    atomic_write_json(result, path)  # last: its presence marks the run finished
    return result, done


def _analytic(scenario: str, args: Args, out: Path, work: bool = True) -> tuple[dict | None, str]:
    """:data:`REFERENCES` and every applicable law at every n of the card (cached like a run; with
    ``work=False``, ``(None, "todo")`` where it is not cached)."""
    from train.compare import applicable_baselines

    base = _train_kwargs(args, scenario)
    path = out / "runs" / f"{scenario}__analytic" / "result.json"
    fp = {"task_kwargs": base, "references": list(REFERENCES),
          **_fingerprints(args, {"scenario": scenario, "algorithm": "analytic", "model": "-",
                                 "seed": -1})[1]}
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("fp") == fp:
            return old, "skipped"
    if not work:
        return None, "todo"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        laws = applicable_baselines(scenario, base)
    t0 = time.time()
    policies = {}
    for name in [*REFERENCES, *laws]:
        policies[name] = _evaluate_all(scenario, PolicySpec(name), base, args, learned=False)
    result = {"scenario": scenario, "laws": laws, "policies": policies, "fp": fp,
              "eval_s": time.time() - t0}
    atomic_write_json(result, path)
    return result, "trained"


# ---------------------------------------------------------------------------------------------
# the card
# ---------------------------------------------------------------------------------------------
def _seed_mean(label: str, seed: int, rows: list[dict], n: int | None = None) -> dict:
    """One row per training seed: each metric's mean over the episodes that report it."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in ("policy", "seed") and k not in keys]
    rec: dict[str, Any] = {"policy": label, "seed": seed}
    if n is not None:
        rec["n"] = n
    for k in keys:
        vals = [r[k] for r in rows if k in r]
        rec[k] = float(np.mean(vals))
    return rec


def _columns(summary: list[dict], wanted: list[str]) -> list[str]:
    return [c for c in wanted if any(c in rec for rec in summary)]


def _aggregate(per_task: dict[str, dict[str, list[float]]], labels: list[str],
               rng: np.random.Generator) -> dict[str, dict]:
    """Mean over tasks of the mean over seeds, with a stratified bootstrap 95 % interval."""
    out = {}
    for label in labels:
        tasks = [np.asarray(per_task[t][label]) for t in per_task if per_task[t].get(label)]
        if not tasks:
            continue
        mean = float(np.mean([t.mean() for t in tasks]))
        boots = np.mean([t[rng.integers(0, len(t), (BOOTSTRAP, len(t)))].mean(1) for t in tasks],
                        axis=0)
        lo, hi = np.percentile(boots, [2.5, 97.5])
        out[label] = {"mean": mean, "low": float(lo), "high": float(hi), "tasks": len(tasks)}
    return out


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


def _summary_tables(card: dict, scenarios: list[str], labels: list[str], ns: list[int],
                    n0: int) -> list[str]:
    """Markdown lines: mean return ± 95 % CI of every policy on every scenario at n0, then
    the mean return at every n of the scale evaluation (one column per scenario)."""
    present = {rec["policy"] for sc in scenarios for rec in card["scenarios"][sc]["summary"]}
    policies = [label for label in labels if label in present]  # runs that failed: none
    for sc in scenarios:
        policies += [rec["policy"] for rec in card["scenarios"][sc]["summary"]
                     if rec["policy"] not in policies]

    def cell(recs, policy, n=None, ci=True):
        for rec in recs:
            if rec["policy"] == policy and (n is None or rec["n"] == n):
                if not ci:
                    return _fmt(rec["return"])
                if rec.get("return_n", 2) < 2:  # one seed (a partial card): no interval
                    return f"{_fmt(rec['return'])} (1 seed)"
                return f"{_fmt(rec['return'])} ± {_fmt(rec['return_ci95'])}"
        return "–"

    head = "| policy | " + " | ".join(scenarios) + " |"
    rule = "|---|" + "---:|" * len(scenarios)
    lines = ["## Summary", "",
             f"Mean episode return ± 95 % CI at n = {n0} (learned: over training seeds; laws, "
             "random and zero: over episodes; – : not applicable or not run). Best analytic law per "
             "scenario: " + ", ".join(f"{sc} **{card['scenarios'][sc]['best_law']}**"
                                      for sc in scenarios) + ".", "", head, rule]
    for pol in policies:
        lines.append(f"| {pol} | " + " | ".join(cell(card["scenarios"][sc]["summary"], pol)
                                              for sc in scenarios) + " |")
    lines += ["", f"Mean episode return at n = {' / '.join(map(str, ns))} (policies trained at "
              f"n = {n0}; the tables under Scale generalization have the intervals and the "
              "other metrics).", "", head, rule]
    for pol in policies:
        cells = []
        for sc in scenarios:
            recs = card["scenarios"][sc].get("scale", {}).get("summary", [])
            vals = [cell(recs, pol, n, ci=False) for n in ns]
            cells.append("–" if all(v == "–" for v in vals) else " / ".join(vals))
        lines.append(f"| {pol} | " + " | ".join(cells) + " |")
    return lines + [""]


def _write_card(args: Args, out: Path, results: list[dict], analytic: dict[str, dict],
                invocation: dict, argv: list[str] | None) -> dict:
    from train import card_plots

    scenarios = _list(args.scenarios)
    n0 = args.n_agents
    failed = [r for r in results if "failed" in r]
    results = [r for r in results if "failed" not in r]
    labels = [f"{a}/{m}" for a in _list(args.algorithms) for m in _list(args.models)
              if not (a == "sb3_ppo" and m != "mlp")]
    plots = out / "plots"
    card: dict[str, Any] = {"config": dataclasses.asdict(args), "scenarios": {}, "runs": [],
                            "invocation": invocation}
    cmd = "python -m train.benchmark " + " ".join(sys.argv[1:] if argv is None else argv)
    md = ["# swarm_marl benchmark card", "", f"Command: `{cmd.strip()}`", "",
          f"Environment of every run: `{json.dumps(_train_kwargs(args, ''))}` (other parameters: "
          f"the scenario's defaults; rendezvous: also `{json.dumps(SCENARIO_PARAMS['rendezvous'])}`, "
          "see `train.benchmark.SCENARIO_PARAMS`). "
          f"Training seeds {', '.join(map(str, _seeds(args.seeds)))}; evaluation on seeds "
          f"{EVAL_SEED0}–{EVAL_SEED0 + args.eval_episodes - 1} (the same starts for every policy). "
          "± is the 95 % CI: over training seeds for learned rows (the `episodes` column then "
          "counts seeds; each seed's value is its mean over the evaluation episodes), over "
          "episodes for the analytic laws and random.", ""]

    # budget -------------------------------------------------------------------------------
    md += ["## Budget", "",
           f"{args.frames} frames per run requested (one frame: one step of one swarm of {n0} "
           f"robots; SB3: {args.frames * n0} agent-steps). Wall time in seconds on "
           f"{platform.node() or 'this machine'} ({_cpus()} CPU cores), as each run recorded it "
           "(runs skipped on a rerun keep the time of the invocation that trained them).", "",
           "| algorithm/model | runs | frames per run | train s per run | frames/s | "
           "eval s per run |", "|---|---:|---:|---:|---:|---:|"]
    budget = {}
    for label in labels:
        rs = [r for r in results if r["label"] == label]
        if not rs:
            continue
        tr = np.array([r["train_s"] for r in rs])
        fr = np.array([r["frames"] for r in rs])
        ev = np.array([r["eval_s"] for r in rs])
        budget[label] = {"runs": len(rs), "frames": float(fr.mean()), "train_s": float(tr.mean()),
                         "fps": float(fr.sum() / max(tr.sum(), 1e-9)), "eval_s": float(ev.mean())}
        b = budget[label]
        md.append(f"| {label} | {b['runs']} | {b['frames']:.0f} | {b['train_s']:.1f} | "
                  f"{b['fps']:.0f} | {b['eval_s']:.1f} |")
    total_train = sum(r["train_s"] for r in results)
    total_eval = sum(r["eval_s"] for r in results) + sum(a["eval_s"] for a in analytic.values())
    md += ["", f"Total: training {total_train / 60:.1f} min, evaluation {total_eval / 60:.1f} min "
           f"(learned and analytic) over {len(results)} runs; this invocation took "
           f"{invocation['wall_s'] / 60:.1f} min with {invocation['workers']} worker "
           f"process(es) ({invocation['trained']} runs trained, "
           f"{invocation['evaluated']} re-evaluated, {invocation['skipped']} skipped, "
           f"{invocation['failed']} failed).", ""]
    if invocation.get("pending"):
        md += [f"**The card is partial: {len(invocation['pending'])} of "
               f"{len(invocation['pending']) + len(results) + len(failed)} runs are not trained "
               "yet** (written with `--no-train`; the same command without it trains them):", "",
               ", ".join(f"`{name}`" for name in invocation["pending"]), ""]
    if failed:
        md += [f"**{len(failed)} runs failed** (not in the tables; delete a run's folder under "
               "`runs/` to try it again):", ""]
        md += [f"* {r['scenario']} {r['label']} seed {r['seed']}: {r['failed']}" for r in failed]
        md.append("")
    card["budget"] = {"per_algorithm_model": budget, "total_train_s": total_train,
                      "total_eval_s": total_eval, "frames_requested": args.frames}

    # per scenario at the training n -------------------------------------------------------
    md += [f"## Results at n = {n0}", ""]
    per_task: dict[str, dict[str, list[float]]] = {}
    for sc in scenarios:
        an = analytic[sc]
        rows = []
        for ev in an["policies"].values():
            rows += ev["episodes"][str(n0)]
        rs = [r for r in results if r["scenario"] == sc]
        for label in labels:
            for r in sorted((r for r in rs if r["label"] == label), key=lambda r: r["seed"]):
                rows.append(_seed_mean(label, r["seed"], r["episodes"][str(n0)]))
        summary = summarize(rows)
        table = markdown_table(summary, metrics=_columns(summary, COLUMNS))
        ref = {rec["policy"]: rec["return"] for rec in summary if rec["policy"] not in labels}
        laws = {k: v for k, v in ref.items() if k not in REFERENCES}
        best = max(laws, key=laws.get) if laws else None
        # normalised scores per run (and per episode of the stand-still reference)
        scores: dict[str, list[float]] = {}
        denom = (laws[best] - ref["random"]) if best else 0.0
        if best and abs(denom) > 1e-9:
            for rec in rows:
                if rec["policy"] in labels or rec["policy"] == "zero":
                    scores.setdefault(rec["policy"], []).append(
                        (rec["return"] - ref["random"]) / denom)
            per_task[sc] = scores
        # curves, trajectories
        curves = {lab + (" (training returns)" if lab.startswith("sb3_") else ""):
                  [(r["curve"]["frames"], r["curve"]["return"]) for r in rs if r["label"] == lab]
                  for lab in labels}
        curves = {k: v for k, v in curves.items() if v}
        f_curves = card_plots.curves(plots / f"{sc}_curves.png", sc, curves, ref)
        f_traj = _trajectory_plot(sc, args, out, rs, labels, plots)
        md += [f"### {sc}", "", table, "",
               f"Best analytic law: **{best}**." if best else "No analytic law applies.", "",
               f"![{sc} curves](plots/{f_curves.name})", "",
               f"![{sc} trajectories](plots/{f_traj.name})", ""]
        card["scenarios"][sc] = {"summary": summary, "laws": an["laws"], "best_law": best,
                                 "normalised_return": scores,
                                 "starts": {name: ev["starts"] for name, ev in
                                            an["policies"].items()}}

    # aggregate score --------------------------------------------------------------------------
    agg = _aggregate(per_task, [*labels, "zero"], np.random.default_rng(0))
    card["aggregate"] = {"tasks": list(per_task), "scores": agg,
                         "definition": "mean over tasks of the per-seed mean of (R - R_random) / "
                                       "(R_best_law - R_random); stratified bootstrap 95 % "
                                       f"interval ({BOOTSTRAP} resamples of the seeds per task)"}
    md += ["## Aggregate score", "",
           f"Normalised return per task (0: random, 1: the task's best analytic law), mean over "
           f"the tasks {list(per_task)}; [low, high] is the stratified bootstrap 95 % interval "
           "(over training seeds; for `zero`, the swarm standing still, over its episodes).",
           "", "| algorithm/model | score | 95 % interval | " +
           " | ".join(per_task) + " |", "|---|---:|---:|" + "---:|" * len(per_task)]
    for label, s in agg.items():
        cells = [_fmt(float(np.mean(per_task[t][label]))) if per_task[t].get(label) else "–"
                 for t in per_task]
        md.append(f"| {label} | {_fmt(s['mean'])} | [{_fmt(s['low'])}, {_fmt(s['high'])}] | "
                  + " | ".join(cells) + " |")
    if agg:
        f_agg = card_plots.aggregate(plots / "aggregate_score.png", agg)
        md += ["", f"![aggregate score](plots/{f_agg.name})"]
    md.append("")

    # scale generalization ------------------------------------------------------------------
    ns = _scale_ns(args)
    md += ["## Scale generalization", "",
           f"Trained at n = {n0}, evaluated at n = {ns} with max_neighbors = "
           f"{_train_kwargs(args, '')['max_neighbors']} (the training layout); "
           f"{args.scale_episodes} episodes per policy at n ≠ {n0}.", ""]
    for sc in scenarios:
        an = analytic[sc]
        rows = []
        for ev in an["policies"].values():
            for n, eps in ev["episodes"].items():
                rows += [{**r, "n": int(n)} for r in eps]
        na: dict[str, dict[str, str]] = {}
        for r in sorted((r for r in results if r["scenario"] == sc),
                        key=lambda r: (labels.index(r["label"]), r["seed"])):
            for n, eps in r["episodes"].items():
                rows.append(_seed_mean(r["label"], r["seed"], eps, int(n)))
            for n, why in r["not_applicable"].items():
                na.setdefault(r["label"], {})[n] = why
            for n, why in r.get("eval_failed", {}).items():
                na.setdefault(r["label"], {})[n] = f"seed {r['seed']} failed: {why}"
        summary = summarize(rows, group=("policy", "n"))
        order = labels + list(an["policies"])
        summary.sort(key=lambda rec: (order.index(rec["policy"]), rec["n"]))
        table = markdown_table(summary, group=("policy", "n"),
                               metrics=_columns(summary, SCALE_COLUMNS))
        series: dict[str, dict[int, tuple[float, float]]] = {}
        for rec in summary:
            series.setdefault(rec["policy"], {})[rec["n"]] = (rec["return"], rec["return_ci95"])
        f_scale = card_plots.scale(plots / f"{sc}_scale.png", sc, series, n0)
        md += [f"### {sc}", "", table, ""]
        notes: dict[tuple[str, str], list[str]] = {}
        for label, cells in na.items():
            for n, why in cells.items():
                notes.setdefault((n, why), []).append(label)
        for (n, why), who in sorted(notes.items(), key=lambda kv: int(kv[0][0])):
            md.append(f"* n = {n}, {', '.join(who)}: not applicable: {why}.")
        for name, ev in an["policies"].items():
            for n, kw in ev.get("env_kwargs", {}).items():
                if kw["max_neighbors"] != _train_kwargs(args, sc)["max_neighbors"]:
                    md.append(f"* n = {n}, {name}: evaluated with max_neighbors = "
                              f"{kw['max_neighbors']} (the law needs a slot per robot; same "
                              "seeded starts).")
        md += ["", f"![{sc} scale](plots/{f_scale.name})", ""]
        card["scenarios"][sc]["scale"] = {"summary": summary, "not_applicable": na}

    # summary (placed after the budget) ----------------------------------------------------------
    at = md.index(f"## Results at n = {n0}")
    md[at:at] = _summary_tables(card, scenarios, labels, ns, n0)

    md += ["## Files", "",
           "`card.json` (every number above, every episode, the config), `marl_eval/*.json` "
           "(BenchMARL's marl-eval output per run; `all.json` merged), `plots/*.png`, "
           "`runs/<scenario>__<algorithm>_<model>__<seed>/` (result, weights, logs). See "
           "`python -m train.benchmark --help` and the module docstring of `train.benchmark`.", ""]
    for r in results:
        card["runs"].append({k: r[k] for k in ("scenario", "algorithm", "model", "seed", "label",
                                               "frames", "train_s", "eval_s", "episodes",
                                               "starts", "not_applicable", "curve")})
    card["failed_runs"] = failed
    card["pending_runs"] = list(invocation.get("pending", []))
    card["analytic"] = analytic
    card["versions"] = _versions()
    atomic_write_json(card, out / "card.json")
    atomic_write_text(out / "card.md", "\n".join(md))
    return card


def _trajectory_plot(scenario: str, args: Args, out: Path, results: list[dict],
                     labels: list[str], plots: Path) -> Path:
    from train import card_plots

    base = _train_kwargs(args, scenario)
    env = swarm_marl.parallel_env(scenario, **base)
    env.reset(seed=EVAL_SEED0)
    state = env.swarm_state
    trajs: dict[str, np.ndarray] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ["random", *_laws(out, scenario)]:
            trajs[name] = _rollout(scenario, PolicySpec(name), EVAL_SEED0, base)
    first = min(_seeds(args.seeds))
    for label in labels:
        for r in results:
            if r["label"] == label and r["seed"] == first:
                name = f"{r['scenario']}__{r['algorithm']}_{r['model']}__{r['seed']}"
                with np.load(out / "runs" / name / "trajectory.npz") as z:
                    trajs[f"{label} (seed {first})"] = z["positions"]
    return card_plots.trajectories(plots / f"{scenario}_trajectories.png", env.scenario, state,
                                   trajs)


def _laws(out: Path, scenario: str) -> list[str]:
    return json.loads((out / "runs" / f"{scenario}__analytic" / "result.json").read_text())["laws"]


def _cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "swarm_marl": swarm_marl.__version__}
    for pkg in ("torch", "torchrl", "benchmarl", "stable-baselines3", "torch_geometric", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    return out


def _merge_marl_eval(out: Path, names: list[str]) -> Path | None:
    """``marl_eval/all.json``: the marl-eval JSON of the runs ``names`` merged (env → task →
    algorithm → seed)."""
    merged: dict = {}
    files = [p for p in (out / "marl_eval" / f"{n}.json" for n in names) if p.exists()]
    for p in files:
        data = json.loads(p.read_text())
        for env, tasks in data.items():
            for task, algos in tasks.items():
                for algo, seeds in algos.items():
                    merged.setdefault(env, {}).setdefault(task, {}).setdefault(algo, {}).update(seeds)
    return atomic_write_json(merged, out / "marl_eval" / "all.json") if files else None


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


def _task(kind: str, item: Any, args: Args, out: Path, work: bool = True
          ) -> tuple[dict | None, str]:
    """One unit of the card's work: ``("analytic", scenario)`` or ``("run", job)`` (``work``:
    as :func:`_run`'s)."""
    if kind == "analytic":
        return _analytic(item, args, out, work)
    return _run(item, args, out, work)


def main(argv: list[str] | None = None) -> dict:
    args = _resolve(parse_args(Args, argv, description=__doc__.split("\n\n")[0]))

    # seeding block: every run seeds itself (BenchMARL: seed_everything(seed); SB3: seed=seed;
    # evaluation: env.reset(seed=1000 + i)), in this process or in a worker alike; torch
    # threads are set once per process
    _set_threads(args.torch_threads)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    scenarios = _list(args.scenarios)
    jobs = _jobs(args)
    counts = {"trained": 0, "evaluated": 0, "skipped": 0, "failed": 0}
    if not args.train:
        counts["pending"] = 0
    bar = None
    if _show_progress(args):
        from tqdm import tqdm

        bar = tqdm(total=len(scenarios) + len(jobs), desc="card", unit="run", file=sys.stderr)
    analytic: dict[str, dict] = {}
    by_name: dict[str, dict] = {}
    pending: list[str] = []

    def record(kind: str, item: Any, result: dict | None, done: str) -> None:
        if bar is not None:
            bar.update()
        if kind == "analytic":
            analytic[item] = result
            return
        counts[done] += 1
        if done == "pending":
            pending.append(item["name"])
            return
        by_name[item["name"]] = result
        line = (f"{item['name']}: {done} ({result['train_s']:.0f} s training, "
                f"{result['eval_s']:.0f} s evaluation)")
        if done == "failed":
            line += f": {result['failed']}"
        if not args.quiet and (bar is None or done == "failed"):
            (bar.write if bar is not None else lambda t: print(t, file=sys.stderr))(line)

    # what is finished (or, with --no-train, pending) is read here; the rest is the work
    todo: list[tuple[str, Any]] = []
    for kind, item in [("analytic", sc) for sc in scenarios] + [("run", j) for j in jobs]:
        result, done = _task(kind, item, args, out, work=False)
        if done == "todo":
            todo.append((kind, item))
        else:
            record(kind, item, result, done)
    workers = _n_workers(args, len(todo))
    if workers == 1:
        for kind, item in todo:
            if bar is not None:
                bar.set_postfix_str(item if kind == "analytic" else item["name"])
            record(kind, item, *_task(kind, item, args, out))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        if bar is not None:
            bar.set_postfix_str(f"{len(todo)} runs in {workers} worker processes")
        # spawn: fresh interpreters (no forked torch/numba thread state)
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_set_threads, initargs=(args.torch_threads,))
        try:
            futures = {pool.submit(_task, kind, item, args, out): (kind, item)
                       for kind, item in todo}
            for fut in as_completed(futures):
                record(*futures[fut], *fut.result())
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    if bar is not None:
        bar.close()
    results = [by_name[j["name"]] for j in jobs if j["name"] in by_name]
    _merge_marl_eval(out, [j["name"] for j in jobs])
    invocation = {**counts, "wall_s": time.time() - t0, "pending": pending, "workers": workers}
    card = _write_card(args, out, results, analytic, invocation, argv)
    invocation["wall_s"] = time.time() - t0
    if not args.quiet:
        print(f"wrote {out / 'card.md'} ({invocation['wall_s'] / 60:.1f} min)", file=sys.stderr)
    return {"card": card, "counts": counts, "out": str(out), "wall_s": invocation["wall_s"]}


if __name__ == "__main__":
    main()
