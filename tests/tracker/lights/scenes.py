"""Shared scenes of the timing-light tests: a panel in perspective among bright spots, lamp levels of the model."""

import numpy as np

from tracker.lights import decode_level_stack
from tracker.lights.layout import board_to_image, lamp_centres_board, lamp_fractions
from tracker.render.panel import lamp_levels, panel_frames

SHAPE = (256, 320)
# The board in perspective: a trapezoid, tilted a little.
CORNERS = np.array([[120.0, 30.0], [185.0, 42.0], [182.0, 228.0], [117.0, 215.0]])
SPOTS = [(40, 40), (60, 200), (250, 100), (270, 220), (205, 130), (100, 120)]


def true_centres(corners):
    homography = board_to_image(corners)
    board = lamp_centres_board()
    h = board @ homography[:, :2].T + homography[:, 2]
    return h[..., :2] / h[..., 2:]


def render(t_mid, exposure, *, corners=CORNERS, noise=2.0, seed=0, shape=SHAPE):
    t_mid = np.atleast_1d(t_mid)
    return list(
        panel_frames(
            shape, corners, t_mid - exposure / 2, t_mid + exposure / 2, noise=noise, spots=SPOTS, seed=seed
        )
    )


def circular_error_ms(time, truth):
    return (np.mod(np.asarray(time) - np.asarray(truth) + 5.0, 10.0) - 5.0) * 1000.0


def noise_free_levels(t_mid, exposure):
    fractions = lamp_fractions(t_mid - exposure / 2, t_mid + exposure / 2)
    return np.minimum(lamp_levels(fractions), 255.0)


def camera_times(start, rate, n_slots, *, drop=(), duplicate=()):
    """Mid-exposure times of the frames a camera delivers: slots, minus drops, plus repeats."""
    mids = []
    for k in range(n_slots):
        if k in drop:
            continue
        mids.append(start + k / rate)
        if k in duplicate:
            mids.append(start + k / rate)
    return np.array(mids)


def synthetic_readings(mids, exposure, *, noise=0.0, seed=0):
    """Readings decoded from lamp levels of the model (no image), clipped like 8-bit video."""
    rng = np.random.default_rng(seed)
    fractions = lamp_fractions(mids - exposure / 2, mids + exposure / 2)
    levels = lamp_levels(fractions) + rng.normal(0.0, noise, fractions.shape)
    # a duplicated frame repeats its twin's image, noise and all
    twin = np.r_[False, np.diff(mids) == 0]
    for index in np.nonzero(twin)[0]:
        levels[index] = levels[index - 1]
    return decode_level_stack(np.clip(levels, 0.0, 255.0))


def assert_times(time, mids, atol=0.05e-3):
    """Times equal to the truth up to the clock's 10 s ambiguity of the first reading."""
    offset = np.round((time[0] - mids[0]) / 10.0) * 10.0
    np.testing.assert_allclose(time - offset, mids, atol=atol)
