"""Smoke test of train.reproduce_consensus (thesis §6.7 figures and table)."""

from __future__ import annotations

import pytest

from train import reproduce_consensus

FIGURES = [
    "fig_6_18_left_eigenvector_n6.png",
    "fig_6_19_consensus_n6.png",
    "fig_6_20_consensus_n20.png",
    "fig_6_21_left_eigenvector_n20.png",
    "fig_6_22_strong_connectivity.png",
]


def test_reproduce_consensus_quick(tmp_path, capsys):
    out = tmp_path / "consensus"
    rows = reproduce_consensus.main(["--out", str(out), "--quick", "--rounds", "400"])
    for name in FIGURES:
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 1000, name
    table = (out / "consensus_table.md").read_text()
    assert "| 20 | corrected |" in table
    assert "| 6 | corrected |" in capsys.readouterr().out
    assert {r["n"] for r in rows} == {6, 20}
    by_method = {(r["n"], r["method"]): r for r in rows}
    for n in (6, 20):
        corrected = by_method[(n, "corrected")]
        assert corrected["final_error_mean"] < 1e-9
        assert corrected["rounds_to_tol"] is not None
        plain = by_method[(n, "plain")]
        assert plain["final_error_gamma"] < 1e-9  # plain consensus reaches gamma^T x0
        assert plain["final_error_mean"] > 1e-6  # ... which is not the average


def test_rounds_to_tolerance():
    import numpy as np

    err = np.array([1.0, 1e-7, 1e-5, 1e-8, 1e-9])
    assert reproduce_consensus.rounds_to_tolerance(err, 1e-6) == 3
    assert reproduce_consensus.rounds_to_tolerance(err[:3], 1e-6) is None
    assert reproduce_consensus.rounds_to_tolerance(err[3:], 1e-6) == 0


def test_bad_arguments_rejected():
    with pytest.raises(SystemExit):
        reproduce_consensus.main(["--rounds", "0"])
