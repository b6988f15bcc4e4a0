"""The measurement: a ring-plane local background, and the merging and tests of converged seeds."""

import numpy as np
import pytest

from tracker.blobs import BlobParams
from tracker.blobs.background import _foreground
from tracker.blobs.measure import _accept, _half_side, _ring_steps, _subtract_background
from tracker.blobs.windows import _Windows
from tracker.render.spots import draw_spots

SHAPE = (96, 128)


def _spot_window(background):
    """A 6 px spot at (60.3, 40.6) drawn on ``background`` (H, W): its window, centre (1, 2) and radius (1,)."""
    img = background.copy()
    centre = np.array([[60.3, 40.6]])
    draw_spots(img, centre, 6.0, 100.0)
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    halves, _ = _foreground([grey], None, BlobParams())
    radius = np.array([5.0])
    win = _Windows.gather([grey], halves.above, None, np.zeros(1, int), np.rint(centre).astype(np.int64),
                          _half_side(radius.max(), BlobParams()))
    return win, centre, radius


def test_ring_plane_is_the_tilted_background_under_the_blob():
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]].astype(np.float32)
    win, centre, radius = _spot_window(50 + 0.5 * xx + 0.25 * yy)
    signal, local_bg, foreground, _ = _subtract_background(win, win.distance(centre), centre, radius, BlobParams())
    assert local_bg[0] == pytest.approx(50 + 0.5 * 60.3 + 0.25 * 40.6, abs=0.3)
    assert foreground[0] < 0.05
    far = win.distance(centre)[0] > 7.0  # beyond the spot: background only, left at rounding
    assert np.abs(signal[0][far & win.valid[0]]).max() <= 1.0
    assert signal[0].max() == pytest.approx(100.0, abs=2.0)


def _ring_test(background, rng):
    """``_ring_steps`` of the spot of :func:`_spot_window` on ``background`` with noise σ 2."""
    win, centre, radius = _spot_window(background + rng.normal(0, 2.0, SHAPE).astype(np.float32))
    signal, _, _, ring = _subtract_background(win, win.distance(centre), centre, radius, BlobParams())
    return bool(_ring_steps(win, signal, ring, centre, np.array([2.0]))[0])


def test_the_ring_tells_a_step_under_the_blob_from_a_tilted_plane():
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]].astype(np.float32)
    assert not _ring_test(np.full(SHAPE, 50.0, np.float32), rng)
    assert not _ring_test(50 + 0.5 * xx + 0.25 * yy, rng)  # a steep plane is still a plane
    # A dark shoe (10) by bare skin (40) whose edge passes 3 px from the spot: 30 grey levels = 15 σ.
    assert _ring_test(np.where(xx < 63.3, 10.0, 40.0).astype(np.float32), rng)
    assert _ring_test(np.where(yy + 0.4 * xx < 40.6 + 0.4 * 60.3 - 2.5, 40.0, 10.0).astype(np.float32), rng)


def measured(**figures):
    base = {"uv": [[10.0, 10.0], [10.5, 10.0], [30.0, 30.0], [50.0, 50.0], [70.0, 70.0], [-1.0, 5.0]],
            "flux": [10.0, 20.0, 5.0, 8.0, 6.0, 9.0], "contrast": [10.0] * 6, "diameter": [4.0] * 6,
            "elongation": [1.0] * 6, "peak": [50.0] * 6}
    base.update(figures)
    return {name: np.array(v) for name, v in base.items()}


def test_converged_seeds_merge_into_the_brightest_and_the_tests_reject_the_rest():
    blobs = measured(contrast=[10.0, 10.0, 10.0, 3.0, 10.0, 10.0], diameter=[4.0, 4.0, 4.0, 4.0, 40.0, 4.0])
    keep = _accept(blobs, np.zeros(6, int), SHAPE, BlobParams())
    # 0 merges into 1 (brighter, 0.5 px away); 3 is faint, 4 too large, 5 outside the frame.
    np.testing.assert_array_equal(keep, [1, 2])


def test_each_frame_keeps_its_own_blobs_brightest_first():
    frame = np.array([0, 1, 0, 1, 0, 1])
    keep = _accept(measured(), frame, SHAPE, BlobParams())
    # 0 and 1 are in different frames: no merge. Frame 0: 0, 2, 4 by flux; frame 1: 1, 3 (5 is outside).
    np.testing.assert_array_equal(keep, [0, 4, 2, 1, 3])


def test_elongated_blobs_are_rejected():
    blobs = measured(elongation=[1.0, 1.0, 6.0, 1.0, 1.0, 1.0])
    assert 2 not in _accept(blobs, np.arange(6), SHAPE, BlobParams())
    assert 2 in _accept(blobs, np.arange(6), SHAPE, BlobParams(max_elongation=7.0))
