"""Does the scoring agree with the laws? Success, cost and return of the references per scenario.

For every scenario, on the same seeded episodes, the scenario's reference law
(``Scenario.REFERENCE_LAW``: aggregation ``local_aggregation``, obstacles
``saturated_aggregation``, path_following ``swarm_path_following``, rendezvous
``consensus_rendezvous``), ``random``, ``zero`` and, where there is a goal, ``goal_seeker`` (full
speed straight at the goal, blind to obstacles), in two configurations:

* ``defaults``: the scenario's defaults (n = 10);
* ``card``: the benchmark card's environment (:func:`train.benchmark.config._train_kwargs` with
  the card's default arguments).

    python -m train.scoring                      # 20 episodes per row (the README's table)
    python -m train.scoring --episodes 5 --scenarios obstacles --configs defaults

The table gives, per row, the success rate (share of episodes with ``env.success``, Wilson 95 %
interval), the mean episode cost (robot-steps in violation, ± 95 % CI) and the share of
episodes with any cost, the obstacle-contact part of the cost and the share of episodes with a
contact, and the mean return (± 95 % CI). What the scoring must show (docs/theory.md §7.7): the law succeeds
in at least 90 % of episodes with zero obstacle contact, ``random`` and ``zero`` in at most
10 %, and the goal seeker pays cost in most episodes and succeeds less often than the law.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

import swarm_marl
from train.common_io import atomic_write_text
from train.evaluate import GOAL_SEEKER, REFERENCE_POLICIES, evaluate, summarize

__all__ = ["CONFIGS", "config_kwargs", "policies_for", "score", "wilson", "table", "main"]

CONFIGS = ("defaults", "card")


def config_kwargs(scenario: str, config: str) -> dict:
    """The scenario parameters of ``config`` (``"defaults"`` or ``"card"``)."""
    if config == "defaults":
        return {}
    if config == "card":
        from train.benchmark.config import Args, _resolve, _train_kwargs

        return _train_kwargs(_resolve(Args()), scenario)
    raise ValueError(f"config must be one of {CONFIGS}, got {config!r}")


def policies_for(scenario: str) -> list[str]:
    """The reference law, ``random``, ``zero`` and (with a goal) ``goal_seeker``."""
    sc = swarm_marl.make_scenario(scenario)
    out = [sc.REFERENCE_LAW, *REFERENCE_POLICIES]
    if "goal_direction" in sc.layout.slices:
        out.append(GOAL_SEEKER)
    return out


def wilson(successes: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def score(scenario: str, config: str, episodes: int, progress: bool = False) -> list[dict]:
    """One summary row per policy (see :func:`train.evaluate.summarize`), with the success
    interval (``success_lo``, ``success_hi``) and the share of episodes with any cost."""
    kw = config_kwargs(scenario, config)
    rows = evaluate(scenario, policies_for(scenario), list(range(episodes)), kw, progress)
    out = []
    for rec in summarize(rows):
        sub = [r for r in rows if r["policy"] == rec["policy"]]
        lo, hi = wilson(sum(r["success"] for r in sub), len(sub))
        rec.update(scenario=scenario, config=config, success_lo=lo, success_hi=hi,
                   cost_episodes=float(np.mean([r["cost"] > 0 for r in sub])))
        if "cost_contact" in sub[0]:
            rec["contact_episodes"] = float(np.mean([r["cost_contact"] > 0 for r in sub]))
        out.append(rec)
    return out


def _pm(rec: dict, key: str) -> str:
    if key not in rec:
        return "–"
    v, h = rec[key], rec[key + "_ci95"]
    return f"{v:.3g} ± {h:.2g}" if abs(v) < 1e4 else f"{v:.3e} ± {h:.1e}"


def table(records: list[dict]) -> str:
    """The Markdown table of :func:`score` rows."""
    lines = ["| scenario | config | policy | episodes | success | cost | with cost "
             "| contact cost | with contact | return |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in records:
        contact = f"{r['contact_episodes']:.2f}" if "contact_episodes" in r else "–"
        lines.append(
            f"| {r['scenario']} | {r['config']} | {r['policy']} | {r['episodes']} | "
            f"{r['success']:.2f} [{r['success_lo']:.2f}, {r['success_hi']:.2f}] | "
            f"{_pm(r, 'cost')} | {r['cost_episodes']:.2f} | {_pm(r, 'cost_contact')} | "
            f"{contact} | {_pm(r, 'return')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(swarm_marl.scenario_names()))
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--episodes", type=int, default=20, help="seeded episodes per row (>= 1)")
    ap.add_argument("--out", default=None, help="folder for table.md and scoring.json")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    records = []
    for scenario in [s for s in args.scenarios.split(",") if s]:
        for config in [c for c in args.configs.split(",") if c]:
            records += score(scenario, config, args.episodes, not args.no_progress)
            print(table(records[-len(policies_for(scenario)):]), file=sys.stderr)
    text = table(records)
    print(text)
    if args.out:
        out = Path(args.out)
        cmd = "python -m train.scoring " + " ".join(argv if argv is not None else sys.argv[1:])
        atomic_write_text(out / "table.md", f"Command: `{cmd.strip()}`\n\n{text}\n")
        atomic_write_text(out / "scoring.json", json.dumps(records, indent=1))
    return records


if __name__ == "__main__":
    main()
