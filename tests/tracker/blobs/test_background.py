"""Half frames, background, noise σ and foreground on frames of known background and noise."""

import numpy as np
import pytest

from tracker.blobs import BlobParams
from tracker.blobs.background import _background, _foreground, _halve, _halve_mask
from tracker.render.spots import draw_spots

SHAPE = (240, 320)


def noisy(level, sigma, rng, shape=SHAPE):
    """A frame of ``level`` (scalar or (H, W)) plus Gaussian noise ``sigma``, rounded to uint8."""
    return np.clip(np.rint(level + rng.normal(0, sigma, shape)), 0, 255).astype(np.uint8)


def test_one_masked_pixel_of_four_masks_the_half_pixel():
    mask = np.zeros((16, 16), bool)
    mask[5, 7] = True
    expected = np.zeros((8, 8), bool)
    expected[2, 3] = True
    np.testing.assert_array_equal(_halve_mask(mask) > 0, expected)


def test_half_pixel_is_the_mean_of_its_four():
    grey = np.arange(6 * 8, dtype=np.uint8).reshape(6, 8) * 4
    out = np.empty((3, 4), np.uint8)
    _halve(grey, out)
    expected = grey.reshape(3, 2, 4, 2).astype(float).mean(axis=(1, 3))
    assert np.abs(out - expected).max() <= 0.5


@pytest.mark.parametrize("sigma", [2.0, 3.0, 8.0])
def test_noise_sigma_of_a_frame_of_known_noise(sigma):
    """σ of Gaussian noise on a flat frame, to 3 % (rounding to grey levels adds 1/12 to the variance)."""
    halves, got = _foreground([noisy(60.0, sigma, np.random.default_rng(int(sigma)))], None, BlobParams())
    assert got[0] == pytest.approx(np.sqrt(sigma**2 + 1 / 12), rel=0.03)
    # The threshold is 4 half-frame σ, rounded up: a 2 × 2 mean has half the noise.
    assert halves.level[0] == pytest.approx(4 * np.sqrt(sigma**2 / 4 + 1 / 12), abs=1.0)


def test_noise_sigma_on_a_gradient():
    """A ramp is background, not noise: σ within 5 % (its own rounding to grey levels adds a little)."""
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    grey = noisy(60 + 40 * xx / SHAPE[1] + 20 * yy / SHAPE[0], 3.0, np.random.default_rng(3))
    assert _foreground([grey], None, BlobParams())[1][0] == pytest.approx(3.0, rel=0.05)


def test_noise_of_each_frame_of_a_batch_is_its_own():
    rng = np.random.default_rng(1)
    frames = [noisy(50.0, s, rng) for s in (1.0, 6.0, 2.0)]
    _, batch = _foreground(frames, None, BlobParams())
    alone = [_foreground([f], None, BlobParams())[1][0] for f in frames]
    np.testing.assert_array_equal(batch, alone)
    assert batch[0] < batch[2] < batch[1]


def test_masked_pixels_do_not_count_as_noise():
    rng = np.random.default_rng(2)
    grey = noisy(60.0, 2.0, rng)
    grey[:, :240] = noisy(60.0, 40.0, rng)[:, :240]  # three quarters of the frame
    mask = np.zeros(SHAPE, bool)
    mask[:, :240] = True
    assert _foreground([grey], mask, BlobParams())[1][0] == pytest.approx(np.sqrt(4 + 1 / 12), rel=0.08)
    assert _foreground([grey], None, BlobParams())[1][0] > 10


def test_a_noise_free_frame_has_the_noise_floor():
    grey = np.full(SHAPE, 70, np.uint8)
    assert _foreground([grey], None, BlobParams(min_noise_sigma=0.7))[1][0] == 0.7


def test_background_follows_a_gradient_and_ignores_a_blob():
    """A linear ramp is followed to a grey level; a 12 px spot on it does not raise it."""
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    ramp = (40 + 60 * xx / SHAPE[1]).astype(np.float32)
    img = ramp.copy()
    draw_spots(img, np.array([[160.0, 120.0]]), 12.0, 150.0)
    half = np.empty((SHAPE[0] // 2, SHAPE[1] // 2), np.uint8)
    _halve(np.clip(np.rint(img), 0, 255).astype(np.uint8), half)
    background = _background(half, BlobParams()).astype(float)
    truth = ramp[::2, ::2] + 60 / SHAPE[1] / 2  # the ramp at the half pixels' centres
    inner = (slice(20, -20), slice(20, -20))  # away from the borders, where the cells are cut
    assert np.abs(background - truth)[inner].max() <= 1.5
    assert background[60, 80] <= truth[60, 80] + 1.5  # under the spot


def test_foreground_is_the_spot_and_not_the_noise():
    rng = np.random.default_rng(3)
    img = np.full(SHAPE, 50.0, np.float32)
    draw_spots(img, np.array([[100.5, 80.5], [250.5, 180.5]]), 8.0, 100.0)
    halves, _ = _foreground([noisy(img, 2.0, rng)], None, BlobParams())
    above = halves.above[0]
    assert above[40, 50] > 40 and above[90, 125] > 40  # the spots' centres, half pixels
    spots = np.zeros_like(above, bool)
    spots[34:47, 44:57] = spots[84:97, 119:132] = True
    assert np.count_nonzero(above[~spots]) <= 2  # 4 half-frame σ: noise is hardly ever foreground
    assert above[~spots].max(initial=0) <= halves.level[0] + 3
