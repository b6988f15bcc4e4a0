"""Finding the timing-light panel in perspective, and its mask."""

import numpy as np
import pytest

from tests.tracker.lights.scenes import CORNERS, SHAPE, SPOTS, render, true_centres
from tracker.errors import TimingError
from tracker.lights import PanelLocation, find_panel, panel_mask
from tracker.render.panel import panel_frames


def test_find_panel_in_perspective_among_bright_spots(panel):
    np.testing.assert_allclose(panel.centres, true_centres(CORNERS), atol=0.3)
    np.testing.assert_allclose(panel.corners, CORNERS, atol=0.6)
    # lamp radius 10 of 330 board units over ~180 px of board height
    assert 4.5 < panel.radius < 5.5
    assert panel.residual_px < 0.3


@pytest.mark.parametrize("scale", [0.45, 1.25])
def test_find_panel_small_and_large(scale):
    centre = np.array([150.0, 128.0])
    corners = (CORNERS - centre) * scale + centre
    frame = render(3.21, 0.005, corners=corners, noise=3.0, seed=2)[0]
    found = find_panel(frame)
    pitch = 30.0 * scale * 186.0 / 330.0
    np.testing.assert_allclose(found.centres, true_centres(corners), atol=0.08 * pitch + 0.1)


def test_find_panel_with_the_camera_rolled_20_degrees():
    # Camera rolled 20 degrees: digit 0 is still the end nearer the image top.
    angle = np.radians(20.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = np.array([150.0, 128.0])
    corners = (CORNERS - centre) @ rotation.T * 0.9 + centre
    found = find_panel(render(7.777, 0.004, corners=corners, seed=3)[0])
    np.testing.assert_allclose(found.centres, true_centres(corners), atol=0.4)


def test_find_panel_raises_naming_what_it_saw_when_there_is_none():
    frame = next(panel_frames(SHAPE, CORNERS + 5000.0, [0.0], [0.004], spots=SPOTS))
    with pytest.raises(TimingError, match=r"no 4 x 10 timing-light lamp grid .*disc-like spots"):
        find_panel(frame)


def test_from_corners_matches_the_drawn_panel(panel):
    given = PanelLocation.from_corners(CORNERS)
    np.testing.assert_allclose(given.centres, true_centres(CORNERS), atol=1e-9)
    np.testing.assert_allclose(given.centres, panel.centres, atol=0.3)


def test_panel_mask_covers_board_and_margin_only(panel):
    mask = panel_mask(SHAPE, panel)
    centres = np.rint(panel.centres.reshape(-1, 2)).astype(int)
    assert mask[centres[:, 1], centres[:, 0]].all()
    corners = np.rint(CORNERS).astype(int)
    assert mask[corners[:, 1], corners[:, 0]].all()
    for u, v in SPOTS:
        assert not mask[v, u]
    board_area = 0.5 * abs(
        np.dot(CORNERS[:, 0], np.roll(CORNERS[:, 1], 1)) - np.dot(CORNERS[:, 1], np.roll(CORNERS[:, 0], 1))
    )
    assert board_area < mask.sum() < 1.6 * board_area
