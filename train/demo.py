"""Run one scenario with a policy, save a GIF and a trajectory picture, print a metrics line.

    python -m train.demo                                  # aggregation, local_aggregation law
    python -m train.demo --policy random --n-agents 20 --out runs/demo_random

The policy is an analytic baseline from ``baselines`` (acting on the same local observations a
learner gets) or ``random``. Outputs in ``--out``: ``episode.gif`` (every ``--frame-every``
steps), ``trajectories.png`` and ``metrics.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import swarm_marl
from train.common_io import atomic_write, atomic_write_text


def run_episode(scenario: str, policy: str, n_agents: int, steps: int, seed: int,
                frame_every: int = 0, env_kwargs: dict | None = None):
    """Run one seeded episode; return (positions (T+1, n, d), per-step metrics, return, frames)."""
    env = swarm_marl.parallel_env(scenario, n_agents=n_agents, max_cycles=steps,
                                  render_mode="rgb_array" if frame_every else None,
                                  **(env_kwargs or {}))
    obs, _ = env.reset(seed=seed)
    if policy == "random":
        rng = np.random.default_rng(seed)

        def act(o):
            return {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in o}
    else:
        import baselines

        act = baselines.make(policy, env).act
    traj = [env.positions]
    metrics, frames, ret = [], [], 0.0
    while env.agents:
        if frame_every and len(traj) % frame_every == 1:
            frames.append(env.render())
        obs, rewards, _, _, _ = env.step(act({a: obs[a] for a in env.agents}))
        ret += float(np.mean(list(rewards.values())))
        traj.append(env.positions)
        metrics.append(env.metrics)
    if frame_every:
        frames.append(env.render())
    env.close()
    return np.stack(traj), metrics, ret, frames


def save_trajectories(path: Path, traj: np.ndarray, title: str) -> None:
    """Plot every robot's path (start: open circle, end: filled)."""
    from swarm_marl.render import require_matplotlib

    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for i in range(traj.shape[1]):
        ax.plot(traj[:, i, 0], traj[:, i, 1], lw=0.8)
        ax.plot(*traj[0, i, :2], "o", mfc="none", color="0.3", ms=4)
        ax.plot(*traj[-1, i, :2], "o", color="tab:blue", ms=4)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    atomic_write(path, lambda f: fig.savefig(f, format="png"))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="aggregation", choices=swarm_marl.scenario_names())
    ap.add_argument("--policy", default="local_aggregation",
                    help="an analytic baseline name (see baselines.names()) or 'random'")
    ap.add_argument("--n-agents", type=int, default=10)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frame-every", type=int, default=5, help="GIF frame period (0: no GIF)")
    ap.add_argument("--env-kwargs", default="{}", help="JSON dict of scenario parameters")
    ap.add_argument("--out", default="runs/demo")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    traj, metrics, ret, frames = run_episode(args.scenario, args.policy, args.n_agents, args.steps,
                                             args.seed, args.frame_every, json.loads(args.env_kwargs))
    title = f"{args.scenario}, {args.policy}, n={args.n_agents}, seed={args.seed}"
    save_trajectories(out / "trajectories.png", traj, title)
    if frames:
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        atomic_write(out / "episode.gif", lambda f: imgs[0].save(
            f, format="GIF", save_all=True, append_images=imgs[1:], duration=80, loop=0))
    first, last = metrics[0], metrics[-1]
    summary = {"scenario": args.scenario, "policy": args.policy, "n_agents": args.n_agents,
               "seed": args.seed, "steps": len(metrics), "mean_return_per_agent": ret,
               "first": first, "final": last}
    atomic_write_text(out / "metrics.json", json.dumps(summary, indent=1))
    line = (f"{title}: steps={len(metrics)} return/agent={ret:.2f} "
            f"radius_max {first['radius_max']:.2f}->{last['radius_max']:.2f} "
            f"min_distance={last['min_distance']:.3f} collisions={last['collisions']} "
            f"components={last['components']}"
            + (f" lambda2={last['lambda2']:.3f}" if "lambda2" in last else ""))
    print(line)
    print(f"wrote {out / 'trajectories.png'}" + (f", {out / 'episode.gif'}" if frames else "")
          + f", {out / 'metrics.json'}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    main()
