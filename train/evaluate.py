"""Evaluate policies on identical seeded episodes and write a metrics table.

Runs any mix of ``random``, the analytic baselines (``baselines.names()``) and trained SB3
models (``ppo:PATH.zip`` / ``sac:PATH.zip``) and ``train.jax_ppo`` runs (``jax:RUN_FOLDER``) on
the same seeded initial conditions of one scenario (``env.reset(seed=s)`` draws the same start
for every policy), and writes the table as Markdown, CSV and JSON with 95 % confidence
intervals over seeds.

    python -m train.evaluate --scenario aggregation --policies random,local_aggregation --seeds 10
    python -m train.evaluate --scenario aggregation --policies ppo:runs/x/model.zip --n-agents 20 \
        --env-kwargs '{"max_neighbors": 9}'            # a policy trained at N=10, tested at N=20
    python -m train.evaluate --scenario aggregation --policies local_aggregation \
        --sweep faults.failure_rate=0,0.002,0.01 --sweep faults.position_noise=0,0.1,0.3

Metrics per episode (means over seeds in the table):

=====================  ========================================================================
``success``            1 when the episode met the scenario's success criterion (``env.success``
                       after the final step), else 0: the table's mean is the success rate
``cost``               safety cost summed over steps and robots (robot-steps in violation,
                       ``env.costs``; never part of the return); ``cost_<component>`` per
                       component (e.g. ``cost_proximity``, ``cost_contact``)
``return``             sum over steps of the per-agent reward, averaged over agents
``radius_final``       max_i ||x_i - x̄|| at the end; ``radius_mean`` its mean over the episode
``e_norm_final``       ||e|| = sqrt(Σ ||x_i - x̄||²) at the end (the quantity Thm 3.3.2 bounds)
``bound_3_3_2``        β Δ_max sqrt(n) / (a λ2(L_G)) on the final graph (Eq. 3.3.22; exponential
                       law, connected final graph; else absent); ``within_bound`` = share of seeds
                       with ``e_norm_final <= bound_3_3_2``
``min_distance``       smallest inter-robot distance over the episode; ``collisions`` pairs closer
                       than ``collision_distance``, summed over steps
``connected_frac``     share of steps with a connected proximity graph; ``lambda2_mean`` mean λ2
``effort``             mean ||v||²/k² over robots and steps
``converge_steps``     steps until ``radius_max`` enters and stays within 5 % of its final value
``min_clearance``, ``contacts``, ``reached_goal`` (share of seeds), ``time_to_goal``
                       (steps, over the seeds that reached it)              (obstacle scenarios)
``cross_track``, ``along_track``                            mean |y1|, |s1| (path following)
``consensus_error``                                         final, when the scenario reports it
=====================  ========================================================================
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

import swarm_marl
from train.common_io import atomic_write_text

__all__ = ["GOAL_SEEKER", "REFERENCE_POLICIES", "PolicySpec", "run_episode", "evaluate", "summarize",
           "markdown_table", "main"]


#: the policies that are references, not laws: ``random`` (uniform actions) and ``zero`` (every
#: action 0: the swarm stands still where it starts)
REFERENCE_POLICIES = ("random", "zero")
#: a reference for scenarios with a goal: every robot drives at full speed straight at the goal
#: (its ``goal_direction`` observation), ignoring obstacles and the other robots; the policy the
#: safety cost must tell from the laws
GOAL_SEEKER = "goal_seeker"


@dataclass(frozen=True)
class PolicySpec:
    """A policy to evaluate: ``random``, ``zero`` (every action 0: the robots stand still and a
    rendezvous robot broadcasts 0), a baseline name, or ``ppo:``/``sac:`` + a model path."""

    spec: str

    @property
    def label(self) -> str:
        if self.spec.startswith("jax:"):  # a train.jax_ppo run: train.jax_policy
            from train.jax_policy import policy_label
            return policy_label(self.spec[4:])
        if ":" in self.spec:
            kind, path = self.spec.split(":", 1)
            return f"{kind}({Path(path).parent.name or Path(path).stem})"
        return self.spec

    def build(self, env, seed: int) -> Callable[[dict], dict]:
        """An ``act(observations) -> actions`` callable for ``env``."""
        if self.spec == "random":
            rng = np.random.default_rng(seed)

            def act(obs):
                return {a: rng.uniform(env.action_space(a).low, env.action_space(a).high
                                       ).astype(np.float32) for a in obs}
            return act
        if self.spec == "zero":
            def still(obs):
                return {a: np.zeros(env.action_space(a).shape, np.float32) for a in obs}
            return still
        if self.spec == GOAL_SEEKER:
            lay = env.observation_layout
            if "goal_direction" not in lay.slices:
                raise ValueError(f"policy {GOAL_SEEKER!r} needs a scenario with a goal (a "
                                 f"'goal_direction' observation); {env.scenario.name!r} has none")
            sl, d = lay.slices["goal_direction"], env.params.dim
            size = env.action_space(env.possible_agents[0]).shape[0]

            def seek(obs):
                return {a: np.concatenate([o[sl], np.zeros(size - d, np.float32)])
                        for a, o in obs.items()}
            return seek
        if self.spec.startswith("jax:"):
            from train.jax_policy import load
            return load(self.spec[4:]).build(env, seed)
        if ":" in self.spec:
            return _model_policy(self.spec, env)
        import baselines

        return baselines.make(self.spec, env).act


_MODELS: dict[str, Any] = {}


def _model_policy(spec: str, env) -> Callable[[dict], dict]:
    kind, path = spec.split(":", 1)
    if kind not in ("ppo", "sac"):
        raise ValueError(f"model policies are 'ppo:PATH', 'sac:PATH' or 'jax:PATH', got {spec!r}")
    if spec not in _MODELS:
        import stable_baselines3 as sb3

        cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[kind]
        _MODELS[spec] = cls.load(path, device="cpu")
    model = _MODELS[spec]
    want = model.observation_space.shape
    have = env.observation_space(env.possible_agents[0]).shape
    if want != have:
        raise ValueError(f"{spec}: the model expects observations of shape {want}, the env gives "
                         f"{have}; match the layout with --env-kwargs (e.g. the same max_neighbors "
                         "as in training)")

    def act(obs):
        agents = list(obs)
        batch = np.stack([obs[a] for a in agents])
        actions, _ = model.predict(batch, deterministic=True)
        return {a: actions[i] for i, a in enumerate(agents)}
    return act


def run_episode(scenario: str, policy: PolicySpec, seed: int, env_kwargs: dict) -> dict[str, float]:
    """One seeded episode; returns its metrics (see the module docstring).

    ``policy`` is a :class:`PolicySpec` or any object with a ``label`` and a
    ``build(env, seed) -> act(observations) -> actions`` method (e.g. a trained BenchMARL policy
    from :mod:`train.benchmark`); it is built after ``env.reset(seed=seed)``, so every policy
    starts from the same seeded state.
    """
    # evaluation asks for λ2 every step (training routes never pay for it)
    env = swarm_marl.parallel_env(scenario, **{"compute_lambda2": True, **env_kwargs})
    obs, _ = env.reset(seed=seed)
    act = policy.build(env, seed)
    n = env.params.n_agents
    ret = np.zeros(n)
    rows: list[dict] = []
    effort = []
    cost: dict[str, float] = {}
    while env.agents:
        obs, rewards, _, _, _ = env.step(act({a: obs[a] for a in env.agents}))
        for a, r in rewards.items():
            ret[env._index[a]] += r
        for k, v in env.cost_terms.items():
            cost[k] = cost.get(k, 0.0) + float(v.sum())
        rows.append(env.metrics)  # the arrays of the step, not per-agent info copies
        acted = env.engine.last.active[0]
        eff = env.reward_terms.get("effort")
        effort.append(float(np.mean(-eff[acted])) if eff is not None and acted.any() else 0.0)
    out = {"success": float(env.success), "cost": float(sum(cost.values())),
           **{f"cost_{k}": v for k, v in cost.items()}}
    out.update(_episode_metrics(env, rows, effort))
    out["return"] = float(ret.mean())
    env.close()
    return out


def _episode_metrics(env, rows: list[dict], effort: list[float]) -> dict[str, float]:
    from baselines.bounds import deviation_norm, graph_quantities, local_bound_linear

    col = {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0]}
    p = env.params
    out: dict[str, float] = {
        "radius_final": col["radius_max"][-1], "radius_mean": col["radius_max"].mean(),
        "collisions": col["collisions"].sum(),
        "connected_frac": float((col["components"] == 1).mean()), "effort": float(np.mean(effort)),
    }
    pairs = col["min_distance"][col["min_distance"] >= 0]  # -1: fewer than two robots left
    if len(pairs):
        out["min_distance"] = float(pairs.min())
    if "lambda2" in col:
        out["lambda2_mean"] = col["lambda2"].mean()
    final = col["radius_max"][-1]
    inside = col["radius_max"] <= 1.05 * final + 1e-12
    outside = np.flatnonzero(~inside)
    out["converge_steps"] = float(outside[-1] + 1 if len(outside) else 0)
    st = env.swarm_state
    pos = st.pos[:, st.alive[0]]
    out["e_norm_final"] = float(deviation_norm(pos)[0])
    inter = p.interaction
    if inter.family == "exponential":
        g = graph_quantities(pos, radius=p.visibility_radius)
        if bool(g.connected[0]) and pos.shape[1] > 1:
            bound = float(local_bound_linear(inter.beta, inter.a, g.delta_max[0], pos.shape[1],
                                             g.lambda2[0]))
            out["bound_3_3_2"] = bound
            out["within_bound"] = float(out["e_norm_final"] <= bound)
    for key, name, how in (("min_clearance", "min_clearance", np.min), ("contacts", "contacts", np.sum),
                           ("cross_track_error", "cross_track", lambda v: np.mean(np.abs(v))),
                           ("along_track_error", "along_track", lambda v: np.mean(np.abs(v)))):
        if key in col:
            out[name] = float(how(col[key]))
    if "time_to_goal" in col:  # -1 until the barycenter enters the goal region
        t_goal = col["time_to_goal"][-1]
        out["reached_goal"] = float(t_goal >= 0)
        if t_goal >= 0:
            out["time_to_goal"] = t_goal
    if "consensus_error" in col:
        out["consensus_error"] = col["consensus_error"][-1]
    return {k: float(v) for k, v in out.items()}


def evaluate(scenario: str, policies: list, seeds: list[int], env_kwargs: dict,
             progress: bool = True) -> list[dict]:
    """All (policy, seed) episodes; each row has ``policy``, ``seed`` and the metrics.

    ``policies`` holds spec strings (see :class:`PolicySpec`) or policy objects with a ``label``
    and a ``build`` method (see :func:`run_episode`)."""
    rows = []
    jobs = [(p if hasattr(p, "build") else PolicySpec(p), s) for p in policies for s in seeds]
    it = jobs
    if progress:
        try:
            from tqdm import tqdm

            it = tqdm(jobs, desc=f"evaluate {scenario}", file=sys.stderr)
        except ImportError:
            pass
    for pol, seed in it:
        rows.append({"policy": pol.label, "seed": seed, **run_episode(scenario, pol, seed, env_kwargs)})
    return rows


def summarize(rows: list[dict], group: tuple[str, ...] = ("policy",)) -> list[dict]:
    """Mean and 95 % confidence half-width (Student t) of each metric per group."""
    from scipy import stats

    keys: list[tuple] = []
    for r in rows:
        k = tuple(r[g] for g in group)
        if k not in keys:
            keys.append(k)
    out = []
    for k in keys:
        sub = [r for r in rows if tuple(r[g] for g in group) == k]
        metrics: list[str] = []
        for r in sub:
            metrics += [m for m in r if m not in group and m != "seed" and m not in metrics]
        rec: dict[str, Any] = dict(zip(group, k))
        rec["episodes"] = len(sub)
        for m in metrics:
            v = np.array([r[m] for r in sub if m in r], float)
            rec[m + "_n"] = len(v)
            mean = float(v.mean())
            half = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))) \
                if len(v) > 1 else 0.0
            rec[m] = mean
            rec[m + "_ci95"] = half
        out.append(rec)
    return out


def markdown_table(summary: list[dict], group: tuple[str, ...] = ("policy",),
                   metrics: list[str] | None = None) -> str:
    """A Markdown table ``mean ± ci95`` with one row per group."""
    if metrics is None:
        metrics = []
        for rec in summary:
            metrics += [m for m in rec if m not in group and m != "episodes"
                        and not m.endswith(("_ci95", "_n")) and m not in metrics]
    head = "| " + " | ".join(list(group) + ["episodes"] + metrics) + " |"
    sep = "|" + "---|" * (len(group) + 1) + "---:|" * len(metrics)
    lines = [head, sep]
    for rec in summary:
        cells = [str(rec[g]) for g in group] + [str(rec["episodes"])]
        for m in metrics:
            if m in rec:
                cells.append(f"{_fmt(rec[m])} ± {_fmt(rec[m + '_ci95'])}")
            else:
                cells.append("–")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fmt(v: float) -> str:
    if v == 0 or (1e-3 <= abs(v) < 1e4):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.1f}"
    return f"{v:.2e}"


def _parse_seeds(text: str) -> list[int]:
    if "-" in text and "," not in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    if "," in text:
        return [int(s) for s in text.split(",")]
    return list(range(int(text)))


def _parse_sweep(items: list[str]) -> list[tuple[str, list[Any]]]:
    out = []
    for item in items:
        key, _, vals = item.partition("=")
        if not vals:
            raise ValueError(f"--sweep needs KEY=v1,v2,... got {item!r}")
        out.append((key, [json.loads(v) for v in vals.split(",")]))
    return out


def _apply(env_kwargs: dict, key: str, value: Any) -> dict:
    kw = json.loads(json.dumps(env_kwargs))
    if key.startswith("faults."):
        kw.setdefault("faults", {})[key.split(".", 1)[1]] = value
    else:
        kw[key] = value
    return kw


def _csv(rows: list[dict]) -> str:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="aggregation")
    ap.add_argument("--policies", default="random,local_aggregation",
                    help="comma list: random, zero (stand still), goal_seeker (straight at the goal), "
                         "baseline names, ppo:PATH, sac:PATH (Stable-Baselines3 zips), "
                         "jax:PATH (a train.jax_ppo run folder)")
    ap.add_argument("--seeds", default="5", help="N (0..N-1), A-B, or a comma list")
    ap.add_argument("--n-agents", type=int, default=10)
    ap.add_argument("--max-cycles", type=int, default=None, help="episode length (scenario default)")
    ap.add_argument("--env-kwargs", default="{}", help="JSON dict of scenario parameters")
    ap.add_argument("--sweep", action="append", default=[],
                    help="KEY=v1,v2 (KEY a scenario parameter or faults.<field>); repeatable")
    ap.add_argument("--out", default=None, help="folder for table.md/csv/json")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    kw = json.loads(args.env_kwargs)
    kw["n_agents"] = args.n_agents
    if args.max_cycles is not None:
        kw["max_cycles"] = args.max_cycles
    policies = [p for p in args.policies.split(",") if p]
    seeds = _parse_seeds(args.seeds)
    rows: list[dict] = []
    group: tuple[str, ...] = ("policy",)
    sweeps = _parse_sweep(args.sweep)
    if sweeps:
        group = ("sweep", "value", "policy")
        for key, values in sweeps:
            for v in values:
                for r in evaluate(args.scenario, policies, seeds, _apply(kw, key, v),
                                  not args.no_progress):
                    rows.append({"sweep": key, "value": v, **r})
    else:
        rows = evaluate(args.scenario, policies, seeds, kw, not args.no_progress)
    summary = summarize(rows, group)
    table = markdown_table(summary, group)
    print(table)
    if args.out:
        out = Path(args.out)
        atomic_write_text(out / "table.md", f"# {args.scenario}: {', '.join(policies)} over seeds "
                          f"{seeds}\n\nenv: `{json.dumps(kw)}`\n\n{table}\n")
        atomic_write_text(out / "episodes.csv", _csv(rows))
        atomic_write_text(out / "summary.json", json.dumps(
            {"scenario": args.scenario, "env_kwargs": kw, "seeds": seeds, "summary": summary,
             "episodes": rows}, indent=1))
    return {"rows": rows, "summary": summary, "table": table}


if __name__ == "__main__":
    main()
