"""The benchmark card: BenchMARL's MAPPO, IPPO and MASAC, each with an MLP and a GNN policy, SB3
PPO, and JAX IPPO and MAPPO (MLP), on every scenario, evaluated on the same seeded episodes as the
thesis' analytic laws; on ``rendezvous`` every learned cell also without its messages.

    python -m train.benchmark                          # the whole card into results/card
    python -m train.benchmark --quick --out /tmp/card  # the BenchMARL and SB3 cells, tiny budget (~1-2 min)
    python -m train.benchmark --quick --jax-seeds 1    # ... and the JAX cells (their compilation: +3-4 min)
    python -m train.benchmark --scenarios aggregation,obstacles --algorithms mappo,masac \\
        --models gnn --seeds 5 --frames 300000
    python -m train.benchmark --help                   # every option, with its default

Cells
-----
One run per scenario × algorithm × model × training seed (``--seeds``, default 3: seeds
``0 .. 2``; the JAX cells ``--jax-seeds``, default 10), labelled ``<algorithm>/<model>``:

* ``mappo``, ``ippo``, ``masac`` (BenchMARL, through
  :class:`swarm_marl.envs.benchmarl_tasks.SwarmTask` on the native TorchRL env), each with two
  policies: ``mlp`` (BenchMARL's ``MlpConfig``) and ``gnn``
  (:func:`swarm_marl.envs.benchmarl_tasks.gnn_config` at the scenario's visibility radius: a
  ``--gnn-layer`` layer, by default ``TransformerConv``, on the visibility graph built from
  ``("agents", "pos")``, followed by a per-robot MLP head, ``--gnn-head``; the v0 card's GATv2
  layer averages a robot's own observation into its neighbours' and does not learn,
  docs/tuning.md's seventh pass). The critics are MLPs (centralised for MAPPO and MASAC, local
  for IPPO). Parameters are shared by all robots, so one policy serves any n.
* ``sb3_ppo`` (model ``mlp`` only): the existing :mod:`train.ppo` route (Stable-Baselines3, one
  policy for every robot), the continuity row with the project's earlier results.
* ``jax_ippo``, ``jax_mappo`` (model ``mlp`` only): :mod:`train.jax_ppo` (docs/jax.md), PPO in
  JAX with a local or a centralised critic. Every seed of a cell trains in one vectorized
  program, so the card's job is one per scenario × algorithm, over all of ``--jax-seeds``: the
  trainer runs as its own process (:mod:`~train.benchmark.jax_runner`, one host device and one
  XLA thread: one worker per core), on the card's env and budget (:func:`config.jax_argv`:
  ``n_agents``, ``max_cycles``, ``max_neighbors``, :data:`SCENARIO_PARAMS`, ``--frames ·
  n_agents`` agent-steps rounded up to whole updates, the ``--mlp-cells`` networks), with its
  own PPO settings otherwise (lr 1e-3, 4 epochs of 64 minibatches per 16 × 128-step update;
  ``--jax-args`` passes others). Its saved actor acts through ``train.evaluate``'s
  ``jax:PATH`` (the clipped mean action) on the same episodes as every other row.
* ``<cell>+nocomm`` on ``rendezvous`` (``--comm-ablation``, default on): every learned run's
  weights evaluated again, at the training n, with the message block of each action it sends
  zeroed (:class:`~train.benchmark.evaluation.NoComm`: the receivers' message slots then hold
  0, the links and the motion stay), no training; :func:`comm_effect` says per cell whether the
  messages beat none (a paired interval over seeds) and how far both are from
  ``consensus_rendezvous``.

Every run of a scenario sees the same environment: the scenario's latest version
(``--scenario-version`` only rewrites an earlier version's card from its finished runs: e.g.
the v0 card in ``results/card_v0``, trained at 200 steps), ``n_agents`` robots (default 10),
``max_cycles`` steps per episode (default: the scenario's own horizon, which its best law
finishes within), ``max_neighbors`` = ``min(n_agents - 1, 16)`` neighbour slots, the
scenario's other defaults, and on ``rendezvous`` ``message_bound=10``
(:data:`SCENARIO_PARAMS`: the default bound of the message actions, 1e6, makes a learner's
squashed Gaussian broadcast messages of ~1e5 that the receivers observe; the consensus law's
returns and consensus error are the same with 10 at n = 10, 30 and 100).

Scoring (docs/theory.md §7.7): every evaluation episode reports success, the safety cost
(robot-steps in violation; never part of the return) and the return. ``card.md`` opens with a
headline table per scenario that ranks every policy by success rate, then cost, then return;
the normalised score's 1 is the scenario's reference law (``Scenario.REFERENCE_LAW``, else the
best ranked law), and a run that pays cost
on a task its best law solves at zero cost scores at most 1 there (``card.safe_score``), so a
policy that breaks the safety constraint is never presented as beating a law that keeps it.

Why the GNN has a head: ``gnn_config``'s bare layer (``--gnn-head ''``; measured with GATv2)
maps the observation linearly to the action distribution's parameters; on ``rendezvous`` (the
``round`` counter up to 200, 9 × 35 message entries) the first MAPPO iteration drives its
weights to NaN.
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
  passes over the batch in minibatches of 50 frames (400 gradient steps, 26,000 in a run;
  BenchMARL: 45 passes of 400, 675 steps per 6000 frames; the v0 card: minibatches of 400);
* MAPPO and IPPO with SB3 PPO's details, so that BenchMARL's PPO and SB3's differ in the
  pipeline, not in the settings (issue 22's fair configuration; docs/tuning.md, passes two to
  five, searched on training seeds 100-102): GAE λ 0.95, gradient-norm clip 0.5, a plain
  Gaussian whose scale is one learned log-std per action entry starting at 0, orthogonal init,
  Adam ε 1e-5 (``--ppo-lambda``, ``--ppo-clip-grad``, ``--ppo-tanh-normal``,
  ``--ppo-state-independent-std``, ``--ppo-orthogonal-init``, ``--adam-eps``; BenchMARL's values,
  which the v0 card ran: 0.9, 5, the squashed Gaussian with a state-dependent scale, PyTorch's
  init, 1e-6);
* MASAC 70 gradient steps of 256 frames per 2000-frame iteration (about 9 uses of each frame;
  BenchMARL: 1000 steps of 128 per 6000) with a replay memory of ``min(frames, 10^6)`` frames
  (every frame of the run; on rendezvous, 396 observation floats per robot, about 4 GB at the
  default budget);
* one torch thread per run.

Gradient steps per frame are stated for every cell (:func:`update_budget`, in each run's
``update_budget``; default Args): MAPPO/IPPO 0.2 (10 passes × 40 minibatches of 50 frames
per 2000-frame batch), MASAC 0.035 (70 steps of 256 frames per 2000), SB3 PPO 0.39 (10 passes
× 80 minibatches of 256 agent-steps per rollout of 16 × 128 frames), JAX 0.125 (4 × 64
minibatches of 32 frames per 16 × 128 frames).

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
* ``card.md``: the budget (per cell: frames, gradient steps per frame and minibatch, wall time
  per run; the totals), the headline and summary tables, one table per scenario at the training
  n with its curves and trajectories (on ``rendezvous`` with the ``+nocomm`` rows, and "Learned
  communication": per learned cell, messages against none and both against
  ``consensus_rendezvous``, with intervals), the aggregate score, the evaluation protocol (IQM
  and mean with stratified-bootstrap intervals over tasks and per task, the probability of
  improvement over the best other cell, the plateau figure), the scale tables. The ``+nocomm``
  rows are in their task's tables and not in the aggregates over tasks.
* ``card.json``: the same numbers, every run (its ``update_budget``, its ablation as
  ``nocomm``) with every episode's metrics and start digests, per scenario every learned run's
  success, cost, return, score and curve (``per_seed``), the protocol's statistics, the
  communication effect (``comm_effect``), the config, the package versions.
* ``marl_eval/<scenario>__<algorithm>_<model>__<seed>.json``: BenchMARL's marl-eval JSON of each
  run (``create_json=True``), its algorithm key renamed ``<algorithm>_<model>`` so that the MLP
  and GNN runs merge; ``marl_eval/all.json``: the card's runs merged.
* ``plots/<scenario>_curves.png`` (sample efficiency: mean evaluation return vs frames, the laws
  and random as horizontal lines), ``plots/<scenario>_trajectories.png`` (every policy from the
  same seeded start), ``plots/<scenario>_scale.png`` (return vs n),
  ``plots/aggregate_score.png``, ``plots/performance_profiles.png`` (the protocol's score
  distributions: the share of a cell's runs above each normalised score, with bands) and
  ``plots/probability_of_improvement.png`` (each learned cell against the best other one).
* ``runs/<scenario>__<algorithm>_<model>__<seed>/``: ``result.json``, the weights
  (``policy.pt``, or SB3's ``model.zip``), ``trajectory.npz``, BenchMARL's folder (csv logs) or
  SB3's TensorBoard logs; ``runs/<scenario>__analytic/result.json``: the laws' and random's
  episodes.

Resuming: each finished run writes its ``result.json`` atomically, last; a rerun skips every run
whose result was written with the same settings (an interrupted run starts again; a JAX cell
resumes from train.jax_ppo's checkpoint, ``runs/.jax_ppo/``, which also holds its log, and a
JAX run's training fingerprint is the trainer's own, so either program skips it). When only the
evaluation settings changed, the saved weights are evaluated again without training. A run whose
training raises (e.g. NaN actions) is recorded as failed, listed in ``card.md`` and skipped on a
rerun (delete its folder to try again); the card goes on. Every file is written atomically
(:mod:`train.common_io`). ``--no-train`` writes the card from the runs finished so far, without
training the others (listed in ``card.md`` as pending): a long card can be read while it runs,
e.g. from another process on the same ``--out``. A process trains a run (or a JAX cell) only
while it holds the run's lock (``runs/.locks/<name>.lock``, an ``flock`` the OS drops with the
process): two cards on one ``--out`` never train one run at once; the second lists the run as
pending and reads it in on its next invocation.

``--quick`` replaces every option left at its default by a tiny value (:data:`QUICK`: 2 seeds,
4 robots, 10-step episodes, 2 iterations of 100 frames, 2 evaluation episodes, scale n = 4, 8;
no JAX seeds, whose programs' start and compilation, 30-60 s per cell, would outlast every
other cell together: ``--jax-seeds 1`` adds them, with tiny updates): every cell runs end to
end in well under a minute here, numbers meaningless. Progress bar (one
over all runs): shown when stderr is a terminal; ``--progress`` forces it, ``--quiet`` hides it
and the per-run lines.

Code
----
One module per role: :mod:`~train.benchmark.config` (:class:`Args`, the constants, the runs
to do, the JAX command line, the update budget), :mod:`~train.benchmark.benchmarl_runner`
(BenchMARL experiments, training, :class:`BenchmarlPolicy`), :mod:`~train.benchmark.sb3_runner`
(the SB3 PPO run), :mod:`~train.benchmark.jax_runner` (the train.jax_ppo program),
:mod:`~train.benchmark.evaluation` (the seeded episodes, the laws, scale generalization, the
no-communication ablation),
:mod:`~train.benchmark.card` (``card.md`` and ``card.json``), :mod:`~train.benchmark.plots`
(the figures). This module holds the pipeline: one resumable run (``_run``), the worker
processes and :func:`main`; ``python -m train.benchmark`` runs :func:`main`.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from swarm_marl.scenarios import get_scenario
from train.cli import given_fields
from train.common import atomic_write_json, parse_args

# every name imported from the modules below is also the package's: the tests, the scripts and
# the card's text use ``train.benchmark.X`` (private helpers included), hence the noqa
from .benchmarl_runner import (  # noqa: F401
    BenchmarlPolicy,
    _experiment,
    _load_benchmarl_policy,
    _merge_marl_eval,
    _save_torch,
    _silent,
    _train_benchmarl,
)
from .card import _fmt, _write_card  # noqa: F401
from .config import (  # noqa: F401
    ALGORITHMS,
    BENCHMARL_ALGORITHMS,
    COLUMNS,
    EVAL_SEED0,
    JAX_ALGORITHMS,
    MLP_ONLY,
    MODELS,
    NOCOMM,
    QUICK,
    REFERENCES,
    SCALE_COLUMNS,
    SCENARIO_PARAMS,
    SCENARIOS,
    Args,
    _cpus,
    _default_jobs,
    _fingerprints,
    _jobs,
    _list,
    _n_workers,
    _resolve,
    _scale_ns,
    _seeds,
    _set_threads,
    _show_progress,
    _train_kwargs,
    _worker_init,
    cell_labels,
    comm_ablation,
    env_name,
    exit_with_parent,
    jax_argv,
    scenario_version,
    update_budget,
)
from .evaluation import (  # noqa: F401
    NoComm,
    _analytic,
    _evaluate_all,
    _evaluate_nocomm,
    _rollout,
    _save_npz,
    comm_effect,
    comm_effect_lines,
    nocomm_results,
    scale_reason,
)
from .jax_runner import _jax_policy, _train_jax
from .sb3_runner import _sb3_policy, _train_sb3

__all__ = ["Args", "BenchmarlPolicy", "NoComm", "QUICK", "comm_effect", "main",
           "nocomm_results", "scale_reason", "update_budget"]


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
             "train_fp": train_fp, "eval_fp": eval_fp, "task_kwargs": job["task_kwargs"],
             "update_budget": update_budget(args, job["algorithm"], job["scenario"])}
    sb3 = job["algorithm"] == "sb3_ppo"
    weights = run_dir / ("model.zip" if sb3 else "policy.pt")
    if old is not None and old.get("train_fp") == train_fp and weights.exists():
        result = {k: old[k] for k in ("train_s", "frames", "curve", "benchmarl_folder")
                  if k in old}
        policy = _sb3_policy(job, run_dir) if sb3 else _load_benchmarl_policy(job, args, run_dir)
        done = "evaluated"
    else:
        if scenario_version(args, job["scenario"]) != get_scenario(job["scenario"]).version:
            raise ValueError(f"{job['name']} needs training, but --scenario-version "
                             f"{args.scenario_version} is not {job['scenario']!r}'s latest: the "
                             "card trains on the latest versions only (an earlier version's "
                             "finished runs are still re-evaluated and written)")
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
    return _evaluate_run(job, args, policy, run_dir, result, {**facts, "weights": weights.name}), done


def _evaluate_run(job: dict, args: Args, policy, run_dir: Path, result: dict, facts: dict
                  ) -> dict:
    """Evaluate one trained run (every n of the card, the no-communication ablation where it
    applies, the trajectory of episode 1000) and write its ``result.json``, last."""
    t0 = time.time()
    ev = _evaluate_all(job["scenario"], policy, job["task_kwargs"], args, learned=True)
    result.pop("nocomm", None)
    if comm_ablation(args, job["scenario"]):
        t1 = time.time()
        result["nocomm"] = _evaluate_nocomm(job["scenario"], policy, job["task_kwargs"], args)
        result["nocomm_eval_s"] = time.time() - t1
    traj = _rollout(env_name(args, job["scenario"]), policy, EVAL_SEED0, job["task_kwargs"])
    _save_npz(run_dir / "trajectory.npz", positions=traj, seed=np.array(EVAL_SEED0))
    result.update(ev)
    result.update(facts, eval_s=time.time() - t0, written=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    atomic_write_json(result, run_dir / "result.json")  # last: its presence marks it finished
    return result


def _run_jax(job: dict, args: Args, out: Path, work: bool = True
             ) -> list[tuple[dict | None, str]]:
    """:func:`_run` for a JAX cell: every seed of ``job["seeds"]`` trained in one train.jax_ppo
    program (:func:`~train.benchmark.jax_runner._train_jax`; only the seeds not finished with
    the current settings: the trainer skips the others, and resumes an interrupted program from
    its checkpoint), then each seed evaluated; one ``(result, done)`` per seed, as
    :func:`_run` gives. With ``work=False``: ``[(None, "todo")]`` when any seed needs work.

    A seed's training fingerprint is train.jax_ppo's; the card also records the scenario
    version it evaluated the run on, and trains again a run of another version."""
    sc, version = job["scenario"], scenario_version(args, job["scenario"])
    seeds = []
    for seed, name in zip(job["seeds"], job["names"]):
        run = {**job, "seed": seed, "name": name}
        train_fp, eval_fp = _fingerprints(args, run)
        path = out / "runs" / name / "result.json"
        old = json.loads(path.read_text()) if path.exists() else None
        trained = old is not None and old.get("train_fp") == train_fp and \
            old.get("scenario_version", version) == version and \
            ("failed" in old or (path.parent / "params.npz").exists())
        finished = trained and (old.get("eval_fp") == eval_fp or "failed" in old)
        seeds.append({"run": run, "path": path, "old": old, "trained": trained,
                      "finished": finished, "train_fp": train_fp, "eval_fp": eval_fp})
    decided = [(s["old"], "skipped") if s["finished"] else
               (None, "pending") if not args.train and not s["trained"] else None
               for s in seeds]
    if all(d is not None for d in decided):
        return decided
    if not work:
        return [(None, "todo")]
    untrained = [s for s, d in zip(seeds, decided) if d is None and not s["trained"]]
    failed = None
    t0 = time.time()
    if untrained:
        if version != get_scenario(sc).version:
            raise ValueError(f"{job['name']} needs training, but --scenario-version "
                             f"{args.scenario_version} is not {sc!r}'s latest: the card trains "
                             "on the latest versions only")
        for s in untrained:  # a run of another scenario version: the trainer must redo it
            if s["old"] is not None and s["old"].get("scenario_version", version) != version:
                s["path"].unlink()
        try:
            _train_jax(job, args, out)
        except Exception as exc:  # noqa: BLE001 - one failed program must not end the card
            failed = f"{type(exc).__name__}: {exc}"[:400]
    # the trainer's process: start, compilation and every seed's training
    program_s = time.time() - t0
    outcomes = []
    for s, d in zip(seeds, decided):
        if d is not None:
            outcomes.append(d)
            continue
        run, run_dir = s["run"], s["path"].parent
        facts = {**{k: run[k] for k in ("scenario", "algorithm", "model", "seed", "label")},
                 "train_fp": s["train_fp"], "eval_fp": s["eval_fp"], "scenario_version": version,
                 "task_kwargs": run["task_kwargs"],
                 "update_budget": update_budget(args, run["algorithm"], run["scenario"])}
        if failed is not None and not s["trained"]:
            result = {**facts, "failed": failed, "train_s": program_s / len(untrained),
                      "eval_s": 0.0}
            atomic_write_json(result, s["path"])
            outcomes.append((result, "failed"))
            continue
        result = json.loads(s["path"].read_text())  # the trainer's: settings, curve, losses
        if result.get("train_fp") != s["train_fp"] or result["task_kwargs"] != run["task_kwargs"]:
            raise RuntimeError(f"{run_dir}: train.jax_ppo trained another env or settings than "
                               f"the card's ({result.get('task_kwargs')} vs {run['task_kwargs']})")
        for stale in ("episodes", "starts", "start_positions", "env_kwargs", "not_applicable",
                      "eval_failed", "nocomm", "eval_fp"):
            result.pop(stale, None)
        if not s["trained"]:
            result["program_wall_s"] = program_s
        policy = _jax_policy(run, run_dir)
        result = _evaluate_run(run, args, policy, run_dir, result, facts)
        outcomes.append((result, "evaluated" if s["trained"] else "trained"))
    return outcomes


@contextlib.contextmanager
def _claim(out: Path, name: str) -> Iterator[Path | None]:
    """Hold the lock of the run (or JAX cell) ``name`` of the card ``out``: an exclusive
    ``flock`` on ``runs/.locks/<name>.lock`` for as long as this process trains and evaluates it.
    Yields the lock's path, or None when another process holds it (two cards on one ``--out``
    must not train one run at once). The OS drops the lock with the process that held it, so a
    stopped card leaves nothing to clean up. Where ``fcntl`` is missing (Windows) nothing is
    locked."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on Linux
        yield out / "runs"
        return
    path = out / "runs" / ".locks" / f"{name}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield None
            return
        try:
            yield path
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _task(kind: str, item: Any, args: Args, out: Path, work: bool = True) -> Any:
    """One unit of the card's work: ``("analytic", scenario)``, ``("run", job)`` or ``("jax",
    job)`` (a list of ``(result, done)``, one per seed) (``work``: as :func:`_run`'s). A run
    another process is training (:func:`_claim`) is left to it: ``(None, "busy")``."""
    if kind == "analytic":
        return _analytic(item, args, out, work)
    if not work:
        return (_run_jax if kind == "jax" else _run)(item, args, out, False)
    with _claim(out, item["name"]) as lock:
        if lock is None:
            return [(None, "busy")] * len(item["names"]) if kind == "jax" else (None, "busy")
        return (_run_jax if kind == "jax" else _run)(item, args, out)


def main(argv: list[str] | None = None) -> dict:
    args = _resolve(parse_args(Args, argv, description=__doc__.split("\n\n")[0],
                               prog="python -m train.benchmark"), given_fields(Args, argv))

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

    def record_run(name: str, result: dict | None, done: str) -> None:
        counts[done] = counts.get(done, 0) + 1  # "busy" only where a run was
        if done in ("pending", "busy"):
            pending.append(name)
            if done == "busy" and not args.quiet:
                line = f"{name}: another process is training it (runs/.locks); pending here"
                (bar.write if bar is not None else lambda t: print(t, file=sys.stderr))(line)
            return
        if "failed" not in result:  # what the run's update budget is (a function of Args)
            result["update_budget"] = update_budget(args, result["algorithm"], result["scenario"])
        by_name[name] = result
        line = (f"{name}: {done} ({result['train_s']:.0f} s training, "
                f"{result['eval_s']:.0f} s evaluation)")
        if done == "failed":
            line += f": {result['failed']}"
        if not args.quiet and (bar is None or done == "failed"):
            (bar.write if bar is not None else lambda t: print(t, file=sys.stderr))(line)

    def record(kind: str, item: Any, outcome: Any) -> None:
        if bar is not None:
            bar.update()
        if kind == "analytic":
            analytic[item] = outcome[0]
        elif kind == "jax":  # one outcome per seed
            for name, (result, done) in zip(item["names"], outcome):
                record_run(name, result, done)
        else:
            record_run(item["name"], *outcome)

    # what is finished (or, with --no-train, pending) is read here; the rest is the work
    todo: list[tuple[str, Any]] = []
    for kind, item in [("analytic", sc) for sc in scenarios] + \
            [("jax" if "seeds" in j else "run", j) for j in jobs]:
        outcome = _task(kind, item, args, out, work=False)
        if (outcome[0][1] if kind == "jax" else outcome[1]) == "todo":
            todo.append((kind, item))
        else:
            record(kind, item, outcome)
    workers = _n_workers(args, len(todo))
    if workers == 1:
        for kind, item in todo:
            if bar is not None:
                bar.set_postfix_str(item if kind == "analytic" else item["name"])
            record(kind, item, _task(kind, item, args, out))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        if bar is not None:
            bar.set_postfix_str(f"{len(todo)} runs in {workers} worker processes")
        # spawn: fresh interpreters (no forked torch/numba thread state); each worker exits
        # with this process (a stopped card leaves no worker training on)
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init,
                                   initargs=(args.torch_threads, os.getpid()))
        try:
            futures = {pool.submit(_task, kind, item, args, out): (kind, item)
                       for kind, item in todo}
            for fut in as_completed(futures):
                record(*futures[fut], fut.result())
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    if bar is not None:
        bar.close()
    names = [name for j in jobs for name in j.get("names", [j["name"]])]
    results = [by_name[name] for name in names if name in by_name]
    _merge_marl_eval(out, names)
    invocation = {**counts, "wall_s": time.time() - t0, "pending": pending, "workers": workers}
    card = _write_card(args, out, results, analytic, invocation, argv)
    invocation["wall_s"] = time.time() - t0
    if not args.quiet:
        print(f"wrote {out / 'card.md'} ({invocation['wall_s'] / 60:.1f} min)", file=sys.stderr)
    return {"card": card, "counts": counts, "out": str(out), "wall_s": invocation["wall_s"]}
