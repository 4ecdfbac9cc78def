"""Where a step's time goes: cProfile of ``ParallelEnv.step`` for one swarm of n robots.

    python -m benchmarks.profile_step --n 10 --steps 2000
    python -m benchmarks.profile_step --n 10000 --steps 5 --no-lambda2
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats

import numpy as np

import swarm_marl


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="aggregation")
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--no-lambda2", action="store_true")
    ap.add_argument("--top", type=int, default=20)
    args = ap.parse_args(argv)
    kw = {"compute_lambda2": False} if args.no_lambda2 else {}
    env = swarm_marl.parallel_env(args.scenario, n_agents=args.n, max_cycles=10**9, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    size = env.action_space("agent_0").shape
    pool = [{a: rng.uniform(-1, 1, size).astype(np.float32) for a in env.agents} for _ in range(8)]
    for k in range(3):
        env.step(pool[k % 8])  # warm-up (compilation, caches)
    prof = cProfile.Profile()
    prof.enable()
    for k in range(args.steps):
        env.step(pool[k % 8])
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(args.top)
    print(out.getvalue())
    return out.getvalue()


if __name__ == "__main__":
    main()
