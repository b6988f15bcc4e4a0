"""One camera's GO2 on a scan made by hand: calibration frames, control points identified, targets tracked."""

from __future__ import annotations

import numpy as np
import pytest

from solver.dlt import project
from solver.structure import THESIS_STRUCTURE
from tracker.camera import TrackParams, calibration_split, control_point_rows, identify_camera, track_camera
from tracker.errors import CalibrationError
from tracker.tracking import ManualPoint

from tests.tracker.camera_scene import MOVING, RATE, STILL, camera, scan_of, target_uv

@pytest.fixture(scope="module")
def scene():
    control_uv = project(camera(), THESIS_STRUCTURE.points)
    return control_uv, scan_of(control_uv, np.random.default_rng(3))


@pytest.fixture(scope="module")
def calibrated(scene):
    """The camera's control points identified once, for the tests that track after it."""
    return identify_camera(scene[1], None, THESIS_STRUCTURE, [], TrackParams())


def test_the_still_leading_frames_are_the_calibration_frames(scene):
    _, scan = scene
    np.testing.assert_array_equal(calibration_split(scan, TrackParams()), np.arange(STILL))


def test_too_few_still_frames_name_the_rows_to_add(scene):
    control_uv, _ = scene
    scan = scan_of(control_uv, np.random.default_rng(3))
    with pytest.raises(CalibrationError, match=r"cam1,0,CP1,u,v"):
        calibration_split(scan, TrackParams(min_calibration_frames=STILL + 1))


def test_every_control_point_is_identified_where_the_camera_sees_it(scene, calibrated):
    control_uv, scan = scene
    np.testing.assert_array_equal(calibrated.frames, np.arange(STILL))
    np.testing.assert_allclose(calibrated.identification.uv, control_uv, atol=0.1)
    rows = control_point_rows(scan, calibrated.frames, calibrated.identification, THESIS_STRUCTURE, None)
    assert len(rows) == STILL * len(THESIS_STRUCTURE.names)
    assert {name for _, _, name, _, _, source in rows if source == "detected"} == set(THESIS_STRUCTURE.names)


def test_placed_control_points_win_and_are_written_as_manual(scene):
    control_uv, scan = scene
    placed = control_uv[:6] + [1.5, -1.0]  # six placed: the others follow from their DLT, no search
    manual = [ManualPoint(frame=2, target=name, uv=uv) for name, uv in zip(THESIS_STRUCTURE.names, placed)]
    own = identify_camera(scan, None, THESIS_STRUCTURE, manual, TrackParams())
    np.testing.assert_allclose(own.identification.uv[:6], placed)
    rows = control_point_rows(scan, own.frames, own.identification, THESIS_STRUCTURE, own.fixed)
    first = [r for r in rows if r[2] == THESIS_STRUCTURE.names[0]]
    assert len(first) == STILL and all(r[5] == "manual" and r[3:5] == tuple(placed[0]) for r in first)


def test_the_marker_is_tracked_through_the_motion_frames_at_its_times(scene, calibrated):
    _, scan = scene
    result = track_camera(scan, calibrated, THESIS_STRUCTURE, [], TrackParams())
    np.testing.assert_array_equal(result.motion_frames, np.arange(STILL, STILL + MOVING))
    tracks = result.tracks
    assert len(tracks.targets) == 1
    detected = tracks.source == "detected"
    assert detected.sum() == MOVING
    np.testing.assert_allclose(np.column_stack([tracks.u, tracks.v])[detected],
                               [target_uv(int(f)) for f in tracks.frame[detected]])
    np.testing.assert_allclose(tracks.time[detected], tracks.frame[detected] / RATE)


def test_a_named_marker_keeps_the_name_from_the_corrections(scene, calibrated):
    _, scan = scene
    manual = [ManualPoint(frame=STILL, target="heel", uv=target_uv(STILL))]
    result = track_camera(scan, calibrated, THESIS_STRUCTURE, manual, TrackParams())
    assert set(result.tracks.target) == {"heel"}
