"""The Kalman track's pieces: the innovation inverse and the cached transition."""

import numpy as np
import pytest

from tracker.tracking import TrackingParams
from tracker.tracking.kalman import _inverse, _transition


def test_innovation_inverse_matches_numpy_and_rejects_a_singular_matrix():
    S = np.array([[2.0, 0.3], [0.3, 0.5]])
    np.testing.assert_allclose(_inverse(S), np.linalg.inv(S), rtol=1e-15)
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        _inverse(np.array([[1.0, 2.0], [2.0, 4.0]]))


def test_transition_is_constant_acceleration_and_one_pair_serves_steps_a_few_bits_apart():
    cache = {}
    F, Q = _transition(0.01, TrackingParams(), cache)
    block = np.array([[1.0, 0.01, 0.5e-4], [0.0, 1.0, 0.01], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(F, np.kron(np.eye(2), block), rtol=1e-12)
    assert Q.shape == (6, 6) and np.allclose(Q, Q.T) and Q[0, 3] == 0.0  # the axes are independent
    again = _transition(0.01 + 1e-15, TrackingParams(), cache)
    assert again[0] is F and len(cache) == 1
    F_velocity, _ = _transition(0.02, TrackingParams(model="velocity"), {})
    np.testing.assert_allclose(F_velocity, np.kron(np.eye(2), [[1.0, 0.02], [0.0, 1.0]]))
