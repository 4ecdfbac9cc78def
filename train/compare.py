"""Learned vs analytic: train a policy, evaluate it against the thesis laws and random, report.

With no arguments (the README's main-job command) it trains PPO on ``aggregation`` for a budget
that finishes in about ten minutes on two CPU cores, evaluates the trained policy, every
applicable analytic baseline and ``random`` on the same seeded episodes, and writes
``runs/<name>/report.md`` with the metrics table (95 % CIs over seeds) and plots: the learning
curve, each policy's trajectories from the same start, and the swarm radius and minimum
inter-robot distance over time.

    python -m train.compare
    python -m train.compare --scenario obstacles --total-timesteps 2000000 --eval-seeds 20
    python -m train.compare --algo sac --n-agents 6
    python -m train.compare --model runs/<run>/model.zip      # skip training, compare a model

Progress bars (training and evaluation) show by default when stderr is a terminal and stay off
when it is not (logs, CI); ``--progress`` forces them on, ``--quiet`` off.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import swarm_marl
from swarm_marl.render.frame import draw_trajectories
from train.common_io import atomic_write, atomic_write_text
from train.evaluate import PolicySpec, evaluate, markdown_table, summarize

__all__ = ["main", "parse_args", "applicable_baselines"]

#: columns of the report table, in order (those a scenario does not report are dropped)
COLUMNS = ["return", "radius_final", "e_norm_final", "bound_3_3_2", "within_bound",
           "min_distance", "collisions", "connected_frac", "lambda2_mean", "effort",
           "converge_steps", "min_clearance", "contacts", "reached_goal", "time_to_goal", "cross_track",
           "along_track", "consensus_error"]


def applicable_baselines(scenario: str, env_kwargs: dict) -> list[str]:
    """The analytic baselines that accept this scenario's env (their own checks decide)."""
    import baselines

    env = swarm_marl.parallel_env(scenario, **env_kwargs)
    out = []
    for name in baselines.names():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                baselines.make(name, env)
        except (ValueError, TypeError, KeyError):
            continue
        out.append(name)
    return out


def train(args, env_kwargs: dict, run_dir: Path) -> Path:
    """Train with :mod:`train.ppo` or :mod:`train.sac`; returns the saved model path."""
    if args.algo == "ppo":
        from train.ppo import main as algo_main
    else:
        from train.sac import main as algo_main
    argv = ["--scenario", args.scenario, "--env-kwargs", json.dumps(env_kwargs),
            "--num-swarms", str(args.num_swarms), "--seed", str(args.seed),
            "--total-timesteps", str(args.total_timesteps), "--runs-dir", str(run_dir.parent),
            "--run-name", run_dir.name, "--verbose", "0"]
    if args.progress:
        argv.append("--progress-bar")
    algo_main(argv)
    return run_dir / "model.zip"


def learning_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(timesteps, ep_rew_mean)`` from the run's TensorBoard logs (empty if none)."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        return np.zeros(0), np.zeros(0)
    steps, values = [], []
    for ev in sorted((run_dir / "tb").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(ev))
        acc.Reload()
        if "rollout/ep_rew_mean" in acc.Tags().get("scalars", []):
            for s in acc.Scalars("rollout/ep_rew_mean"):
                steps.append(s.step)
                values.append(s.value)
    order = np.argsort(steps)
    return np.asarray(steps)[order], np.asarray(values)[order]


def rollouts(scenario: str, policies: list[str], seed: int, env_kwargs: dict) -> dict[str, dict]:
    """Each policy's trajectory and per-step metrics from the same seeded start."""
    out = {}
    for spec in policies:
        pol = PolicySpec(spec)
        env = swarm_marl.parallel_env(scenario, **env_kwargs)
        obs, _ = env.reset(seed=seed)
        act = pol.build(env, seed)
        traj, radius, mind = [env.positions], [], []
        while env.agents:
            obs, _, _, _, _ = env.step(act({a: obs[a] for a in env.agents}))
            traj.append(env.positions)
            m = env.metrics
            radius.append(m["radius_max"])
            mind.append(m["min_distance"])
        out[pol.label] = {"traj": np.stack(traj), "radius": np.array(radius),
                          "min_distance": np.array(mind), "scenario": env.scenario,
                          "state": env.swarm_state}
    return out


def plot_all(out: Path, curve, runs: dict[str, dict]) -> list[str]:
    """Write the report's PNGs; returns their file names."""
    from swarm_marl.render import require_matplotlib

    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = []

    def save(fig, name):
        FigureCanvasAgg(fig)
        atomic_write(out / name, lambda f: fig.savefig(f, format="png", dpi=110,
                                                        bbox_inches="tight"))
        names.append(name)

    steps, values = curve
    if len(steps):
        fig = Figure(figsize=(5, 3.2))
        ax = fig.add_subplot(1, 1, 1)
        ax.plot(steps, values)
        ax.set_xlabel("timesteps (agent-steps)")
        ax.set_ylabel("episode return per agent")
        ax.set_title("learning curve", fontsize=9)
        save(fig, "learning_curve.png")
    k = len(runs)
    fig = Figure(figsize=(3.2 * k, 3.4))
    for i, (label, r) in enumerate(runs.items()):
        ax = fig.add_subplot(1, k, i + 1)
        draw_trajectories(ax, r["traj"], r["scenario"], r["state"], title=label, fontsize=9)
    save(fig, "trajectories.png")
    fig = Figure(figsize=(9, 3.2))
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for label, r in runs.items():
        ax1.plot(r["radius"], label=label)
        ax2.plot(r["min_distance"], label=label)
    ax1.set_title("swarm radius max_i ||x_i - x̄||", fontsize=9)
    ax2.set_title("minimum inter-robot distance", fontsize=9)
    for ax in (ax1, ax2):
        ax.set_xlabel("step")
        ax.tick_params(labelsize=7)
    ax1.legend(fontsize=7)
    save(fig, "radius_min_distance.png")
    return names


def _progress_by_default() -> bool:
    # SB3's progress bar needs tqdm and rich (the 'train' extra); without them stay quiet
    # rather than fail, unless --progress asks for it
    if not sys.stderr.isatty():
        return False
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("tqdm", "rich"))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line; ``progress`` is resolved to a bool (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="aggregation", choices=swarm_marl.scenario_names())
    ap.add_argument("--algo", default="ppo", choices=["ppo", "sac"])
    ap.add_argument("--total-timesteps", type=int, default=2_000_000,
                    help="training budget in agent-steps (default: about 10 min on 2 cores)")
    ap.add_argument("--n-agents", type=int, default=10)
    ap.add_argument("--num-swarms", type=int, default=16)
    ap.add_argument("--max-cycles", type=int, default=200, help="episode length (train and eval)")
    ap.add_argument("--env-kwargs", default="{}", help="JSON dict of further scenario parameters")
    ap.add_argument("--seed", type=int, default=1, help="training seed")
    ap.add_argument("--eval-seeds", type=int, default=10, help="evaluation episodes (seeds 1000+)")
    ap.add_argument("--model", default=None, help="compare this trained model instead of training")
    ap.add_argument("--baselines", default=None, help="comma list (default: every applicable one)")
    ap.add_argument("--name", default=None, help="run folder name under runs/")
    shown = ap.add_mutually_exclusive_group()
    shown.add_argument("--progress", dest="progress", action="store_true", default=None,
                       help="progress bars for training and evaluation (default: when stderr "
                            "is a terminal)")
    shown.add_argument("--quiet", dest="progress", action="store_false", help="no progress bars")
    args = ap.parse_args(argv)
    if args.progress is None:
        args.progress = _progress_by_default()
    return args


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)

    env_kwargs = {**json.loads(args.env_kwargs), "n_agents": args.n_agents,
                  "max_cycles": args.max_cycles}
    name = args.name or f"compare__{args.scenario}__{args.algo}__{args.seed}__{int(time.time())}"
    run_dir = Path("runs") / name
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if args.model:
        model_path = Path(args.model)
    else:
        print(f"training {args.algo} on {args.scenario} for {args.total_timesteps} agent-steps ...",
              file=sys.stderr)
        model_path = train(args, env_kwargs, run_dir)
    train_s = time.time() - t0
    base = args.baselines.split(",") if args.baselines else applicable_baselines(args.scenario, env_kwargs)
    policies = ["random", *base, f"{args.algo}:{model_path}"]
    seeds = list(range(1000, 1000 + args.eval_seeds))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = evaluate(args.scenario, policies, seeds, env_kwargs, progress=args.progress)
        runs = rollouts(args.scenario, policies, seeds[0], env_kwargs)
    summary = summarize(rows)
    cols = [c for c in COLUMNS if any(c in rec for rec in summary)]
    table = markdown_table(summary, metrics=cols)
    figures = plot_all(run_dir, learning_curve(run_dir) if not args.model else (np.zeros(0),) * 2,
                       runs)
    best = max(summary, key=lambda r: r["return"])
    cmd = "python -m train.compare " + " ".join(sys.argv[1:] if argv is None else argv)
    report = [f"# {args.scenario}: learned ({args.algo}) vs analytic baselines vs random", "",
              f"Command: `{cmd.strip()}`", "",
              f"Environment: `{json.dumps(env_kwargs)}`; training: {args.total_timesteps} agent-steps, "
              f"{args.num_swarms} swarms, seed {args.seed} ({train_s / 60:.1f} min); evaluation: "
              f"{len(seeds)} episodes per policy on seeds {seeds[0]}–{seeds[-1]} (identical starts "
              "for every policy); ± is the 95 % confidence half-width over seeds.", "",
              table, "",
              f"Highest mean return: **{best['policy']}** ({best['return']:.3g}).", ""]
    for fig in figures:
        report += [f"![{fig}]({fig})", ""]
    report += ["Metrics: see `python -m train.evaluate --help`. Trajectories start from seed "
               f"{seeds[0]}'s initial positions for every policy.", ""]
    atomic_write_text(run_dir / "report.md", "\n".join(report))
    atomic_write_text(run_dir / "summary.json", json.dumps(
        {"env_kwargs": env_kwargs, "policies": policies, "seeds": seeds, "summary": summary,
         "episodes": rows, "train_seconds": train_s}, indent=1))
    print(table)
    print(f"wrote {run_dir / 'report.md'}", file=sys.stderr)
    return {"summary": summary, "run_dir": str(run_dir), "table": table}


if __name__ == "__main__":
    main()
