"""BenchMARL MAPPO loop: frames/s on swarm_marl (native TorchRL env) against VMAS, same run.

The same BenchMARL experiment (MAPPO, MLP policy and critic, CPU, BenchMARL's default MAPPO and
experiment settings except: ``iterations`` iterations of ``frames`` frames each, ``envs``
vectorized envs, no evaluation, no rendering, no loggers) runs on ``aggregation`` through
:class:`swarm_marl.envs.benchmarl_tasks.SwarmTask` and on VMAS ``flocking`` through
BenchMARL's own ``VmasTask``, both with ``n_agents`` robots. Reported per side, from
BenchMARL's own timers (first iteration excluded as warm-up when there are more than one):
frames/s of the whole loop (collection + training) and of the collection alone.

Usage::

    python -m benchmarks.benchmarl_fps [--iterations 4] [--frames 2000] [--envs 40] [--n-agents 10]
        [--minibatch-iters 45] [--minibatch-size 400]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

from train.common_io import atomic_write_text


def run(task, frames: int, iterations: int, envs: int, seed: int = 0,
        minibatch_iters: int | None = None, minibatch_size: int | None = None) -> dict:
    """Run the MAPPO loop; return the per-iteration timers BenchMARL logged."""
    import torch
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    torch.set_num_threads(os.cpu_count() or 1)
    cfg = ExperimentConfig.get_from_yaml()
    cfg.loggers, cfg.create_json, cfg.render, cfg.evaluation = [], False, False, False
    cfg.max_n_frames = frames * iterations
    cfg.on_policy_collected_frames_per_batch = frames
    cfg.on_policy_n_envs_per_worker = envs
    if minibatch_iters is not None:
        cfg.on_policy_n_minibatch_iters = minibatch_iters
    if minibatch_size is not None:
        cfg.on_policy_minibatch_size = minibatch_size
    cfg.checkpoint_at_end, cfg.checkpoint_interval = False, 0
    cfg.save_folder = tempfile.mkdtemp(prefix="benchmarl_fps_")
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=seed, config=cfg)
    rows: list[dict] = []
    log = exp.logger.log

    def capture(d, step=None):
        if "timers/iteration_time" in d:
            rows.append(dict(d))
        return log(d, step=step)

    exp.logger.log = capture
    exp.run()
    timed = rows[1:] if len(rows) > 1 else rows
    frames_done = sum(r["counters/current_frames"] for r in timed)
    loop = sum(r["timers/iteration_time"] for r in timed)
    coll = sum(r["timers/collection_time"] for r in timed)
    train = sum(r["timers/training_time"] for r in timed)
    return {"frames": frames_done, "loop_s": loop, "collection_s": coll, "training_s": train,
            "loop_fps": frames_done / loop, "collection_fps": frames_done / coll}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--frames", type=int, default=2000, help="frames per iteration")
    ap.add_argument("--envs", type=int, default=40, help="vectorized envs per side")
    ap.add_argument("--n-agents", type=int, default=10)
    ap.add_argument("--minibatch-iters", type=int, default=None,
                    help="MAPPO passes over each batch (default: BenchMARL's, 45)")
    ap.add_argument("--minibatch-size", type=int, default=None,
                    help="MAPPO minibatch size in frames (default: BenchMARL's, 400)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from benchmarl.environments import VmasTask

    from swarm_marl.envs.benchmarl_tasks import SwarmTask

    n = args.n_agents
    mb = {"minibatch_iters": args.minibatch_iters, "minibatch_size": args.minibatch_size}
    ours = run(SwarmTask.AGGREGATION.get_task({"n_agents": n, "max_cycles": 100}),
               args.frames, args.iterations, args.envs, **mb)
    print(f"  swarm_marl aggregation: {ours}", file=sys.stderr)
    vmas_cfg = dict(VmasTask.FLOCKING.get_from_yaml().config, n_agents=n, max_steps=100)
    peer = run(VmasTask.FLOCKING.get_task(vmas_cfg), args.frames, args.iterations, args.envs,
               **mb)
    print(f"  vmas flocking: {peer}", file=sys.stderr)
    print(f"BenchMARL MAPPO (MLP), {args.iterations} iterations x {args.frames} frames, "
          f"{args.envs} envs, n = {n}, minibatch passes x size = "
          f"{args.minibatch_iters or 'default'} x {args.minibatch_size or 'default'}, CPU "
          f"({os.cpu_count()} cores); first iteration excluded")
    print("| task | loop frames/s | collection frames/s | collection s | training s |")
    print("|---|---:|---:|---:|---:|")
    for name, r in (("swarm_marl aggregation (torchrl_env)", ours), ("VMAS flocking", peer)):
        print(f"| {name} | {r['loop_fps']:.0f} | {r['collection_fps']:.0f} | "
              f"{r['collection_s']:.2f} | {r['training_s']:.2f} |")
    print(f"ratio (swarm_marl / VMAS): loop {ours['loop_fps'] / peer['loop_fps']:.2f}x, "
          f"collection {ours['collection_fps'] / peer['collection_fps']:.2f}x")
    out = {"swarm_marl": ours, "vmas": peer, "args": vars(args)}
    if args.json:
        atomic_write_text(args.json, json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
