"""Evaluation on the seeded episodes of the analytic laws: every policy of the card (learned,
law or reference) at every n of the card (:func:`_evaluate_all`, with :func:`scale_reason` saying
where a learned policy cannot act), the digests of the starts it was shown (:class:`_Recorded`),
one episode's trajectory (:func:`_rollout`), the laws' cached evaluation per scenario
(:func:`_analytic`), and the no-communication ablation (:class:`NoComm`,
:func:`_evaluate_nocomm`; its rows :func:`nocomm_results`, its verdict :func:`comm_effect`)."""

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
    NOCOMM,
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


# ---------------------------------------------------------------------------------------------
# the no-communication ablation
# ---------------------------------------------------------------------------------------------
#: the analytic law a learned cell's messages are measured against on rendezvous
COMM_LAW = "consensus_rendezvous"


class NoComm:
    """A policy whose robots send only zeros: the ``message`` block of every action it takes is
    set to 0 before the env broadcasts it (row label ``<label>+nocomm``).

    Why the sent messages and not the received ones: zeroing at the source removes the channel
    inside the env, so every receiver's ``messages`` observation slots hold zeros whatever route
    a policy reads its observation by (the PettingZoo dict, the GNN's graph, SB3's vec env), and
    the episode's trajectory and metrics are the env's own. For the policy the two are the same
    here: a robot does not observe its own outbox, and what stays of the channel,
    ``message_mask`` and ``message_weights``, describes the incoming links (which robot is
    heard, with which a_ij, A5.5), not what was said; with the fixed topology and no packet
    loss it is the same in every round after the first. The motion block (and the measurement
    estimate, where the target is a measurement) is left as the policy chose it.
    """

    def __init__(self, inner) -> None:
        self.inner, self.label = inner, inner.label + NOCOMM

    def build(self, env, seed):
        sl = message_slice(env)
        if sl is None:
            raise ValueError(f"{env.scenario.name!r} has no message channel to zero")
        act = self.inner.build(env, seed)

        def silent(obs):
            out = {}
            for a, action in act(obs).items():
                action = np.array(action, np.float32, copy=True)
                action[sl] = 0.0
                out[a] = action
            return out

        return silent


def message_slice(env) -> slice | None:
    """The ``message`` block of an action of the PettingZoo ``env`` (None: no such block)."""
    slices = getattr(env.scenario, "action_slices", None)
    return slices().get("message") if slices is not None else None


def _evaluate_nocomm(scenario: str, policy, base: dict, args: Args) -> dict:
    """:func:`_evaluate_all`'s record of ``NoComm(policy)`` at the training n only (the same
    seeded episodes; a learned rendezvous policy acts at no other n), labelled
    ``<label>+nocomm``."""
    n = base["n_agents"]
    rec = _Recorded(NoComm(policy))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = evaluate(env_name(args, scenario), [rec], _eval_seeds(args, n),
                        _eval_kwargs(base, n), progress=False)
    return {"label": rec.label, "episodes": {str(n): rows},
            "starts": {str(n): {str(s): d for s, d in rec.starts.items()}},
            "start_positions": {str(n): {str(s): d for s, d in rec.positions.items()}},
            "env_kwargs": {str(n): _eval_kwargs(base, n)}}


def nocomm_results(results: list[dict]) -> list[dict]:
    """The ablation's rows, one per learned run that has one (``result["nocomm"]``), shaped
    like a run's result for the card's tables: the run's scenario, algorithm and seed, model
    ``<model>+nocomm`` (so the label is ``<algorithm>/<model>+nocomm``), its episodes and
    starts at the training n, no training (``train_s`` 0, no curve) and the other n listed as
    not applicable."""
    rows = []
    for r in results:
        ab = r.get("nocomm")
        if not ab or "failed" in r:
            continue
        n0 = next(iter(ab["episodes"]))
        na = {n: why for n, why in r.get("not_applicable", {}).items() if n != n0}
        na.update({n: "the ablation is evaluated at the training n only"
                   for n in r.get("episodes", {}) if n != n0})
        rows.append({"scenario": r["scenario"], "algorithm": r["algorithm"],
                     "model": r["model"] + NOCOMM, "seed": r["seed"], "label": ab["label"],
                     "ablation_of": r["label"], "frames": r.get("frames", 0), "train_s": 0.0,
                     "eval_s": r.get("nocomm_eval_s", 0.0), "episodes": ab["episodes"],
                     "starts": ab["starts"], "start_positions": ab["start_positions"],
                     "env_kwargs": ab["env_kwargs"], "not_applicable": na, "eval_failed": {}})
    return rows


def _interval(values: np.ndarray) -> tuple[float, float | None, float | None]:
    """Mean and Student-t 95 % interval of ``values`` (None bounds with one value: card.json
    stays strict JSON)."""
    from scipy import stats

    mean = float(values.mean())
    if len(values) < 2:
        return mean, None, None
    half = float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))
    return mean, mean - half, mean + half


def _welch(a: np.ndarray, b: np.ndarray) -> tuple[float, float | None, float | None]:
    """``mean(a) - mean(b)`` and its Welch 95 % interval (None bounds without two of each)."""
    from scipy import stats

    diff = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return diff, None, None
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = float(np.sqrt(va + vb))
    if se == 0.0:
        return diff, diff, diff
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = float(stats.t.ppf(0.975, df) * se)
    return diff, diff - half, diff + half


def comm_effect(results: list[dict], analytic: dict, n: int, scenario: str = "rendezvous",
                metric: str = "return", law: str = COMM_LAW) -> dict[str, dict]:
    """Whether the learned messages beat no messages, and how far each cell is from ``law``.

    Per learned cell with ablation episodes on ``scenario`` at ``n``: ``gain``, the mean over
    training seeds of (the seed's mean ``metric`` with messages − without), with a paired
    Student-t 95 % interval over seeds (the same weights and episodes, so the seed is the
    pair); ``verdict``, ``"messages help"`` when that interval lies above 0, ``"messages
    hurt"`` below 0, else ``"no difference resolved"``; ``gap`` and ``gap_nocomm``, ``law``'s
    mean over its episodes minus the cell's mean over seeds (with and without messages), with a
    Welch 95 % interval (seeds against episodes). Each entry also holds ``comm`` and
    ``nocomm`` (mean, low, high over seeds) and ``seeds``. Interval bounds are None with one seed.

    Args:
        results: the runs' results (their ``nocomm`` entries), e.g. main's list.
        analytic: the laws' results per scenario (main's ``analytic``).
        n: the training n.
    """
    key = str(n)
    law_eps = analytic.get(scenario, {}).get("policies", {}).get(law, {}).get(
        "episodes", {}).get(key)
    law_vals = np.array([r[metric] for r in law_eps or [] if metric in r], float)
    cells: dict[str, list[tuple[int, float, float]]] = {}
    for r in results:
        ab = r.get("nocomm")
        if r.get("scenario") != scenario or not ab or "failed" in r or key not in ab["episodes"]:
            continue
        comm = [e[metric] for e in r["episodes"][key] if metric in e]
        silent = [e[metric] for e in ab["episodes"][key] if metric in e]
        if comm and silent:
            cells.setdefault(r["label"], []).append((r["seed"], float(np.mean(comm)),
                                                     float(np.mean(silent))))
    out: dict[str, dict] = {}
    for label, per_seed in cells.items():
        per_seed.sort()
        comm = np.array([c for _, c, _ in per_seed])
        silent = np.array([s for _, _, s in per_seed])
        gain = _interval(comm - silent)
        verdict = ("no difference resolved" if gain[1] is None else "messages help"
                   if gain[1] > 0 else "messages hurt" if gain[2] < 0
                   else "no difference resolved")
        entry = {"seeds": [s for s, _, _ in per_seed], "metric": metric,
                 "comm": dict(zip(("mean", "low", "high"), _interval(comm))),
                 "nocomm": dict(zip(("mean", "low", "high"), _interval(silent))),
                 "gain": dict(zip(("mean", "low", "high"), gain)), "verdict": verdict,
                 "law": law}
        if len(law_vals):
            entry["law_mean"] = float(law_vals.mean())
            entry["gap"] = dict(zip(("mean", "low", "high"), _welch(law_vals, comm)))
            entry["gap_nocomm"] = dict(zip(("mean", "low", "high"), _welch(law_vals, silent)))
        out[label] = entry
    return out


def comm_effect_lines(effect: dict[str, dict]) -> list[str]:
    """Markdown bullet lines of :func:`comm_effect`, one per cell, e.g. ``* mappo/mlp: messages
    help: +3.1 [0.4, 5.8] return over no messages (3 seeds, paired); 12.0 [8.1, 15.9] below
    consensus_rendezvous with messages, 15.1 [...] without.``"""
    def iv(d: dict) -> str:
        if d["low"] is None:
            return f"{d['mean']:+.3g} (no interval)"
        return f"{d['mean']:+.3g} [{d['low']:+.3g}, {d['high']:+.3g}]"

    lines = []
    for label, e in effect.items():
        k = len(e["seeds"])
        line = (f"* {label}: {e['verdict']}: {iv(e['gain'])} {e['metric']} with messages over "
                f"without ({k} seed{'s' if k != 1 else ''}, paired)")
        if "gap" in e:
            line += (f"; {e['law']} ({e['law_mean']:.3g}) minus the cell: {iv(e['gap'])} with "
                     f"messages, {iv(e['gap_nocomm'])} without")
        lines.append(line + ".")
    return lines
