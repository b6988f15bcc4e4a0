"""The aperture centroid, the Gaussian fit and the shape figures on noise-free spots of known centre."""

import numpy as np
import pytest

from tracker.blobs.centroid import _aperture, _gaussian_refine, _iterate_centroid, _shape_figures
from tracker.blobs.windows import _Windows
from tracker.render.spots import draw_spots

LEVEL = 40.0


def window_of(truth, diameter, profile="disc", s=12, streak=0.0):
    """One window around a spot drawn at ``truth`` (u, v) on a flat LEVEL, and its signal above LEVEL."""
    img = np.full((64, 64), LEVEL, np.float32)
    centres = np.asarray(truth, float)[None]
    if streak:
        centres = centres[:, None, :] + (streak * np.linspace(-0.5, 0.5, 15))[None, :, None] * [1.0, 0.0]
    draw_spots(img, centres, diameter, 150.0, profile=profile)
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    win = _Windows.gather([grey], np.zeros((1, 32, 32), np.uint8), None, np.zeros(1, int),
                          np.rint(np.asarray(truth, float)[None]).astype(np.int64), s)
    return win, (win.value - np.float32(LEVEL)) * win.valid


@pytest.mark.parametrize("truth", [(31.3, 32.8), (32.5, 31.5), (31.9, 32.1)])
def test_centroid_walks_to_the_spot_from_an_offset_start(truth):
    win, signal = window_of(truth, 8.0)
    start = np.array(truth)[None] + [[0.8, -0.6]]
    c = _iterate_centroid(signal, win, win.distance(start), start, np.array([6.5]), 1.5, 8,
                          np.array([3.0]), np.zeros(1, int))
    assert np.hypot(*(c[0] - truth)) < 0.02


def test_a_centre_that_would_leave_its_window_stays():
    win, signal = window_of((31.3, 32.8), 8.0)
    start = np.array([[31.3 + 3.0, 32.8]])  # the spot is 3 px away, the walk allows 1.5
    c = _iterate_centroid(signal, win, win.distance(start), start, np.array([6.5]), 1.5, 8,
                          np.array([3.0]), np.zeros(1, int))
    assert np.hypot(*(c[0] - start[0])) <= 1.5


def test_gaussian_fit_finds_a_gaussian_spot():
    truth = (31.37, 32.81)
    win, signal = window_of(truth, 5.0, profile="gaussian")
    start = np.array(truth)[None] + [[0.4, 0.3]]
    ap = _aperture(win, win.distance(start), np.array([6.0]))
    assert np.hypot(*(_gaussian_refine(signal, ap, win, start, np.array([6.0]))[0] - truth)) < 0.02


def test_shape_figures_of_a_disc_and_of_a_streak():
    truth = np.array([[31.3, 32.8]])
    win, signal = window_of(truth[0], 8.0)
    disc = _shape_figures(signal, _aperture(win, win.distance(truth), np.array([8.0])), win, truth)
    assert disc["diameter"][0] == pytest.approx(8.0, abs=0.5)  # draw_spots' diameter is the FWHM
    assert disc["elongation"][0] < 1.05
    assert disc["peak"][0] == pytest.approx(150.0, abs=1.0)
    assert disc["flux"][0] == pytest.approx(signal.sum(), rel=0.01)  # the aperture holds all of it
    win, signal = window_of(truth[0], 6.0, streak=18.0)
    streak = _shape_figures(signal, _aperture(win, win.distance(truth), np.array([11.0])), win, truth)
    assert streak["elongation"][0] > 2.5
