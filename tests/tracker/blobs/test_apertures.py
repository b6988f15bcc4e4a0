"""Each seed's aperture from its own pixels: radius, start centre, busy seeds and close pairs."""

import numpy as np
import pytest

from tracker.blobs import BlobParams
from tracker.blobs.apertures import _aperture_radius, _apertures, _part_close_pairs
from tracker.blobs.background import _foreground
from tracker.blobs.seeds import _candidates
from tracker.render.busy import step_edge
from tracker.render.spots import draw_spots

SHAPE = (128, 128)


def seeded(img):
    """Half frames and seeds of one noise-free float frame."""
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    halves, sigma = _foreground([grey], None, BlobParams())
    frame, seeds, _ = _candidates(halves.half, halves.above, sigma, BlobParams())
    return halves, frame, seeds


@pytest.mark.parametrize("diameter", [5.0, 9.0, 12.0])
def test_a_disc_gets_an_aperture_holding_it_and_a_start_at_its_centre(diameter):
    img = np.full(SHAPE, 40.0, np.float32)
    truth = np.array([64.3, 63.8])
    draw_spots(img, truth[None], diameter, 120.0)
    halves, frame, seeds = seeded(img)
    radius, centre, unbounded = _aperture_radius(halves.above, frame, seeds, BlobParams())
    assert seeds.shape == (1, 2) and not unbounded[0]
    assert np.hypot(*(centre[0] - truth)) < 0.5  # the own pixels' centroid, from half pixels
    margin = BlobParams().aperture_margin_px
    assert diameter / 2 + margin <= radius[0] <= diameter / 2 + margin + 3.0


@pytest.mark.parametrize("diameter", [16.0, 24.0])
def test_a_large_flat_top_is_measured_again_from_its_own_pixels(diameter):
    """The seed of a plateau sits at its first pixel, far off centre; the aperture starts at the centre anyway."""
    img = np.full(SHAPE, 40.0, np.float32)
    truth = np.array([64.3, 63.8])
    draw_spots(img, truth[None], diameter, 120.0)
    halves, frame, seeds = seeded(img)
    assert np.hypot(*(2.0 * seeds[0, ::-1] + 0.5 - truth)) > 3.0  # the premise: the seed is off centre
    for follow_steps in (True, False):
        radius, centre, _ = _apertures(halves, frame, seeds, BlobParams(follow_steps=follow_steps))
        assert np.hypot(*(centre[0] - truth)) < 0.5
        assert radius[0] >= diameter / 2 + BlobParams().aperture_margin_px


def test_a_marker_by_a_bright_step_is_busy_and_one_alone_is_not():
    centre = np.array([64.3, 63.7])
    img = step_edge(SHAPE, centre, 5.0, 0.3)
    draw_spots(img, np.vstack([centre, [20.0, 20.0]]), 7.0, 150.0)
    halves, frame, seeds = seeded(img)
    _, _, busy = _apertures(halves, frame, seeds, BlobParams())
    uv = 2.0 * seeds[:, ::-1] + 0.5
    near_step = np.hypot(*(uv - centre).T) < 4
    alone = np.hypot(*(uv - [20.0, 20.0]).T) < 4
    assert near_step.any() and alone.sum() == 1
    assert set(np.flatnonzero(near_step)) <= set(busy)
    assert not alone[busy].any()
    _, _, busy_off = _apertures(halves, frame, seeds, BlobParams(follow_steps=False))
    assert busy_off.size == 0


def test_close_pairs_keep_to_their_side_of_the_midline():
    centre = np.array([[10.0, 10.0], [16.0, 10.0], [60.0, 60.0]])
    radius = np.array([8.0, 8.0, 8.0])
    np.testing.assert_array_equal(_part_close_pairs(centre, radius, np.zeros(3, int)), [4.0, 4.0, 8.0])
    np.testing.assert_array_equal(_part_close_pairs(centre, radius, np.array([0, 1, 0])), radius)  # other frames
    np.testing.assert_array_equal(_part_close_pairs(centre[:2], np.array([2.5, 2.5]), np.zeros(2, int)), [2.5, 2.5])
