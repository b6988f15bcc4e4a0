"""A rolling-shutter camera in the renderer: panel lamps per image row, targets at their rows' times, truth."""

import numpy as np
import pytest

from solver.rolling_shutter import row_time_offset_s
from tracker.errors import InputError
from tracker.lights.layout import board_to_image, lamp_centres_board, lamp_fractions
from tracker.render import load_truth, render_camera, render_trial, standard_trial, target_positions
from tracker.render.panel import LIT_LEVEL, UNLIT_LEVEL, draw_panel

CORNERS = np.array([[100, 40], [160, 50], [158, 220], [98, 210]], float)


def _lamp_pixels():
    """Integer pixel (u, v) nearest each lamp centre, (40, 2)."""
    homography = board_to_image(CORNERS)
    h = np.c_[lamp_centres_board().reshape(-1, 2), np.ones(40)] @ homography.T
    return np.rint(h[:, :2] / h[:, 2:]).astype(int)


def test_each_row_of_the_panel_shows_the_lamps_over_its_own_exposure():
    t0, t1, delay = 1.2345, 1.2370, 20e-6  # row r exposed over [t0, t1] + r * delay
    image = np.zeros((256, 320), np.float32)
    draw_panel(image, CORNERS, t0, t1, row_delay_s=delay)
    uv = _lamp_pixels()
    for (u, v), (digit, column) in zip(uv, np.ndindex(10, 4)):
        for row in (v - 1, v, v + 1):  # three rows of the lamp, each at its own time
            expected = UNLIT_LEVEL + lamp_fractions(t0 + row * delay, t1 + row * delay)[digit, column] * (LIT_LEVEL - UNLIT_LEVEL)
            assert image[row, u] == pytest.approx(expected, rel=1e-5)
    # the rows differ: lamp rows 200 px apart are read 4 ms apart, so not all as one exposure
    global_image = np.zeros_like(image)
    draw_panel(global_image, CORNERS, t0, t1)
    assert np.abs(image - global_image).max() > 50.0


def test_zero_delay_draws_the_global_panel_exactly():
    a = np.full((256, 320), 30.0, np.float32)
    b = a.copy()
    draw_panel(a, CORNERS, 3.2, 3.2025)
    draw_panel(b, CORNERS, 3.2, 3.2025, row_delay_s=0.0)
    np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def rolling_scene():
    return standard_trial("small", readout_frames=(0.8, 0.5), motion_seconds=0.05)


def test_standard_trial_readout_is_a_fraction_of_each_frame_interval(rolling_scene):
    cam1, cam2 = rolling_scene.cameras
    assert cam1.readout_s == pytest.approx(0.8 / cam1.rate_hz) and cam2.readout_s == pytest.approx(0.5 / cam2.rate_hz)
    assert cam1.row_delay_s == pytest.approx(cam1.readout_s / cam1.height)
    assert standard_trial("small").cameras[0].readout_s == 0.0
    for bad in (1.0, -0.1, (0.5, 0.5, 0.5)):
        with pytest.raises(InputError, match="readout_frames"):
            standard_trial("small", readout_frames=bad)


def test_targets_are_drawn_where_they_are_at_their_rows_times(rolling_scene):
    camera = rolling_scene.cameras[0]
    frames = [f for f in render_camera(rolling_scene, 0) if not f.calibration][:3]
    for frame in frames:
        # each target's time is its own row's: frame time + the row offset of where it is drawn
        rows = frame.target_uv[:, 1]
        np.testing.assert_allclose(frame.target_times - frame.time,
                                   row_time_offset_s(rows, camera.readout_s, camera.height), atol=2e-7)
        assert np.ptp(frame.target_times) > 1e-4  # targets on different rows, times apart
        # and the truth position is the exposure-mean of the target's image over that row's exposure
        steps = camera.exposure_s * ((np.arange(64) + 0.5) / 64 - 0.5)
        for j in range(len(rolling_scene.targets)):
            path = camera.model.project(
                target_positions(rolling_scene.bodies, rolling_scene.targets, frame.target_times[j] + steps)[:, j])
            np.testing.assert_allclose(frame.target_uv[j], path.mean(axis=0), atol=2e-3)


def test_truth_keeps_each_cameras_readout_and_target_times(rolling_scene, tmp_path):
    truth = render_trial(rolling_scene, tmp_path)
    back = load_truth(tmp_path)
    for made, read, camera in zip(truth.cameras, back.cameras, rolling_scene.cameras):
        assert read.readout_s == made.readout_s == camera.readout_s
        np.testing.assert_array_equal(read.target_times, made.target_times)
    motion = ~back.cameras[0].calibration
    assert np.all(back.cameras[0].target_times[motion] != back.cameras[0].frame_times[motion, None])


def test_global_shutter_truth_times_are_the_frame_times(tmp_path):
    scene = standard_trial("small", motion_seconds=0.02)
    truth = render_trial(scene, tmp_path)
    for camera in truth.cameras:
        assert camera.readout_s == 0.0
        np.testing.assert_array_equal(camera.target_times, np.repeat(camera.frame_times[:, None], 6, axis=1))
