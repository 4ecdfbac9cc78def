"""The committed benchmark cards: `results/card` (v1, the card on the current scenarios, what
`python -m train.benchmark` trains by default) and `results/card_v0` (v0, kept for its history):
their numbers are what their committed runs give, and the README's card table is v1's."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("benchmarl")

from train import benchmark as bm  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CARD = ROOT / "results" / "card"
V0 = ROOT / "results" / "card_v0"
#: the options each committed card was made with, where they are not the card's defaults.
#: v0: the v0 scenarios at 200-step episodes; it predates the JAX cells and the
#: no-communication ablation, its MAPPO/IPPO ran BenchMARL's PPO settings (before the
#: SB3-comparable update budget) and its GNN policies a GATv2 layer
OPTIONS = {
    "card": [],
    "card_v0": ["--scenario-version", "0", "--max-cycles", "200", "--jax-seeds", "0",
                "--no-comm-ablation", "--ppo-minibatch", "400", "--ppo-lambda", "0.9",
                "--ppo-clip-grad", "5", "--ppo-tanh-normal", "--no-ppo-orthogonal-init",
                "--no-ppo-state-independent-std", "--adam-eps", "1e-6", "--gnn-layer", "gatv2"],
}
SECTIONS = ("## Summary", "## Results at n", "## Aggregate score", "## Scale generalization")
BENCHMARL = ("mappo", "ippo", "masac")

pytestmark = pytest.mark.skipif(not (CARD / "card.json").exists(), reason="no committed card")


def _section(md: str, head: str) -> str:
    body = md.split(head, 1)[1]
    later = [h for h in SECTIONS if h != head and h in body]
    return min((body.split(h, 1)[0] for h in later), key=len) if later else body


def _aggregate_table(card: Path) -> str:
    agg = _section((card / "card.md").read_text(), "## Aggregate score")
    return next(b for b in agg.split("\n\n") if b.startswith("| algorithm/model |")).strip()


def test_the_committed_card_has_every_cell_of_the_default_card():
    data = json.loads((CARD / "card.json").read_text())
    assert not data.get("pending_runs") and not data.get("failed_runs")
    per_scenario = len(BENCHMARL) * len(bm.MODELS) * 3 + 3 + 2 * 10  # 3 seeds; JAX 10
    assert len(data["runs"]) == len(bm.SCENARIOS) * per_scenario == 164
    for sc in bm.SCENARIOS:
        rows = {rec["policy"]: rec for rec in data["scenarios"][sc]["summary"]}
        learned = [p for p in rows if "/" in p and not p.endswith("+nocomm")]
        assert sorted(learned) == sorted(
            [f"{al}/{m}" for al in BENCHMARL for m in bm.MODELS]
            + ["sb3_ppo/mlp", "jax_ippo/mlp", "jax_mappo/mlp"]), sc
        for p in learned:
            assert rows[p]["episodes"] == (10 if p.startswith("jax_") else 3), (sc, p)
        nocomm = sorted(p.removesuffix("+nocomm") for p in rows if p.endswith("+nocomm"))
        assert nocomm == (sorted(learned) if sc == "rendezvous" else []), sc


def test_the_v0_card_is_complete():
    data = json.loads((V0 / "card.json").read_text())
    assert not data.get("pending_runs")
    assert len(data["runs"]) == len(bm.SCENARIOS) * (len(BENCHMARL) * len(bm.MODELS) + 1) * 3
    for sc in bm.SCENARIOS:
        for rec in data["scenarios"][sc]["summary"]:
            if "/" in rec["policy"]:  # a learned cell: three training seeds
                assert rec["episodes"] == 3, (sc, rec["policy"])


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_the_card_is_rewritten_identically_from_its_runs(tmp_path, name):
    card = ROOT / "results" / name
    copy = tmp_path / name
    shutil.copytree(card, copy)
    res = bm.main(["--no-train", "--out", str(copy), "--quiet", "--jobs", "1", *OPTIONS[name]])
    assert res["counts"]["pending"] == 0 and res["counts"]["trained"] == 0
    assert res["counts"]["skipped"] == len(json.loads((card / "card.json").read_text())["runs"])
    new, old = (copy / "card.md").read_text(), (card / "card.md").read_text()
    for head in SECTIONS:
        assert _section(new, head) == _section(old, head), head


def test_the_readme_shows_the_committed_card():
    # the README is a front page with the card's headline (aggregate) table; the summary
    # tables live on the site's card page, built from card.md (tests/test_docs.py)
    readme = (ROOT / "README.md").read_text()
    assert _aggregate_table(CARD) in readme
    assert _aggregate_table(V0) not in readme


def test_a_default_card_does_not_reuse_the_v0_runs(tmp_path):
    # the latest scenario versions and their own horizons are other environments: every v0
    # run is pending for them, none is presented as theirs
    copy = tmp_path / "card_v0"
    shutil.copytree(V0, copy)
    res = bm.main(["--no-train", "--out", str(copy), "--quiet", "--jobs", "1",
                   "--scenarios", "aggregation"])
    assert res["counts"]["skipped"] == 0 and res["counts"]["pending"] > 0
    args = bm._resolve(bm.Args(scenarios="aggregation", scenario_version=0, out=str(copy)))
    with pytest.raises(ValueError, match="needs training.*latest versions only"):
        bm._run(bm._jobs(args)[0], args, copy)


def test_the_committed_runs_name_the_folder_they_are_in():
    # a run's recorded output folder is where it is committed, so that its logged command
    # re-trains it in place
    runs = CARD / "runs"
    named = 0
    for result in sorted(runs.glob("*/result.json")):
        out = json.loads(result.read_text()).get("args", {}).get("out")
        if out is not None:
            assert (ROOT / out).resolve() == runs.resolve(), result
            named += 1
        config = result.parent / "config.json"
        if config.exists():
            runs_dir = json.loads(config.read_text()).get("runs_dir")
            if runs_dir is not None:
                assert (ROOT / runs_dir).resolve() == runs.resolve(), config
                named += 1
    assert named >= 80  # the JAX runs (args.out) and SB3's (runs_dir) at least
