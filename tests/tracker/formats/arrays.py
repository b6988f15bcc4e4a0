"""What the format tests share: NaN-aware comparison at a file's resolution, hypothesis settings."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

finite_or_nan = st.one_of(st.just(np.nan), st.floats(-1e4, 1e4, allow_nan=False))
"""A float cell: NaN (an empty cell) or a number a CSV holds to its decimals."""


def assert_close(a, b, tol: float) -> None:
    """``a`` and ``b`` have one shape, NaN in the same places and differ by at most ``tol`` elsewhere."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.all(np.abs(np.nan_to_num(a) - np.nan_to_num(b)) <= tol)
