"""Evaluation on the seeded episodes of the analytic laws: every policy of the card (learned,
law or reference) at every n of the card (:func:`_evaluate_all`, with :func:`scale_reason` saying
where a learned policy cannot act), the digests of the starts it was shown (:class:`_Recorded`),
one episode's trajectory (:func:`_rollout`), and the laws' cached evaluation per scenario
(:func:`_analytic`)."""

from __future__ import annotations

import hashlib
import io
import json
import time
import warnings
from pathlib import Path

import numpy as np

import swarm_marl
from train.common import atomic_write_json
from train.common_io import atomic_write
from train.evaluate import PolicySpec, evaluate

from .config import (
    REFERENCES,
    Args,
    _eval_kwargs,
    _eval_seeds,
    _fingerprints,
    _scale_ns,
    _train_kwargs,
    env_name,
    scenario_version,
)

#: :func:`scale_reason`'s answers, per (scenario, training env, n)
_REASONS: dict[tuple, str | None] = {}


def scale_reason(scenario: str, base: dict, n: int) -> str | None:
    """``None`` when a policy trained with the env ``base`` can act at n robots (same
    observation and action layout with the same ``max_neighbors``), else why not."""
    key = (scenario, json.dumps(base, sort_keys=True), n)
    if key in _REASONS:
        return _REASONS[key]
    reason = None
    if base["max_neighbors"] > n - 1:
        reason = (f"{n} robots have fewer than the {base['max_neighbors']} neighbour slots of "
                  "the training layout")
    elif n != base["n_agents"]:
        e0 = swarm_marl.parallel_env(scenario, **base)
        e1 = swarm_marl.parallel_env(scenario, **_eval_kwargs(base, n))
        f0 = {f.name: tuple(f.shape) for f in e0.observation_layout.fields}
        f1 = {f.name: tuple(f.shape) for f in e1.observation_layout.fields}
        changed = [f"{k} {_shape(f0.get(k))} -> {_shape(f1.get(k))}"
                   for k in sorted(set(f0) | set(f1)) if f0.get(k) != f1.get(k)]
        a0 = e0.action_space(e0.possible_agents[0]).shape
        a1 = e1.action_space(e1.possible_agents[0]).shape
        if a0 != a1:
            changed.append(f"action {_shape(a0)} -> {_shape(a1)}")
        if changed:
            reason = (f"observation/action layout depends on n (max_neighbors fixed at "
                      f"{base['max_neighbors']}): " + ", ".join(changed))
        e0.close()
        e1.close()
    _REASONS[key] = reason
    return reason


def _shape(s) -> str:
    return "absent" if s is None else "×".join(str(x) for x in s) or "()"


class _Recorded:
    """Wraps a policy; keeps a digest of the start (positions) and of the first observation it
    is shown on each seed."""

    def __init__(self, inner) -> None:
        self.inner, self.label = inner, inner.label
        self.starts: dict[int, str] = {}
        self.positions: dict[int, str] = {}

    def build(self, env, seed):
        self.positions[seed] = _digest({"pos": env.positions})
        act = self.inner.build(env, seed)

        def first(obs):
            if seed not in self.starts:
                self.starts[seed] = _digest(obs)
            return act(obs)

        return first


def _digest(obs: dict) -> str:
    arr = np.stack([np.asarray(obs[a], np.float32) for a in sorted(obs)])
    return hashlib.sha1(arr.tobytes()).hexdigest()[:16]


def _evaluate_all(scenario: str, policy, base: dict, args: Args, learned: bool) -> dict:
    """Episodes of ``policy`` at every n of the card: ``{"episodes": {n: rows}, "starts":
    {n: {seed: digest}}, "not_applicable": {n: reason}}`` (n as strings, JSON keys)."""
    out: dict[str, dict] = {"episodes": {}, "starts": {}, "start_positions": {},
                            "env_kwargs": {}, "not_applicable": {}, "eval_failed": {}}
    scenario = env_name(args, scenario)
    for n in _scale_ns(args):
        reason = scale_reason(scenario, base, n) if learned else None
        if reason:
            out["not_applicable"][str(n)] = reason
            continue
        kw = _eval_kwargs(base, n)
        rec = _Recorded(policy)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                rows = evaluate(scenario, [rec], _eval_seeds(args, n), kw, progress=False)
            except ValueError as exc:
                if learned and n != base["n_agents"]:  # e.g. NaN actions far from training
                    out["eval_failed"][str(n)] = f"{type(exc).__name__}: {exc}"[:400]
                    continue
                if learned or kw["max_neighbors"] == n - 1:
                    raise
                # a law that needs a slot per robot (gazi_passino) sees every robot: the same
                # seeded start (positions), a longer observation
                kw = {**kw, "max_neighbors": n - 1}
                rec = _Recorded(policy)
                rows = evaluate(scenario, [rec], _eval_seeds(args, n), kw, progress=False)
        out["episodes"][str(n)] = rows
        out["starts"][str(n)] = {str(s): d for s, d in rec.starts.items()}
        out["start_positions"][str(n)] = {str(s): d for s, d in rec.positions.items()}
        out["env_kwargs"][str(n)] = kw
    return out


def _rollout(scenario: str, policy, seed: int, kwargs: dict) -> np.ndarray:
    """Positions ``(T + 1, n, d)`` of one seeded episode."""
    env = swarm_marl.parallel_env(scenario, **kwargs)
    obs, _ = env.reset(seed=seed)
    act = policy.build(env, seed)
    traj = [env.positions]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while env.agents:
            obs, *_ = env.step(act({a: obs[a] for a in env.agents}))
            traj.append(env.positions)
    env.close()
    return np.stack(traj)


def _save_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def _analytic(scenario: str, args: Args, out: Path, work: bool = True) -> tuple[dict | None, str]:
    """:data:`REFERENCES` and every applicable law at every n of the card (cached like a run; with
    ``work=False``, ``(None, "todo")`` where it is not cached)."""
    from train.compare import applicable_baselines

    base = _train_kwargs(args, scenario)
    path = out / "runs" / f"{scenario}__analytic" / "result.json"
    fp = {"task_kwargs": base, "references": list(REFERENCES),
          "scenario_version": scenario_version(args, scenario),
          **_fingerprints(args, {"scenario": scenario, "algorithm": "analytic", "model": "-",
                                 "seed": -1})[1]}
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("fp") == fp:
            return old, "skipped"
    if not work:
        return None, "todo"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        laws = applicable_baselines(env_name(args, scenario), base)
    t0 = time.time()
    policies = {}
    for name in [*REFERENCES, *laws]:
        policies[name] = _evaluate_all(scenario, PolicySpec(name), base, args, learned=False)
    result = {"scenario": scenario, "laws": laws, "policies": policies, "fp": fp,
              "eval_s": time.time() - t0}
    atomic_write_json(result, path)
    return result, "trained"
