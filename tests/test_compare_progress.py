"""train.compare shows progress on a terminal, stays quiet otherwise, and the flags override."""

from __future__ import annotations

import io
import sys

import pytest

from train import compare


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class Pipe(io.StringIO):
    def isatty(self) -> bool:
        return False


@pytest.mark.parametrize("stderr, flags, expected", [
    (Terminal, [], True),
    (Pipe, [], False),
    (Terminal, ["--quiet"], False),
    (Pipe, ["--progress"], True),
    (Terminal, ["--progress"], True),
    (Pipe, ["--quiet"], False),
])
def test_progress_mode_follows_the_terminal_and_the_flags(monkeypatch, stderr, flags, expected):
    pytest.importorskip("tqdm")
    pytest.importorskip("rich")
    monkeypatch.setattr(sys, "stderr", stderr())
    assert compare.parse_args(flags).progress is expected


def test_progress_and_quiet_exclude_each_other(monkeypatch):
    monkeypatch.setattr(sys, "stderr", Pipe())
    with pytest.raises(SystemExit):
        compare.parse_args(["--progress", "--quiet"])


def test_terminal_without_the_bar_libraries_stays_quiet(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "rich" else real(name, *a))
    monkeypatch.setattr(sys, "stderr", Terminal())
    assert compare.parse_args([]).progress is False


class Stop(Exception):
    pass


@pytest.mark.parametrize("stderr, expected", [(Terminal, True), (Pipe, False)])
def test_training_gets_the_progress_bar_on_a_terminal(tmp_path, monkeypatch, stderr, expected):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("tqdm")
    pytest.importorskip("rich")
    import train.ppo

    seen = []

    def fake_main(argv):
        seen.append(argv)
        raise Stop  # stop before any training

    monkeypatch.setattr(train.ppo, "main", fake_main)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "stderr", stderr())
    with pytest.raises(Stop):
        compare.main(["--name", "t"])
    assert ("--progress-bar" in seen[0]) is expected
