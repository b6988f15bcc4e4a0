"""The board lens model (solver/board_lens.py): OpenCV's numbers, its inverse, calibrating through it."""

import cv2
import numpy as np
import pytest

from solver import THESIS_STRUCTURE, project
from solver.board_lens import BoardLens, calibrate_through_lens
from solver.dlt import DLTCamera
from solver.intersection import intersect

PINHOLE = BoardLens("pinhole", (1280, 1024), 640.0, 642.0, 645.0, 508.0, (-0.25, 0.08, 0.001, -0.0005, -0.01))
FISHEYE = BoardLens("fisheye", (1280, 1024), 640.0, 641.0, 641.0, 510.0, (0.05, -0.01, 0.003, -0.001))
_STOP = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


def _pixels(seed=0, n=3000):
    return np.random.default_rng(seed).uniform([0, 0], [1279, 1023], (n, 2))


@pytest.mark.parametrize("lens", [PINHOLE, FISHEYE], ids=["pinhole", "fisheye"])
def test_same_pixels_as_opencv_both_ways(lens):
    observed = _pixels()
    ideal = lens.undistort(observed)
    assert np.isfinite(ideal).all()
    np.testing.assert_allclose(lens.distort(ideal), observed, atol=1e-8)
    k, d = lens.camera_matrix, np.array(lens.terms)
    rays = np.column_stack([(ideal - [lens.cx, lens.cy]) / [lens.fx, lens.fy], np.ones(len(ideal))])
    if lens.model == "fisheye":
        theirs = cv2.fisheye.undistortPoints(observed.reshape(-1, 1, 2), k, d, P=k, criteria=_STOP)
        projected = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, d)[0]
    else:
        theirs = cv2.undistortPoints(observed.reshape(-1, 1, 2), k, d, P=k, criteria=_STOP)
        projected = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, d)[0]
    # OpenCV's fisheye iteration stops short beyond ~70° off axis (ideal pixels thousands of px out)
    near = np.hypot(*rays[:, :2].T) < 3.0
    assert near.mean() > 0.95
    np.testing.assert_allclose(theirs.reshape(-1, 2)[near], ideal[near], atol=1e-6)
    np.testing.assert_allclose(projected.reshape(-1, 2), observed, atol=1e-6)


def test_nan_stays_nan_and_folded_field_is_nan():
    assert np.isnan(PINHOLE.undistort([[np.nan, 3.0]])).all()
    assert np.isnan(PINHOLE.distort([[np.nan, 3.0]])).all()
    folding = BoardLens("pinhole", (1280, 1024), 640.0, 640.0, 640.0, 512.0, (-0.6, 0.0, 0.0, 0.0, 0.0))
    # r_d = r (1 - 0.6 r^2) peaks at r_d = 0.497 (r = 0.745): no ideal point lands further out.
    assert np.isnan(folding.undistort([[640.0 + 0.6 * 640.0, 512.0]])).all()
    inside = folding.undistort([[640.0 + 0.4 * 640.0, 512.0]])
    assert np.isfinite(inside).all() and (inside[0, 0] - 640.0) / 640.0 < 0.745


def test_bad_lens_is_refused():
    with pytest.raises(Exception, match="the pinhole model has the terms"):
        BoardLens("pinhole", (10, 10), 1.0, 1.0, 5.0, 5.0, (0.1, 0.2))
    with pytest.raises(Exception, match="model must be one of"):
        BoardLens("brown", (10, 10), 1.0, 1.0, 5.0, 5.0, (0.1,))


def _camera():
    """The pinhole of PINHOLE's camera matrix, the structure off the axis, 70 cm away: P = K [I | t]."""
    return DLTCamera.from_matrix(PINHOLE.camera_matrix @ np.column_stack([np.eye(3), [25.0, 15.0, 70.0]]))


def test_calibrating_through_the_lens_recovers_the_camera():
    points = THESIS_STRUCTURE.points - THESIS_STRUCTURE.points.mean(axis=0)
    true = DLTCamera.from_coefficients(_camera().coefficients, distortion=PINHOLE)
    observed = project(true, points)
    fit = calibrate_through_lens(points, observed, PINHOLE)
    assert fit.rms_after_px < 1e-6 and fit.rms_before_px > 1.0  # the linear DLT alone misses by a pixel or more
    np.testing.assert_allclose(project(fit.camera, points), observed, atol=1e-6)
    # intersect undistorts the measured pixels through the camera's lens
    other = DLTCamera.from_matrix(np.array([[600.0, 0.0, 640.0, 30.0], [0.0, 600.0, 512.0, 0.0],
                                            [0.3, 0.0, 1.0, 90.0]]))
    uv = np.stack([observed, project(other, points)])
    np.testing.assert_allclose(intersect([fit.camera, other], uv).points, points, atol=1e-6)
