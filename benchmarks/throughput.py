"""Throughput of swarm_marl against its peers, measured in one run on this machine.

Prints a Markdown table of env-steps/s, agent-steps/s (agents × env-steps / wall second), the
ratio to each peer at the same (B, N), and the peak memory of the timed section.

Every user route is measured with its defaults (nothing switched off: infos, validation, λ2
as the route ships it), with random actions from a pre-generated pool, warm-up excluded, median
of repeats; the core alone stays as one labelled row:

* ``parallel``: the PettingZoo ``ParallelEnv`` (dicts, per-agent infos and all) at
  n = 3, 10, 30, 100, 1000; against MPE2 ``simple_spread_v4`` at n = 3, 10, 30.
* ``sb3``: ``swarm_marl.sb3_vec_env`` (``step_async`` + ``step_wait``, lean infos) at
  (B, N) = (16, 10), (256, 10), (256, 50); against VMAS ``flocking`` native on CPU at the same
  (B, N).
* ``torchrl``: ``swarm_marl.torchrl_env(...).rollout(T)`` at (256, 10), (256, 50); against
  TorchRL's ``VmasEnv("flocking")`` rollout at the same (B, N) and T.
* ``batched``: the batched core alone (``Scenario.step`` on B swarms: saturation, dynamics, the
  proximity graph, observations packed to float32, every reward term, every metric, no adapter)
  at (32, 10), (256, 10), (256, 50), (2048, 10); against VMAS ``flocking`` and ``navigation``
  on CPU, and a bare all-pairs numpy step (pairwise differences, Gaussian repulsion + linear
  attraction within r, sum, saturation, Euler; no observations, rewards or metrics) — the floor
  for this kind of code.

* ``jax``: ``swarm_marl.jax_env`` env-only on every scenario at (B = 256, n = 10) against
  JaxMARL's MPE ``simple_spread`` with 10 agents at the same B (:mod:`benchmarks.jax_env_fps`:
  jit, vmap over the swarms, ``lax.scan`` over 1000 steps, auto-reset, random actions); and the
  JAX trainer :mod:`train.jax_ppo` end to end at n = 10 against BenchMARL's
  MAPPO-MLP loop (one seed) on ``torchrl_env``, with the same network sizes and update budget,
  at two budgets (:func:`ppo_budgets`): the card's (``train.benchmark``'s PPO defaults; IPPO
  and MAPPO with one seed, IPPO with 10 seeds in one program) and ``train.jax_ppo``'s own
  defaults (IPPO, one seed), each loop configured the same and timed in the run, first chunk /
  iteration excluded (compilation, warm-up; the row "with compilation" keeps it); and, without
  ``--quick``, ``train.jax_ppo``'s defaults on 10 seeds x 1.3M agent-steps (the card's budget
  per run), its wall time printed under the table.

Peers are skipped when their package is not installed (``pip install vmas mpe2``).

On a machine whose speed drifts during the run, ``--rounds R`` runs the whole set R times, one
round after another, so every system is timed early and late alike: each row is then the
median of its R round medians, its min – max spans every repeat of every round, and
``round_rates`` in the JSON keeps each round's median.

Usage::

    python -m benchmarks.throughput [--quick] [--only parallel,sb3,torchrl,batched,jax] [--rounds R]
        [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
import tracemalloc

import numpy as np

from train.common_io import atomic_write_text

PARALLEL_N = (3, 10, 30, 100, 1000)
MPE_N = (3, 10, 30)
BATCHED = ((32, 10), (256, 10), (256, 50), (2048, 10))
SB3 = ((16, 10), (256, 10), (256, 50))
TORCHRL = ((256, 10), (256, 50))
#: steps per timed TorchRL rollout
ROLLOUT_T = 50


def bench(step, agents_per_call: int, quick: bool, memory: bool = True) -> dict:
    """Time ``step(k)``; return median/min/max agent-steps/s and the timed section's peak memory.

    A call slower than a repeat's budget (e.g. a whole rollout of a slow peer) is timed once
    per repeat, after one warm-up call.
    """
    rep_s = 0.2 if quick else 0.6
    repeats = 3 if quick else 5
    step(0)
    t0 = time.perf_counter()
    w = 0
    while w < 2 or time.perf_counter() - t0 < rep_s:
        step(w + 1)
        w += 1
        if time.perf_counter() - t0 > 2 * rep_s:
            break
    est = (time.perf_counter() - t0) / w
    spr = 1 if est > rep_s else max(2, int(math.ceil(rep_s / est)))
    if est > 5.0:
        repeats = 3
    rates = []
    k = 0
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(spr):
            step(k)
            k += 1
        rates.append(agents_per_call * spr / (time.perf_counter() - t))
    peak = None
    if memory:  # a separate short pass: tracemalloc slows every allocation, so never time it
        tracemalloc.start()
        for _ in range(3):
            step(k)
            k += 1
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return {"agent_steps_per_s": statistics.median(rates), "min": min(rates), "max": max(rates),
            "repeats": repeats, "steps_per_repeat": spr, "peak_mem_bytes": peak}


# -- swarm_marl -----------------------------------------------------------------------------
def run_parallel(quick: bool) -> list[dict]:
    import swarm_marl

    out = []
    for n in PARALLEL_N:
        env = swarm_marl.parallel_env("aggregation", n_agents=n, max_cycles=10**9)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        pool = [dict(zip(env.agents, rng.uniform(-1, 1, (n, 2)).astype(np.float32)))
                for _ in range(16)]
        r = bench(lambda k, env=env, pool=pool: env.step(pool[k % 16]), n, quick)
        r.update(system="swarm_marl ParallelEnv aggregation", n_agents=n, num_envs=1)
        out.append(r)
        print(f"  swarm_marl parallel n={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def run_batched(quick: bool, lambda2: bool) -> list[dict]:
    from swarm_marl.scenarios import make_scenario

    out = []
    for b, n in BATCHED:
        sc = make_scenario("aggregation", n_agents=n, compute_lambda2=lambda2)
        state, _, _ = sc.reset(np.random.default_rng(0), b)
        pool = [np.random.default_rng(i).uniform(-1, 1, (b, n, 2)) for i in range(4)]
        box = {"s": state}

        def step(k, sc=sc, pool=pool, box=box):
            res = sc.step(box["s"], pool[k % 4])
            sc.layout.flatten(res.obs)
            box["s"] = res.state

        r = bench(step, b * n, quick)
        r.update(system="swarm_marl batched core alone, aggregation (no adapter)"
                 + (" (+λ2 every step)" if lambda2 else ""),
                 n_agents=n, num_envs=b)
        out.append(r)
        print(f"  swarm_marl batched B={b} N={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def run_dynamics(quick: bool, b: int = 256, n: int = 10) -> list[dict]:
    """The batched core (as :func:`run_batched`) on aggregation at (B, N) = (256, 10) with each
    ``dynamics``: the step cost of the unicycle (arcs, headings, the heading field) against
    the single integrator, in the same run. Every call steps the same reset state (the same
    positions for both: headings are drawn last), so both rows time one configuration; a long
    random walk would spread the swarms differently and change the neighbour counts."""
    from swarm_marl.scenarios import make_scenario

    out = []
    for dynamics in ("single_integrator", "unicycle"):
        sc = make_scenario("aggregation", n_agents=n, dynamics=dynamics)
        state, _, _ = sc.reset(np.random.default_rng(0), b)
        pool = [np.random.default_rng(i).uniform(-1, 1, (b, n, 2)) for i in range(4)]

        def step(k, sc=sc, pool=pool, state=state):
            sc.layout.flatten(sc.step(state, pool[k % 4]).obs)

        r = bench(step, b * n, quick)
        r.update(system=f"swarm_marl batched core alone, aggregation, dynamics={dynamics}",
                 n_agents=n, num_envs=b)
        out.append(r)
        print(f"  swarm_marl batched {dynamics} B={b} N={n}: {r['agent_steps_per_s']:.4g}",
              file=sys.stderr)
    return out


def run_sb3(quick: bool) -> list[dict]:
    try:
        import swarm_marl
        swarm_marl.sb3_vec_env("aggregation", num_swarms=1, n_agents=2)
    except ImportError:
        return []
    out = []
    for b, n in SB3:
        venv = swarm_marl.sb3_vec_env("aggregation", num_swarms=b, n_agents=n, seed=0)
        venv.reset()
        pool = [np.random.default_rng(i).uniform(-1, 1, (b * n, 2)).astype(np.float32)
                for i in range(4)]
        r = bench(lambda k, venv=venv, pool=pool: venv.step(pool[k % 4]), b * n, quick)
        r.update(system="swarm_marl sb3_vec_env aggregation", n_agents=n, num_envs=b)
        out.append(r)
        print(f"  swarm_marl sb3 B={b} N={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def _torch_threads() -> None:
    import torch

    torch.set_num_threads(os.cpu_count() or 1)


def _rollouts(make, system: str, quick: bool) -> list[dict]:
    """Time ``make(b, n).rollout(ROLLOUT_T)`` at every (B, N) of ``TORCHRL``."""
    _torch_threads()
    out = []
    for b, n in TORCHRL:
        env = make(b, n)
        r = bench(lambda k, env=env: env.rollout(ROLLOUT_T, break_when_any_done=False),
                  b * n * ROLLOUT_T, quick, memory=False)
        r.update(system=f"{system} (rollout T={ROLLOUT_T})", n_agents=n, num_envs=b,
                 peer_group="torchrl")
        out.append(r)
        print(f"  {system} B={b} N={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def run_torchrl(quick: bool) -> list[dict]:
    try:
        import swarm_marl
        from swarm_marl.envs import torchrl_env as _  # noqa: F401
    except ImportError:
        return []
    return _rollouts(lambda b, n: swarm_marl.torchrl_env("aggregation", num_swarms=b, n_agents=n,
                                                         seed=0),
                     "swarm_marl torchrl_env aggregation", quick)


def run_torchrl_vmas(quick: bool) -> list[dict]:
    try:
        import torch
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return []

    def make(b, n):
        torch.manual_seed(0)
        return VmasEnv("flocking", num_envs=b, n_agents=n, device="cpu", continuous_actions=True,
                       seed=0)

    return _rollouts(make, "TorchRL VmasEnv flocking", quick)


# -- peers ----------------------------------------------------------------------------------
def run_mpe(quick: bool) -> list[dict]:
    try:
        from mpe2 import simple_spread_v4 as simple_spread
    except ImportError:
        return []
    out = []
    for n in MPE_N:
        env = simple_spread.parallel_env(N=n, continuous_actions=True, max_cycles=10**9)
        env.reset(seed=0)
        space = env.action_space(env.agents[0])
        rng = np.random.default_rng(0)
        pool = [dict(zip(env.agents, rng.uniform(space.low, space.high, (n,) + space.shape)
                         .astype(space.dtype))) for _ in range(16)]
        r = bench(lambda k, env=env, pool=pool: env.step(pool[k % 16]), n, quick)
        r.update(system="MPE2 simple_spread_v4 (parallel, continuous)", n_agents=n, num_envs=1)
        out.append(r)
        print(f"  mpe n={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def run_vmas(quick: bool, shapes=BATCHED, scenarios=("flocking", "navigation")) -> list[dict]:
    try:
        import torch
        import vmas
    except ImportError:
        return []
    torch.set_num_threads(os.cpu_count() or 1)
    out = []
    for scen in scenarios:
        for b, n in shapes:
            kw = {"n_agents": n}
            if scen == "navigation" and n > 10:
                s = round(math.sqrt(n / 10), 3)
                kw.update(world_spawning_x=s, world_spawning_y=s)
            torch.manual_seed(0)
            env = vmas.make_env(scen, num_envs=b, device="cpu", continuous_actions=True, seed=0, **kw)
            pool = [[env.get_random_action(a) for a in env.agents] for _ in range(4)]
            r = bench(lambda k, env=env, pool=pool: env.step(pool[k % 4]), n * b, quick, memory=False)
            r.update(system=f"VMAS {scen} (cpu)", n_agents=n, num_envs=b)
            out.append(r)
            print(f"  vmas {scen} B={b} N={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def floor_step_factory(b: int, n: int, chunk_pairs: int = 1 << 16):
    """The bare all-pairs numpy step (float64), in place, with preallocated buffers.

    As in the peers' reference floor, the batch is processed in chunks of about ``chunk_pairs``
    pairs so the (cb, n, n) temporaries stay in the L2 cache.
    """
    r2, k_rep, sig2, k_att, u_max, dt = 3.0**2, 2.0, 1.0, 0.5, 1.0, 0.05
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (b, n, 2))
    acts = rng.uniform(-1, 1, (4, b, n, 2))
    cb = max(1, min(b, chunk_pairs // (n * n)))
    dx = np.empty((cb, n, n))
    dy = np.empty_like(dx)
    d2 = np.empty_like(dx)
    w = np.empty_like(dx)
    m = np.empty((cb, n, n), bool)
    u = np.empty((cb, n, 2))
    nrm = np.empty((cb, n))

    def chunk(xc, ac):
        c = xc.shape[0]
        dxc, dyc, d2c, wc, mc, uc, nc = dx[:c], dy[:c], d2[:c], w[:c], m[:c], u[:c], nrm[:c]
        px, py = xc[..., 0], xc[..., 1]
        np.subtract(px[:, :, None], px[:, None, :], out=dxc)
        np.subtract(py[:, :, None], py[:, None, :], out=dyc)
        np.multiply(dxc, dxc, out=d2c)
        np.multiply(dyc, dyc, out=wc)
        np.add(d2c, wc, out=d2c)
        np.less_equal(d2c, r2, out=mc)
        np.multiply(d2c, -1.0 / sig2, out=wc)
        np.maximum(wc, -60.0, out=wc)
        np.exp(wc, out=wc)
        np.multiply(wc, k_rep, out=wc)
        np.subtract(wc, k_att, out=wc)
        np.multiply(wc, mc, out=wc)
        uc[...] = ac
        uc[..., 0] += np.einsum("bij,bij->bi", wc, dxc)
        uc[..., 1] += np.einsum("bij,bij->bi", wc, dyc)
        np.einsum("bik,bik->bi", uc, uc, out=nc)
        np.sqrt(nc, out=nc)
        np.maximum(nc, 1e-12, out=nc)
        np.minimum(1.0, u_max / nc, out=nc)
        np.multiply(uc, nc[..., None], out=uc)
        xc += dt * uc

    def step(k):
        a = acts[k % 4]
        for s in range(0, b, cb):
            chunk(x[s:s + cb], a[s:s + cb])

    return step


def run_floor(quick: bool) -> list[dict]:
    out = []
    for b, n in BATCHED:
        r = bench(floor_step_factory(b, n), b * n, quick)
        r.update(system="numpy floor all-pairs (float64)", n_agents=n, num_envs=b)
        out.append(r)
        print(f"  floor B={b} N={n}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


# -- the JAX trainer against BenchMARL's loop ---------------------------------------------------
#: the card's env (train.benchmark): 10 robots, the scenario's own horizon, 9 neighbour slots
PPO_TASK = {"n_agents": 10, "max_neighbors": 9}
#: the card's budget per run, agent-steps (130,000 frames of 10 robots)
CARD_AGENT_STEPS = 1_300_000


def ppo_budgets() -> dict[str, dict]:
    """The two update budgets both loops are timed at, each the same for the JAX trainer and
    BenchMARL's loop: ``card``, train.benchmark's PPO defaults (``--frames-per-batch`` from
    ``--n-envs`` swarms, ``--ppo-epochs`` passes in minibatches of ``--ppo-minibatch`` frames,
    ``--mlp-cells``), and ``jax_defaults``, train.jax_ppo's own (``--n-envs`` x
    ``--rollout-steps`` frames, ``--epochs`` passes of ``--minibatches`` minibatches,
    ``--hidden``). Read from the two Args dataclasses, so the benchmark follows their defaults."""
    from train.benchmark.config import Args as CardArgs
    from train.jax_ppo import Args as JaxArgs

    card, jx = CardArgs(), JaxArgs()
    frames = jx.n_envs * jx.rollout_steps
    return {
        "card": {"n_envs": card.n_envs, "frames": card.frames_per_batch,
                 "epochs": card.ppo_epochs, "minibatch": card.ppo_minibatch,
                 "cells": tuple(int(c) for c in card.mlp_cells.split(","))},
        "jax_defaults": {"n_envs": jx.n_envs, "frames": frames, "epochs": jx.epochs,
                         "minibatch": frames // jx.minibatches,
                         "cells": tuple(int(c) for c in jx.hidden.split(","))},
    }


def _budget_label(name: str, c: dict) -> str:
    return (f"{'the card' if name == 'card' else 'jax_ppo defaults'}: {c['frames']}-frame "
            f"batches from {c['n_envs']} swarms, {c['epochs']} epochs x minibatches of "
            f"{c['minibatch']} frames")


def _jax_ppo(argv: list[str], process: bool = False) -> list[dict]:
    """``train.jax_ppo`` with ``argv`` into a temporary folder, no evaluation: in this process,
    or (``process``) as its own ``python -m train.jax_ppo``, which picks its host devices before
    JAX starts, as from the command line."""
    import json
    import subprocess
    import tempfile
    from pathlib import Path

    from train import jax_ppo

    with tempfile.TemporaryDirectory(prefix="jax_ppo_fps_") as out:
        argv = argv + ["--out", out, "--eval-episodes", "0", "--no-progress", "--no-resume",
                       "--n-agents", str(PPO_TASK["n_agents"]), "--env-kwargs",
                       json.dumps({"max_neighbors": PPO_TASK["max_neighbors"]})]
        if not process:
            return jax_ppo.main(argv)
        subprocess.run([sys.executable, "-m", "train.jax_ppo", *argv], check=True)
        results = [json.loads(p.read_text()) for p in Path(out).glob("*/result.json")]
        return sorted(results, key=lambda r: r["seed"])


def _budget_argv(c: dict, updates: int, seeds: str) -> list[str]:
    per_update = c["frames"] * PPO_TASK["n_agents"]
    return ["--seeds", seeds, "--total-agent-steps", str(updates * per_update),
            "--chunks", str(updates), "--n-envs", str(c["n_envs"]),
            "--rollout-steps", str(c["frames"] // c["n_envs"]), "--epochs", str(c["epochs"]),
            "--minibatches", str(c["frames"] // c["minibatch"]),
            "--hidden", ",".join(map(str, c["cells"]))]


def _row(system: str, c: dict, group: str, rate: float, lo: float | None = None,
         hi: float | None = None, **extra) -> dict:
    return {"system": system, "n_agents": PPO_TASK["n_agents"], "num_envs": c["n_envs"],
            "peer_group": group, "agent_steps_per_s": rate,
            "min": rate if lo is None else lo, "max": rate if hi is None else hi,
            "peak_mem_bytes": None, **extra}


#: the env-only rows of the ``jax`` part: (B, n) and the scenarios timed (JaxMARL's
#: ``simple_spread`` with n agents and n landmarks beside the first)
JAX_ENV = {"b": 256, "n": 10, "scenarios": ("aggregation", "obstacles", "path_following",
                                            "rendezvous")}


def run_jax_env(quick: bool) -> list[dict]:
    """``swarm_marl.jax_env`` env-only (jit + vmap over B swarms + ``lax.scan``, JaxMARL's
    auto-reset, random actions) against JaxMARL's MPE ``simple_spread`` at the same (B, n):
    :func:`benchmarks.jax_env_fps.measure`, peer group ``jax_env``."""
    try:
        import jax  # noqa: F401
    except ImportError:
        return []
    from benchmarks.jax_env_fps import measure

    out = []
    for i, scenario in enumerate(JAX_ENV["scenarios"][:1] if quick else JAX_ENV["scenarios"]):
        rows = measure(b=JAX_ENV["b"], n=JAX_ENV["n"], t=200 if quick else 1000,
                       repeats=2 if quick else 5, scenario=scenario, peer=i == 0)
        for r in rows:
            name = r["system"] if r["system"].startswith("swarm_marl") else \
                f"{r['system']} (JAX, vmap + scan)"
            out.append({"system": name + (" env-only" if name.startswith("swarm_marl") else ""),
                        "n_agents": r["N"], "num_envs": r["B"], "peer_group": "jax_env",
                        "agent_steps_per_s": r["agent_steps_per_s"], "min": r["min"],
                        "max": r["max"], "peak_mem_bytes": None})
            print(f"  {out[-1]['system']}: {r['agent_steps_per_s']:.4g}", file=sys.stderr)
    return out


def run_jax(quick: bool) -> list[dict]:
    """train.jax_ppo against BenchMARL's MAPPO loop, same network sizes and update budget, at
    each of :func:`ppo_budgets` (peer groups ``ppo_card`` and ``ppo_jax_defaults``)."""
    try:
        import jax  # noqa: F401
    except ImportError:
        return []
    out = []
    updates = 4 if quick else 8
    for name, c in ppo_budgets().items():
        group = f"ppo_{name}"
        per_update = c["frames"] * PPO_TASK["n_agents"]
        for algorithm in ("ippo", "mappo") if name == "card" else ("ippo",):
            (res,) = _jax_ppo(["--algorithm", algorithm, *_budget_argv(c, updates, "0-0")])
            rates = [per_update / t for t in res["chunk_s"][1:]]  # the first chunk compiles
            system = f"swarm_marl train.jax_ppo {algorithm.upper()} (1 seed; {_budget_label(name, c)})"
            out.append(_row(system, c, group, per_update * len(rates) / sum(res["chunk_s"][1:]),
                            min(rates), max(rates)))
            if name == "card":
                out.append(_row(system.replace("1 seed;", "1 seed, with compilation;"), c,
                                group + "_compiled", res["agent_steps"] / res["train_wall_s"]))
            print(f"  jax_ppo {algorithm} ({name}): {out[-1]['agent_steps_per_s']:.4g}",
                  file=sys.stderr)
        if name == "card":  # the same budget per seed, 10 seeds in one program (two host devices)
            (res, *rest) = _jax_ppo(_budget_argv(c, updates, "0-9"), process=True)
            seeds = 1 + len(rest)
            rates = [seeds * per_update / t for t in res["chunk_s"][1:]]
            out.append(_row(f"swarm_marl train.jax_ppo IPPO ({seeds} seeds in one program; "
                            f"{_budget_label(name, c)})", c, group,
                            seeds * per_update * len(rates) / sum(res["chunk_s"][1:]),
                            min(rates), max(rates)))
            print(f"  jax_ppo ippo {seeds} seeds: {out[-1]['agent_steps_per_s']:.4g}",
                  file=sys.stderr)
        out.append(_benchmarl_loop(quick, name, c))
    if not quick:  # the card's budget on 10 seeds with train.jax_ppo's defaults
        results = _jax_ppo(["--seeds", "0-9", "--total-agent-steps", str(CARD_AGENT_STEPS)],
                           process=True)
        wall = results[0]["train_wall_s"]
        c = ppo_budgets()["jax_defaults"]
        out.append(_row("swarm_marl train.jax_ppo IPPO (defaults, 10 seeds x 1.3M)", c,
                        "jax_seeds", sum(r["agent_steps"] for r in results) / wall,
                        wall_s=wall, seeds=len(results),
                        agent_steps_per_seed=results[0]["agent_steps"]))
        print(f"  jax_ppo 10 seeds: {wall:.1f} s", file=sys.stderr)
    return out


def _benchmarl_loop(quick: bool, name: str, c: dict) -> dict:
    """BenchMARL's MAPPO-MLP loop (benchmarks.benchmarl_fps) on torchrl_env with the card's task,
    the budget ``c``'s MLPs and update budget; agent-steps/s of collection + training."""
    import dataclasses
    from unittest import mock

    from benchmarl.models import MlpConfig

    from benchmarks.benchmarl_fps import run
    from swarm_marl.envs.benchmarl_tasks import SwarmTask

    base = MlpConfig.get_from_yaml()
    cells = list(c["cells"])
    # benchmarl_fps.run takes BenchMARL's default MLP (256-256) for the policy and the critic
    with mock.patch.object(MlpConfig, "get_from_yaml",
                           lambda *a, **k: dataclasses.replace(base, num_cells=cells)):
        r = run(SwarmTask.AGGREGATION.get_task(dict(PPO_TASK)), c["frames"], 3 if quick else 4,
                c["n_envs"], minibatch_iters=c["epochs"], minibatch_size=c["minibatch"])
    rate = r["loop_fps"] * PPO_TASK["n_agents"]
    print(f"  benchmarl mappo loop ({name}): {rate:.4g}", file=sys.stderr)
    return _row(f"BenchMARL MAPPO-MLP loop (torchrl_env; {_budget_label(name, c)})", c,
                f"ppo_{name}", rate, benchmarl=r)


def jax_summary(results: list[dict]) -> str:
    """The lines printed under the table for the ``jax`` part (the 10-seed wall time)."""
    return "\n".join(f"{r['system']}: {r['seeds']} seeds x {r['agent_steps_per_seed']} "
                     f"agent-steps in {r['wall_s']:.1f} s of training (target: under 300 s)"
                     for r in results if "wall_s" in r)


# -- report ---------------------------------------------------------------------------------
def fmt_rate(v: float) -> str:
    for unit, s in ((1e6, "M"), (1e3, "k")):
        if v >= unit:
            return f"{v / unit:.3g} {s}"
    return f"{v:.3g}"


def table(results: list[dict]) -> str:
    peers = [r for r in results if not r["system"].startswith("swarm_marl")]
    rows = ["| system | agents n | envs B | env-steps/s | agent-steps/s (median) | min – max "
            "| peak mem (timed) | ratio to peers at same (B, n) |",
            "|---|---:|---:|---:|---:|---|---:|---|"]
    for r in results:
        rate = r["agent_steps_per_s"]
        env_steps = rate / r["n_agents"] / r["num_envs"]
        ratios = ""
        if r["system"].startswith("swarm_marl"):
            same = [p for p in peers if p["n_agents"] == r["n_agents"] and p["num_envs"] == r["num_envs"]
                    and p.get("peer_group") == r.get("peer_group")]
            ratios = "; ".join(f"{rate / p['agent_steps_per_s']:.2f}× {p['system'].split(' (')[0]}"
                               for p in same)
        mem = r.get("peak_mem_bytes")
        mem_s = f"{mem / 2**20:.1f} MiB" if mem else "n/a"
        rows.append(f"| {r['system']} | {r['n_agents']} | {r['num_envs']} | {fmt_rate(env_steps)} | "
                    f"{fmt_rate(rate)} | {fmt_rate(r['min'])} – {fmt_rate(r['max'])} | {mem_s} | {ratios} |")
    return "\n".join(rows)


def combine_rounds(rounds: list[list[dict]]) -> list[dict]:
    """One row per system from R rounds of the same rows (same systems, same order): the median
    of the rounds' medians, min and max over every repeat, the largest peak memory."""
    first = rounds[0]
    if any(len(r) != len(first) for r in rounds):
        raise ValueError("every round must time the same systems")
    out = []
    for i, row in enumerate(first):
        same = [r[i] for r in rounds]
        if any((x["system"], x["n_agents"], x["num_envs"])
               != (row["system"], row["n_agents"], row["num_envs"]) for x in same):
            raise ValueError(f"round rows differ at {i}: {[x['system'] for x in same]}")
        merged = dict(row)
        rates = [x["agent_steps_per_s"] for x in same]
        merged.update(agent_steps_per_s=statistics.median(rates), round_rates=rates,
                      min=min(x["min"] for x in same), max=max(x["max"] for x in same))
        mems = [x["peak_mem_bytes"] for x in same if x.get("peak_mem_bytes") is not None]
        merged["peak_mem_bytes"] = max(mems) if mems else None
        out.append(merged)
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter repeats")
    ap.add_argument("--only", default="parallel,sb3,torchrl,batched",
                    help="comma list: parallel, sb3, torchrl, batched, jax (not run by default)")
    ap.add_argument("--lambda2", action="store_true", help="also time the batched core with λ2")
    ap.add_argument("--rounds", type=int, default=1,
                    help="time the whole set this many times, one round after another (>= 1); "
                         "each row is the median over the rounds")
    ap.add_argument("--json", default=None, help="write the raw results here")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    parts = set(args.only.split(","))
    unknown = parts - {"parallel", "sb3", "torchrl", "batched", "jax"}
    if unknown:
        ap.error(f"--only takes parallel, sb3, torchrl, batched, jax; got {sorted(unknown)}")
    rounds = []
    for k in range(args.rounds):
        if args.rounds > 1:
            print(f"round {k + 1} of {args.rounds}", file=sys.stderr)
        rounds.append(_one_round(args, parts))
    results = combine_rounds(rounds) if args.rounds > 1 else rounds[0]
    info = {"python": platform.python_version(), "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "numpy": np.__version__, "rounds": args.rounds,
            "argv": sys.argv[1:] if argv is None else argv}
    print(f"machine: {info['cpus']} CPUs, {info['processor']}, Python {info['python']}, "
          f"numpy {info['numpy']}" + (f"; median of {args.rounds} rounds"
                                      if args.rounds > 1 else ""))
    print(table(results))
    if "jax" in parts:
        print(jax_summary(results))
    if args.json:
        atomic_write_text(args.json, json.dumps({"info": info, "results": results}, indent=1))
    return {"info": info, "results": results}


def _one_round(args, parts: set[str]) -> list[dict]:
    """Every system of ``parts`` timed once, in the table's order."""
    results: list[dict] = []
    if "parallel" in parts:
        results += run_parallel(args.quick) + run_mpe(args.quick)
    vmas_shapes = set()
    if "sb3" in parts:
        results += run_sb3(args.quick)
        vmas_shapes |= set(SB3)
    if "torchrl" in parts:
        results += run_torchrl(args.quick) + run_torchrl_vmas(args.quick)
    if "batched" in parts:
        results += run_batched(args.quick, False) + run_dynamics(args.quick)
        if args.lambda2:
            results += run_batched(args.quick, True)
        results += run_floor(args.quick)
        vmas_shapes |= set(BATCHED)
    if vmas_shapes:
        results += run_vmas(args.quick, tuple(sorted(vmas_shapes)), ("flocking",))
        if "batched" in parts:
            results += run_vmas(args.quick, BATCHED, ("navigation",))
    if "jax" in parts:
        results += run_jax_env(args.quick) + run_jax(args.quick)
    return results


if __name__ == "__main__":
    main()
