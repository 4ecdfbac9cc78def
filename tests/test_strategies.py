"""The shared hypothesis strategies (tests/strategies.py) draw what they promise."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from scipy.sparse.csgraph import connected_components

from tests.strategies import digraphs, sc_digraphs


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(A=digraphs(max_n=8))
def test_digraphs_are_weighted_adjacencies_without_self_loops(A):
    n = A.shape[0]
    assert A.shape == (n, n) and 1 <= n <= 8 and A.dtype == np.float64
    assert np.all(np.diag(A) == 0.0)
    w = A[A != 0.0]
    assert np.all((w >= 0.1) & (w <= 1.0))


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(A=sc_digraphs(max_n=8))
def test_sc_digraphs_are_strongly_connected(A):
    n_comp, _ = connected_components(A != 0.0, directed=True, connection="strong")
    assert n_comp == 1
    assert np.all(np.diag(A) == 0.0)
    w = A[A != 0.0]
    assert np.all((w >= 0.1) & (w <= 1.0))
