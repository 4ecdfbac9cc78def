"""The committed benchmark card (results/card): its numbers are what its committed runs give, and
the README's card tables are its tables."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("benchmarl")

from train import benchmark as bm  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CARD = ROOT / "results" / "card"
#: the options the committed card was made with, where they are no longer the card's defaults
#: (v0 scenarios, 200-step episodes; it predates the JAX cells and the no-communication ablation,
#: its MAPPO/IPPO ran BenchMARL's PPO settings, before the SB3-comparable update budget, and its
#: GNN policies a GATv2 layer)
COMMITTED = ["--scenario-version", "0", "--max-cycles", "200", "--jax-seeds", "0",
             "--no-comm-ablation", "--ppo-minibatch", "400", "--ppo-lambda", "0.9",
             "--ppo-clip-grad", "5", "--ppo-tanh-normal", "--no-ppo-orthogonal-init",
             "--no-ppo-state-independent-std", "--adam-eps", "1e-6", "--gnn-layer", "gatv2"]
SECTIONS = ("## Summary", "## Results at n", "## Aggregate score", "## Scale generalization")

pytestmark = pytest.mark.skipif(not (CARD / "card.json").exists(), reason="no committed card")


def _section(md: str, head: str) -> str:
    body = md.split(head, 1)[1]
    later = [h for h in SECTIONS if h != head and h in body]
    return min((body.split(h, 1)[0] for h in later), key=len) if later else body


def test_the_committed_card_is_complete():
    data = json.loads((CARD / "card.json").read_text())
    assert not data.get("pending_runs")
    runs = data["runs"]
    assert len(runs) == len(bm.SCENARIOS) * (3 * len(bm.MODELS) + 1) * 3
    for sc in bm.SCENARIOS:
        for rec in data["scenarios"][sc]["summary"]:
            if "/" in rec["policy"]:  # a learned cell: three training seeds
                assert rec["episodes"] == 3, (sc, rec["policy"])


def test_the_card_is_rewritten_identically_from_its_runs(tmp_path):
    copy = tmp_path / "card"
    shutil.copytree(CARD, copy)
    # the committed card is the v0 card (trained on the v0 scenarios at 200 steps)
    res = bm.main(["--no-train", "--out", str(copy), "--quiet", "--jobs", "1", *COMMITTED])
    assert res["counts"]["pending"] == 0 and res["counts"]["trained"] == 0
    assert res["counts"]["skipped"] == len(json.loads((CARD / "card.json").read_text())["runs"])
    new, old = (copy / "card.md").read_text(), (CARD / "card.md").read_text()
    for head in SECTIONS:
        assert _section(new, head) == _section(old, head), head


def test_the_readme_shows_the_committed_summary():
    # the README is a front page with the card's headline (aggregate) table; the summary
    # tables live on the site's card page, built from card.md (tests/test_docs.py)
    readme = (ROOT / "README.md").read_text()
    agg = _section((CARD / "card.md").read_text(), "## Aggregate score")
    table = next(b for b in agg.split("\n\n") if b.startswith("| algorithm/model |"))
    assert table.strip() in readme


def test_a_default_card_does_not_reuse_the_v0_runs(tmp_path):
    # the latest scenario versions and their own horizons are other environments: every
    # committed run is pending for them, none is presented as theirs
    copy = tmp_path / "card"
    shutil.copytree(CARD, copy)
    res = bm.main(["--no-train", "--out", str(copy), "--quiet", "--jobs", "1",
                   "--scenarios", "aggregation"])
    assert res["counts"]["skipped"] == 0 and res["counts"]["pending"] > 0
    with pytest.raises(ValueError, match="needs training.*latest versions only"):
        bm._run(bm._jobs(bm._resolve(bm.Args(scenarios="aggregation", scenario_version=0,
                                              out=str(copy))))[0],
                bm._resolve(bm.Args(scenarios="aggregation", scenario_version=0,
                                    out=str(copy))), copy)


NEXT = ROOT / "results" / "card_next"


@pytest.mark.skipif(not (NEXT / "card.json").exists(), reason="no v1 card in progress")
def test_the_card_page_shows_the_v1_card_so_far():
    # the card on the current scenarios, trained into results/card_next until every cell is in:
    # the card page's table of it is its aggregate table as written (no hand-copied numbers)
    page = (ROOT / "docs" / "card.md").read_text()
    agg = _section((NEXT / "card.md").read_text(), "## Aggregate score")
    table = next(b for b in agg.split("\n\n") if b.startswith("| algorithm/model |"))
    assert table.strip() in page
    assert not json.loads((NEXT / "card.json").read_text()).get("failed_runs")
