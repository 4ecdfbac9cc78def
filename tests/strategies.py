"""Hypothesis strategies shared by the test modules (``from tests.strategies import ...``)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

__all__ = ["digraphs", "sc_digraphs"]


@st.composite
def digraphs(draw, max_n: int = 8):
    """Random weighted digraphs of any connectivity, a_ij in [0.1, 1] (docs/theory.md §8 S6 weights).

    ``A[i, j] > 0`` iff robot i hears robot j; zero diagonal; ``1 <= n <= max_n``.
    """
    n = draw(st.integers(1, max_n))
    support = draw(arrays(np.bool_, (n, n)))
    weights = draw(arrays(np.float64, (n, n), elements=st.floats(0.1, 1.0)))
    A = np.where(support, weights, 0.0)
    np.fill_diagonal(A, 0.0)
    return A


@st.composite
def sc_digraphs(draw, max_n: int = 8):
    """Directed ring plus hypothesis-chosen chords: always strongly connected."""
    A = draw(digraphs(max_n))
    n = A.shape[0]
    idx = np.arange(n)
    if n > 1:
        A[idx, (idx - 1) % n] = draw(arrays(np.float64, (n,), elements=st.floats(0.1, 1.0)))
    return A
