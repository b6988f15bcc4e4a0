"""Drawing the timing-light panel: levels at the lamp centres, saturation."""

import numpy as np
import pytest

from tracker.lights.layout import board_to_image, lamp_centres_board, lamp_fractions
from tracker.render.panel import BOARD_LEVEL, LIT_LEVEL, UNLIT_LEVEL, draw_panel


def test_draw_panel_levels_at_lamp_centres_and_board():
    image = np.full((256, 320), 100.0, np.float32)
    corners = np.array([[100, 40], [160, 50], [158, 220], [98, 210]], float)
    t0, t1 = 1.2345, 1.2395
    draw_panel(image, corners, t0, t1)
    homography = board_to_image(corners)
    centres = lamp_centres_board().reshape(-1, 2)
    h = np.c_[centres, np.ones(40)] @ homography.T
    uv = h[:, :2] / h[:, 2:]
    sampled = image[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)].reshape(10, 4)
    expected = UNLIT_LEVEL + lamp_fractions(t0, t1) * (LIT_LEVEL - UNLIT_LEVEL)
    np.testing.assert_allclose(sampled, expected, rtol=1e-5)
    # a point on the board between lamps, and the untouched background
    between = np.array([45.0, 45.0, 1.0]) @ homography.T
    u, v = np.rint(between[:2] / between[2]).astype(int)
    assert image[v, u] == pytest.approx(BOARD_LEVEL)
    assert image[5, 5] == 100.0 and image[250, 300] == 100.0


def test_draw_panel_lit_lamps_saturate_after_clipping():
    image = np.zeros((256, 320), np.float32)
    corners = np.array([[100, 40], [160, 40], [160, 200], [100, 200]], float)
    draw_panel(image, corners, 2.0, 2.005)
    assert image.max() > 255.0
