"""Shared fixtures of the test-suite (kept small on purpose).

The Agg backend is selected before anything imports matplotlib, so the rendering tests (and
PettingZoo's ``render_test`` in ``human`` mode) never need a display.
"""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator per test (tests never touch the global RNG)."""
    return np.random.default_rng(12345)
