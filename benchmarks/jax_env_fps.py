"""Env-only throughput of ``swarm_marl.jax_env`` beside JaxMARL's MPE ``simple_spread``.

Both envs run the same timed program: B swarms (``jax.vmap`` of the env's ``step``, JaxMARL's
auto-reset included), T steps under ``jax.lax.scan``, random actions drawn inside the scan
(uniform in each env's action space), all jitted once; the rate is agent-steps per wall second
(B · N · T / time), warm-up (compilation) excluded, median of repeats, the two systems timed
in alternation. JaxMARL's
``MPE_simple_spread_v3`` runs with N agents, N landmarks and continuous actions, at the same B.
The default T = 1000 spans two episodes of the default ``max_cycles`` (500) and forty of MPE's
(25), so that both envs' auto-resets are part of what is timed.

    python -m benchmarks.jax_env_fps [--b 256] [--n 10] [--t 1000] [--repeats 5]
        [--scenario aggregation] [--json out.json]

:func:`measure` is what ``benchmarks.throughput`` (or a test) can call: it returns one row per
system, with ``agent_steps_per_s`` and the ratio to JaxMARL.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

__all__ = ["compile_rollout", "main", "measure", "rollout_rate"]


def compile_rollout(env, b: int, t: int):
    """``(run, compile_s)``: ``run(key)`` steps ``b`` copies of the JaxMARL-style ``env``
    ``t`` times under ``lax.scan`` (random actions uniform in the action space), jitted and
    compiled (``compile_s`` the seconds the first call took)."""
    import jax
    import jax.numpy as jnp

    agents = list(env.agents)
    spaces = [env.action_space(a) for a in agents]
    low = jnp.stack([jnp.broadcast_to(jnp.asarray(s.low, jnp.float32), s.shape) for s in spaces])
    high = jnp.stack([jnp.broadcast_to(jnp.asarray(s.high, jnp.float32), s.shape) for s in spaces])
    step = jax.vmap(env.step)

    def body(carry, _):
        state, key = carry
        key, k_act, k_step = jax.random.split(key, 3)
        u = jax.random.uniform(k_act, (b,) + low.shape)
        act = low + (high - low) * u
        actions = {a: act[:, i] for i, a in enumerate(agents)}
        _, state, rewards, dones, _ = step(jax.random.split(k_step, b), state, actions)
        return (state, key), rewards[agents[0]].sum()

    @jax.jit
    def run(key):
        k0, key = jax.random.split(key)
        _, state = jax.vmap(env.reset)(jax.random.split(k0, b))
        (state, _), out = jax.lax.scan(body, (state, key), None, length=t)
        return out.sum()

    t0 = time.perf_counter()
    run(jax.random.key(0)).block_until_ready()
    return run, time.perf_counter() - t0


def _time(run, r: int) -> float:
    import jax

    t0 = time.perf_counter()
    run(jax.random.key(r + 1)).block_until_ready()
    return time.perf_counter() - t0


def rollout_rate(env, b: int, t: int, repeats: int) -> dict:
    """Time ``t`` vmapped steps of ``b`` copies of ``env`` (median of ``repeats`` runs after
    the compiling one): ``{"agent_steps_per_s", "env_steps_per_s", "seconds", "compile_s"}``."""
    run, compile_s = compile_rollout(env, b, t)
    sec = statistics.median(_time(run, r) for r in range(repeats))
    return _rates(len(env.agents), b, t, sec, compile_s)


def _rates(n: int, b: int, t: int, sec: float, compile_s: float) -> dict:
    return {"agent_steps_per_s": b * n * t / sec, "env_steps_per_s": b * t / sec,
            "seconds": sec, "compile_s": compile_s}


def measure(b: int = 256, n: int = 10, t: int = 1000, repeats: int = 5,
            scenario: str = "aggregation", peer: bool = True) -> list[dict]:
    """Rows ``{system, B, N, T, agent_steps_per_s, ...}``: ``swarm_marl.jax_env(scenario)`` and,
    when jaxmarl is installed and ``peer``, JaxMARL's ``simple_spread`` with N agents, timed
    in alternation (one run of each per repeat, so a machine whose load drifts weighs on both
    alike); ``ratio`` is ours over JaxMARL's."""
    import jax

    import swarm_marl

    systems = [(f"swarm_marl.jax_env({scenario!r})", swarm_marl.jax_env(scenario, n_agents=n))]
    if peer:
        try:
            from swarm_marl.jax.env import _quiet_stdout

            with _quiet_stdout():
                import jaxmarl
                from jaxmarl.environments.mpe.default_params import CONTINUOUS_ACT
        except ImportError:  # pragma: no cover - jaxmarl is in the jax extra
            jaxmarl = None
        if jaxmarl is not None:
            systems.append(("JaxMARL MPE_simple_spread_v3", jaxmarl.make(
                "MPE_simple_spread_v3", num_agents=n, num_landmarks=n,
                action_type=CONTINUOUS_ACT)))
    compiled = [compile_rollout(env, b, t) for _, env in systems]
    times = [[] for _ in systems]
    for r in range(repeats):
        for i, (run, _) in enumerate(compiled):
            times[i].append(_time(run, r))
    rows = []
    for (name, env), (_, compile_s), ts in zip(systems, compiled, times):
        k = len(env.agents) * b * t
        rows.append({"system": name, "B": b, "N": n, "T": t,
                     **_rates(len(env.agents), b, t, statistics.median(ts), compile_s),
                     "min": k / max(ts), "max": k / min(ts), "device": str(jax.devices()[0])})
    if len(rows) > 1:
        for r in rows:
            r["ratio"] = r["agent_steps_per_s"] / rows[-1]["agent_steps_per_s"]
    return rows


def table(rows: list[dict]) -> str:
    out = ["| system | B | N | T | agent-steps/s | env-steps/s | ratio | compile s | device |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else "-"
        out.append(f"| {r['system']} | {r['B']} | {r['N']} | {r['T']} | "
                   f"{r['agent_steps_per_s']:.3g} | {r['env_steps_per_s']:.3g} | {ratio} | "
                   f"{r['compile_s']:.1f} | {r['device']} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--b", type=int, default=256, help="swarms (vmapped envs)")
    ap.add_argument("--n", type=int, default=10, help="agents per swarm")
    ap.add_argument("--t", type=int, default=1000, help="steps per timed scan")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scenario", default="aggregation")
    ap.add_argument("--no-peer", action="store_true", help="skip JaxMARL's simple_spread")
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    rows = measure(args.b, args.n, args.t, args.repeats, args.scenario, not args.no_peer)
    print(table(rows))
    if args.json:
        from train.common_io import atomic_write_text

        atomic_write_text(args.json, json.dumps(rows, indent=2))
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
