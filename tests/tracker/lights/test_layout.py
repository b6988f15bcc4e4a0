"""The panel layout: exact lamp fractions of an exposure and the board homography."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.errors import InputError
from tracker.lights.layout import (
    BOARD_HEIGHT,
    BOARD_WIDTH,
    COLUMN_SCALES,
    LAMP_MARGIN,
    LAMP_PITCH,
    board_corners,
    board_to_image,
    lamp_centres_board,
    lamp_fractions,
)


def brute_force_fractions(t0: float, t1: float, n: int = 200_000) -> np.ndarray:
    """Lit fractions by sampling the clock at n midpoints of [t0, t1]."""
    t = t0 + (np.arange(n) + 0.5) / n * (t1 - t0)
    digits = np.mod(np.floor(t[:, None] * COLUMN_SCALES[None, :]), 10).astype(int)  # (n, 4)
    out = np.zeros((10, 4))
    for column in range(4):
        out[:, column] = np.bincount(digits[:, column], minlength=10) / n
    return out


@pytest.mark.parametrize(
    "t0, t1",
    [
        (1.2345, 1.2395),  # plain exposure inside one hundredth
        (0.0994, 0.1036),  # straddles a tenths and a hundredths carry
        (9.9981, 10.0023),  # straddles the seconds carry and the 10 s wrap
        (3.0, 3.0047),  # starts exactly on a carry
        (7.5554, 7.5559),  # shorter than one millisecond
    ],
)
def test_lamp_fractions_match_brute_force_sampling(t0, t1):
    exact = lamp_fractions(t0, t1)
    assert exact.shape == (10, 4)
    np.testing.assert_allclose(exact, brute_force_fractions(t0, t1), atol=2e-5)


def test_lamp_fractions_known_answer_carry():
    # [0.0994, 0.1036] s: 4.2 ms; tenths lamp 0 lit 0.6 ms, lamp 1 lit 3.6 ms.
    f = lamp_fractions(0.0994, 0.1036)
    np.testing.assert_allclose(f[[0, 1], 1], [0.6 / 4.2, 3.6 / 4.2])
    np.testing.assert_allclose(f[[9, 0], 2], [0.6 / 4.2, 3.6 / 4.2])
    # thousandths: 9 (0.6 ms), 0, 1, 2 (1 ms each), 3 (0.6 ms)
    np.testing.assert_allclose(f[[9, 0, 1, 2, 3], 3], np.array([0.6, 1, 1, 1, 0.6]) / 4.2)
    assert f[0, 0] == 1.0


@settings(max_examples=200, deadline=None)
@given(
    st.floats(min_value=0.0, max_value=1000.0, allow_nan=False),
    st.floats(min_value=0.0, max_value=0.02, allow_nan=False),
)
def test_lamp_fractions_columns_sum_to_one(t0, duration):
    f = lamp_fractions(t0, t0 + duration)
    np.testing.assert_allclose(f.sum(axis=0), 1.0, atol=1e-6)
    assert np.all((f >= 0) & (f <= 1))
    # Thousandths: one more partly lit lamp than the whole milliseconds spanned
    # (at most; exactly when the exposure does not end on a millisecond).
    lit = np.count_nonzero(f[:, 3] > 1e-9)
    assert lit <= int(np.floor(duration * 1000)) + 2


def test_lamp_fractions_vectorised_equals_scalar():
    rng = np.random.default_rng(3)
    t0 = rng.uniform(0, 20, 50)
    t1 = t0 + rng.uniform(0, 0.01, 50)
    batched = lamp_fractions(t0, t1)
    assert batched.shape == (50, 10, 4)
    for i in (0, 17, 49):
        np.testing.assert_array_equal(batched[i], lamp_fractions(t0[i], t1[i]))


def test_zero_exposure_is_instantaneous_state():
    f = lamp_fractions(4.567, 4.567)
    expected = np.zeros((10, 4))
    expected[[4, 5, 6, 7], [0, 1, 2, 3]] = 1.0
    np.testing.assert_array_equal(f, expected)


def test_lamp_fractions_rejects_reversed_exposure():
    with pytest.raises(InputError, match="ends"):
        lamp_fractions(1.0, 0.999)


def test_board_to_image_maps_the_corners_and_lamp_centres():
    corners = np.array([[100.0, 40.0], [160.0, 50.0], [158.0, 220.0], [98.0, 210.0]])
    homography = board_to_image(corners)
    board = np.r_[board_corners(), lamp_centres_board().reshape(-1, 2)]
    h = np.c_[board, np.ones(len(board))] @ homography.T
    uv = h[:, :2] / h[:, 2:]
    np.testing.assert_allclose(uv[:4], corners, atol=1e-6)
    # Lamp (0, 0) is one margin in from the top-left corner; lamp (9, 3) from the bottom-right.
    np.testing.assert_allclose(lamp_centres_board()[0, 0], [LAMP_MARGIN, LAMP_MARGIN])
    np.testing.assert_allclose(lamp_centres_board()[9, 3], [BOARD_WIDTH - LAMP_MARGIN, BOARD_HEIGHT - LAMP_MARGIN])
    # On a fronto-parallel board the lamp pitch maps to a constant pixel step.
    square = board_to_image(board_corners() * 0.5 + 10.0)
    h = np.c_[lamp_centres_board().reshape(-1, 2), np.ones(40)] @ square.T
    steps = np.diff((h[:, :2] / h[:, 2:]).reshape(10, 4, 2), axis=1)
    np.testing.assert_allclose(steps[..., 0], 0.5 * LAMP_PITCH)


@pytest.mark.parametrize(
    "corners, match",
    [
        (np.zeros((3, 2)), "finite"),
        (np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [0.0, np.nan]]), "finite"),
        (np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]]), "degenerate"),
    ],
)
def test_board_to_image_rejects_bad_corners(corners, match):
    with pytest.raises(InputError, match=match):
        board_to_image(corners)
