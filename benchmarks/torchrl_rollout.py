"""Where the time of a TorchRL rollout step goes, at (B swarms, N robots), beside VMAS.

``swarm_marl.torchrl_env(...).rollout(T)`` (as ``benchmarks.throughput`` times it) is split into
what it is made of, each timed alone on the same env (median of repeats, per rollout step):

* ``engine``: the batched engine's step alone (``env.engine.step``: saturation, dynamics, the
  proximity graph, observations, reward terms), no TorchRL;
* ``env_step``: TorchRL's ``step_and_maybe_reset`` around it (the env's ``_step``, the
  TensorDicts, TorchRL's done/reward checks and ``step_mdp``);
* ``rand_action``: TorchRL's random policy (the rollout's default);
* ``reset``: one full reset, divided by T (``rollout`` resets first);
* ``stack``: stacking T steps' TensorDicts into the rollout's ``[B, T]`` result.

The rest (``rollout - sum``) is what the parts do not show when timed alone: the rollout's own
loop (``td.update(policy(td))`` each step, the list of kept steps) and the caches the parts
share when they run interleaved. (Recycling the observation arrays, so that a rollout's steps
do not land on fresh memory, did not change the rollout's time in a before/after comparison.)
TorchRL's ``VmasEnv("flocking")`` rollout at the same (B, N, T) is timed in the same run
(skipped when VMAS is not installed).

    python -m benchmarks.torchrl_rollout [--b 256] [--n 10] [--t 50] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import time

from train.common_io import atomic_write_text


def _median_s(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--b", type=int, default=256, help="swarms (the env's batch size)")
    ap.add_argument("--n", type=int, default=10, help="robots per swarm")
    ap.add_argument("--t", type=int, default=50, help="rollout steps")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-vmas", action="store_true", help="skip the VMAS rollout")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    import swarm_marl

    torch.set_num_threads(os.cpu_count() or 1)
    b, n, t, reps = args.b, args.n, args.t, args.repeats
    env = swarm_marl.torchrl_env("aggregation", num_swarms=b, n_agents=n, seed=0)
    ms = {}
    ms["rollout"] = _median_s(lambda: env.rollout(t, break_when_any_done=False), reps) / t
    action = np.random.default_rng(0).uniform(-1, 1, (b, n, 2)).astype(np.float32)
    engine = env.engine
    engine.reset()
    ms["engine"] = _median_s(lambda: [engine.step(action) for _ in range(t)], reps) / t
    td = env.rand_action(env.reset())
    ms["env_step"] = _median_s(lambda: [env.step_and_maybe_reset(td) for _ in range(t)], reps) / t
    ms["rand_action"] = _median_s(lambda: [env.rand_action(td) for _ in range(t)], reps) / t
    ms["reset"] = _median_s(env.reset, reps) / t
    steps = [env.step(env.rand_action(td)) for _ in range(t)]
    ms["stack"] = _median_s(lambda: torch.stack(steps, -1), reps) / t
    ms = {k: v * 1e3 for k, v in ms.items()}
    parts = ms["env_step"] + ms["rand_action"] + ms["reset"] + ms["stack"]
    ms["rest"] = ms["rollout"] - parts
    out = {"b": b, "n": n, "t": t, "ms_per_step": ms,
           "agent_steps_per_s": b * n / ms["rollout"] * 1e3}
    if not args.no_vmas:
        try:
            from torchrl.envs.libs.vmas import VmasEnv
        except ImportError:
            VmasEnv = None
        if VmasEnv is not None:
            torch.manual_seed(0)
            peer = VmasEnv("flocking", num_envs=b, n_agents=n, device="cpu",
                           continuous_actions=True, seed=0)
            v = _median_s(lambda: peer.rollout(t, break_when_any_done=False), 3) / t * 1e3
            out["vmas_ms_per_step"] = v
            out["vmas_agent_steps_per_s"] = b * n / v * 1e3
            out["ratio"] = v / ms["rollout"]
    print(f"torchrl_env rollout at (B, N, T) = ({b}, {n}, {t}), ms per rollout step "
          f"({os.cpu_count()} cores):")
    print("| part | ms | share |")
    print("|---|---:|---:|")
    for key in ("engine", "env_step", "rand_action", "reset", "stack", "rest", "rollout"):
        share = ms[key] / ms["rollout"]
        label = {"env_step": "env_step (engine included)", "reset": "reset / T"}.get(key, key)
        print(f"| {label} | {ms[key]:.3f} | {share:.0%} |")
    print(f"swarm_marl: {out['agent_steps_per_s'] / 1e6:.3f}M agent-steps/s", end="")
    if "ratio" in out:
        print(f"; VMAS flocking: {out['vmas_ms_per_step']:.2f} ms/step "
              f"({out['vmas_agent_steps_per_s'] / 1e3:.1f}k); ratio {out['ratio']:.2f}x")
    else:
        print()
    if args.json:
        atomic_write_text(args.json, json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
