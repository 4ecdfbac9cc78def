"""Atomic writes end with the mode a plain ``open`` would give, under the user's umask."""

from __future__ import annotations

import os
import stat

import pytest

from train import common_io
from train.common import atomic_save, atomic_write_json
from train.common_io import atomic_write_bytes, atomic_write_text, default_file_mode

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX file modes")


@pytest.fixture
def umask():
    """Set the process umask for one test and restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)
    yield os.umask
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


class Model:
    """Stands in for an SB3 model: ``save`` writes to the file object it is given."""

    def save(self, f):
        f.write(b"zip")


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_get_the_plain_open_mode(tmp_path, umask, mask, expected):
    umask(mask)
    writers = {
        "report.md": lambda p: atomic_write_text(p, "# report\n"),
        "summary.json": lambda p: atomic_write_json({"a": 1}, p),
        "blob.bin": lambda p: atomic_write_bytes(p, b"\0"),
        "model.zip": lambda p: atomic_save(Model(), p),
    }
    for name, write in writers.items():
        write(tmp_path / name)
        write(tmp_path / name)  # replacing an existing file gives the same mode
        assert mode(tmp_path / name) == expected, name
    with open(tmp_path / "plain.txt", "w") as f:
        f.write("x")
    assert mode(tmp_path / "plain.txt") == expected
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_umask_is_read_without_and_with_proc(monkeypatch, umask):
    umask(0o027)
    assert default_file_mode() == 0o640
    real_open = open

    def no_proc(path, *args, **kwargs):
        if str(path).startswith("/proc"):
            raise OSError("no /proc")
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr("builtins.open", no_proc)
    assert common_io._umask() == 0o027
    assert os.umask(0o027) == 0o027  # the fallback put the umask back


def test_demo_outputs_are_readable_by_others(tmp_path, umask):
    pytest.importorskip("matplotlib")
    pytest.importorskip("PIL")
    from train import demo

    umask(0o022)
    demo.main(["--n-agents", "3", "--steps", "6", "--frame-every", "3", "--out", str(tmp_path)])
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["episode.gif", "metrics.json", "trajectories.png"]
    assert all(mode(tmp_path / n) == 0o644 for n in names)
