"""Blobs next to something larger than a blob: the step-following local background."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.tracker.blobs.frames import as_frame
from tracker.blobs import BlobParams, detect_blobs
from tracker.blobs.busy import _lines, open_windows
from tracker.render.busy import brick_crop, pompom, step_edge
from tracker.render.spots import draw_spots


@pytest.mark.parametrize("dark, bright, peak", [(40.0, 150.0, 150.0), (150.0, 40.0, 100.0)],
                         ids=["on-the-dark-side", "on-the-bright-side"])
def test_a_marker_5_px_from_a_bright_edge_is_measured_on_its_own(dark, bright, peak):
    """A 7 px marker whose centre is 5 px from a 110-grey-level step, at 16 orientations of the edge."""
    rng = np.random.default_rng(4)
    errors, others = [], 0
    for angle in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        centre = np.array([64.3, 63.7]) + rng.uniform(-0.5, 0.5, 2)
        img = step_edge((128, 128), centre, 5.0, angle, dark, bright)
        draw_spots(img, centre[None], 7.0, peak)
        blobs = detect_blobs(as_frame(img, rng))
        d = np.hypot(*(blobs.uv - centre).T)
        errors.append(d.min())
        others += int((d > 3).sum())
    assert max(errors) <= 0.3
    assert others <= 2  # the edge itself is not a row of blobs (at most where it meets the frame's corner)


def test_markers_on_a_brick_wall_are_found_to_a_fraction_of_a_pixel():
    rng = np.random.default_rng(5)
    errors = []
    for _ in range(10):
        img = brick_crop(rng)
        centre = np.array([64.0, 64.0]) + rng.uniform(-0.5, 0.5, 2)
        draw_spots(img, centre[None], 7.0, 150.0)
        blobs = detect_blobs(as_frame(img, rng))
        errors.append(np.hypot(*(blobs.uv - centre).T).min())
    assert np.sqrt(np.mean(np.square(errors))) <= 0.3
    assert max(errors) < 1.5  # every one found


@pytest.mark.parametrize("light_deg", [None, 90.0], ids=["even-light", "lit-from-one-side"])
@pytest.mark.parametrize("background", ["flat", "edge"])
def test_fuzzy_pompoms_give_one_centroid_each_with_a_steady_size(light_deg, background):
    """Pom-poms (9 px) with fibres, new strands every frame, on a flat background or 7 px from a step."""
    rng = np.random.default_rng(6)
    errors, diameters = [], []
    for _ in range(16):
        centre = np.array([64.3, 63.6]) + rng.uniform(-0.5, 0.5, 2)
        if background == "flat":
            img = np.full((128, 128), 40.0, np.float32)
        else:
            img = step_edge((128, 128), centre, 7.0, rng.uniform(0, 2 * np.pi))
        pompom(img, centre, 4.5, 160.0, rng, light_deg)
        blobs = detect_blobs(as_frame(img, rng))
        d = np.hypot(*(blobs.uv - centre).T)
        assert (d < 6).sum() == 1  # one blob per pom-pom
        errors.append(d.min())
        diameters.append(blobs.diameter[d.argmin()])
    assert np.std(diameters) / np.mean(diameters) < 0.1
    # Light from one side moves the intensity centroid towards it (about 1 px here); even light does not.
    assert max(errors) < (0.35 if light_deg is None else 1.5)


def _on_a_shoe(rng, centre, gap):
    """Bare skin (85) with a dark shoe (7, a disc of 14 px radius) whose edge passes ``gap`` px from ``centre``."""
    angle = rng.uniform(0, 2 * np.pi)
    shoe = centre - (14.0 - gap) * np.array([np.cos(angle), np.sin(angle)])
    yy, xx = np.mgrid[0:96, 0:96]
    img = np.where(np.hypot(xx - shoe[0], yy - shoe[1]) < 14.0, 7.0, 85.0).astype(np.float32)
    return cv2.GaussianBlur(img, (0, 0), 0.7)


def test_a_pompom_on_a_dark_shoe_by_bare_skin_is_measured_against_the_step():
    """A 4.6 px pom-pom 4 px from the shoe's edge: the skin is the room's level, not foreground, so only
    the ring's sectors show that a plane cannot be the background there (0.17 px RMS against a plane)."""
    rng = np.random.default_rng(8)
    errors = []
    for _ in range(16):
        centre = np.array([48.3, 47.6]) + rng.uniform(-0.5, 0.5, 2)
        img = _on_a_shoe(rng, centre, 4.0)
        pompom(img, centre, 2.3, 190.0, rng, None)
        blobs = detect_blobs(as_frame(img, rng))
        errors.append(np.hypot(*(blobs.uv - centre).T).min())
    assert np.sqrt(np.mean(np.square(errors))) <= 0.1
    assert max(errors) <= 0.2


@settings(max_examples=12, deadline=None)
@given(
    n=st.integers(1, 3),
    k=st.integers(3, 11),
    s=st.integers(1, 5),
    seed=st.integers(0, 2**16),
)
def test_window_openings_are_the_largest_line_openings_of_each_window_alone(n, k, s, seed):
    """open_windows == per window, per segment: erosion (outside and invalid pixels +inf) then dilation
    (outside and invalid -inf), the largest of the four; brute force."""

    rng = np.random.default_rng(seed)
    windows = rng.integers(0, 256, (n, k, k)).astype(np.uint8)
    invalid = rng.random((n, k, k)) < 0.2
    got = open_windows(windows, invalid, s)
    for w, bad, out in zip(windows, invalid, got):
        best = np.zeros((k, k), int)
        for line in _lines(s):
            offsets = np.argwhere(line) - s
            eroded = np.full((k, k), 255)
            for r in range(k):
                for c in range(k):
                    vals = [int(w[r + dr, c + dc]) for dr, dc in offsets
                            if 0 <= r + dr < k and 0 <= c + dc < k and not bad[r + dr, c + dc]]
                    eroded[r, c] = min(vals, default=255)
            eroded[bad] = 0
            opened = np.zeros((k, k), int)
            for r in range(k):
                for c in range(k):
                    vals = [int(eroded[r - dr, c - dc]) for dr, dc in offsets if 0 <= r - dr < k and 0 <= c - dc < k]
                    opened[r, c] = max(vals, default=0)
            best = np.maximum(best, opened)
        np.testing.assert_array_equal(out[~bad], best[~bad])


def test_without_follow_steps_a_marker_by_an_edge_is_pulled_towards_it():
    """The switch does what it says: the ring plane alone puts the 5 px case off by more than a pixel."""
    rng = np.random.default_rng(4)
    centre = np.array([64.3, 63.7])
    img = step_edge((128, 128), centre, 5.0, 0.3)
    draw_spots(img, centre[None], 7.0, 150.0)
    frame = as_frame(img, rng)
    on = detect_blobs(frame)
    off = detect_blobs(frame, BlobParams(follow_steps=False))
    assert np.hypot(*(on.uv - centre).T).min() <= 0.3
    assert np.hypot(*(off.uv - centre).T).min() > 1.0
