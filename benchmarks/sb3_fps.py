"""SB3 PPO training frames per second: the native swarm VecEnv vs PettingZoo MPE through SuperSuit.

Both sides run in the same process, one after the other, with the same PPO settings
(``MlpPolicy``, CPU, ``torch.set_num_threads(--threads)``), and the table reports SB3's own
``time/fps`` (frames = VecEnv slots stepped = agent-steps) at the first log (one rollout, no
update yet: the env's collection speed) and at the last log (after the PPO updates), plus wall
frames/s including the final update. ``mpe2`` must be installed for the MPE rows.

    python -m benchmarks.sb3_fps [--threads 1] [--repeats 2] [--total 20000]
"""

from __future__ import annotations

import argparse
import statistics
import time


def _recorder():
    from stable_baselines3.common.logger import KVWriter

    class Recorder(KVWriter):
        def __init__(self):
            self.rows = []

        def write(self, key_values, key_excluded, step=0):
            self.rows.append(dict(key_values))

        def close(self):
            pass

    return Recorder()


def _mpe():
    import supersuit as ss
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=3, continuous_actions=True, max_cycles=25)
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(env, 8, num_cpus=1, base_class="stable_baselines3")


def _swarm(n, b):
    import swarm_marl

    return lambda: swarm_marl.sb3_vec_env("aggregation", num_swarms=b, seed=0, n_agents=n,
                                          max_cycles=25 if n == 3 else 200)


def run_case(make, ppo_kwargs: dict, total: int, seed: int) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    venv = make()
    torch.manual_seed(seed)
    model = PPO("MlpPolicy", venv, verbose=0, device="cpu", **ppo_kwargs)
    rec = _recorder()
    model.set_logger(Logger(folder=None, output_formats=[rec]))
    t = time.perf_counter()
    model.learn(total_timesteps=total)
    wall = time.perf_counter() - t
    rows = [r for r in rec.rows if "time/fps" in r]
    venv.close()
    return {"first": rows[0]["time/fps"], "last": rows[-1]["time/fps"],
            "wall": model.num_timesteps / wall, "frames": model.num_timesteps}


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--total", type=int, default=20000)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    cases = [("swarm_marl native VecEnv, aggregation n=3 × 8 swarms (24 slots)", _swarm(3, 8)),
             ("MPE simple_spread N=3 × 8 copies, SuperSuit (24 slots)", _mpe),
             ("swarm_marl native VecEnv, aggregation n=10 × 16 swarms (160 slots)", _swarm(10, 16))]
    settings = [("n_steps=128", {"n_steps": 128}), ("SB3 defaults (n_steps=2048)", {})]
    out = []
    for label, kw in settings:
        for name, make in cases:
            if "160 slots" in name and not kw:
                continue  # one default rollout is 2048 × 160 frames: minutes of PPO update alone
            try:
                reps = [run_case(make, kw, args.total, s) for s in range(args.repeats)]
            except ImportError as exc:
                print(f"skipped {name}: {exc}")
                continue
            rec = {"case": name, "ppo": label, **{k: statistics.median(r[k] for r in reps)
                                                   for k in ("first", "last", "wall")},
                   "frames": reps[0]["frames"]}
            out.append(rec)
    print(f"torch threads: {args.threads}; median of {args.repeats} runs; {args.total} timesteps asked")
    print("| env | PPO | frames | time/fps first log (rollout only) | time/fps last log | wall frames/s |")
    print("|---|---|---:|---:|---:|---:|")
    for r in out:
        print(f"| {r['case']} | {r['ppo']} | {r['frames']} | {r['first']:.0f} | {r['last']:.0f} "
              f"| {r['wall']:.0f} |")
    return out


if __name__ == "__main__":
    main()
