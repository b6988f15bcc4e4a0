"""Seeds: the foreground's local maxima, and the shoulders dropped."""

import numpy as np
import pytest

from tracker.blobs import BlobParams
from tracker.blobs.background import _foreground
from tracker.blobs.seeds import _candidates, _seeds
from tracker.render.spots import draw_spots

SHAPE = (240, 320)


def test_seeds_match_a_brute_force_local_maximum_search():
    """Sparse seed search == the definition: no brighter foreground neighbour, first of a plateau wins."""
    rng = np.random.default_rng(8)
    half = rng.integers(0, 6, (24, 30)).astype(np.uint8) * 40  # many plateaus, values at the border
    foreground = (rng.random(half.shape) < 0.6).astype(np.uint8) & (half > 0)
    frame, seeds, value = _seeds(half[None], foreground[None])
    assert not frame.any()
    expected = []
    h, w = half.shape
    for r in range(h):
        for c in range(w):
            if not foreground[r, c]:
                continue
            ok = True
            for k, (dr, dc) in enumerate([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and foreground[rr, cc]:
                    nb = half[rr, cc]
                    ok &= bool(half[r, c] > nb) if k < 4 else bool(half[r, c] >= nb)
            if ok:
                expected.append((r, c))
    np.testing.assert_array_equal(seeds, np.array(expected).reshape(-1, 2))
    np.testing.assert_array_equal(value, half[seeds[:, 0], seeds[:, 1]])


def candidates(img, rng, sigma=2.0):
    """Seeds of one float frame after noise: full-frame ``(u, v)`` (S, 2) px of the half pixels' centres."""
    grey = np.clip(np.rint(img + rng.normal(0, sigma, img.shape)), 0, 255).astype(np.uint8)
    halves, noise = _foreground([grey], None, BlobParams())
    frame, seeds, _ = _candidates(halves.half, halves.above, noise, BlobParams())
    assert not frame.any()
    return 2.0 * seeds[:, ::-1] + 0.5


def test_one_seed_per_spot_a_flat_top_included_and_a_close_pair_stays_two():
    truth = np.array([[60.3, 50.8], [250.0, 60.0], [150.0, 160.0], [162.0, 160.5], [80.0, 190.0]])
    img = np.full(SHAPE, 50.0, np.float32)
    draw_spots(img, truth[:4], 8.0, 120.0)
    draw_spots(img, truth[4:], 18.0, 400.0)  # clipped to 255: a saturated plateau with noise on it
    uv = candidates(img, np.random.default_rng(4))
    assert uv.shape == (5, 2)
    nearest = np.hypot(*(uv[:, None, :] - truth[None]).transpose(2, 0, 1)).argmin(axis=1)
    np.testing.assert_array_equal(np.sort(nearest), np.arange(5))
    # A seed is the half pixel of a blob's top; on a plateau any of it, the first in row-major order.
    inside = np.array([2.0, 2.0, 2.0, 2.0, 9.0])[nearest]
    assert (np.hypot(*(uv - truth[nearest]).T) <= inside).all()


@pytest.mark.parametrize("sigma", [2.0, 5.0])
def test_noise_gives_no_seeds(sigma):
    """Noise maxima pass the 4 σ threshold now and then, never the contrast pre-test (3 σ of the full frame)."""
    rng = np.random.default_rng(int(sigma))
    for _ in range(3):
        assert candidates(np.full(SHAPE, 50.0, np.float32), rng, sigma).shape == (0, 2)
