"""Calibration in a room: clutter, beads a few pixels off, and the corrections file.

Image points are projections through known cameras (the bead-scene
helpers of ``tests.conftest``), so every bead's true name and position is known;
clutter, jitter and missing beads are seeded. No videos: the scans the stage
functions read are built from the same synthetic points.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from solver.dlt import project
from solver.errors import CalibrationError
from solver.structure import THESIS_STRUCTURE
from tests.conftest import structure_camera, symmetric_structure
from tracker.identify.static import StaticConstellation, count_static_frames
from tracker.identify.candidates import bead_likeness
from tracker.identify.identify import identify_control_points
from tracker.camera import TrackParams, calibration_split, identify_camera
from tracker.tracking import ManualPoint

NAMES = THESIS_STRUCTURE.names


def beads_and_clutter(seed, *, n_clutter, noise=0.3, near=True):
    """Shuffled image points of the 12 beads and clutter; (points, truth, is_bead)."""
    rng = np.random.default_rng(seed)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    truth = project(camera, THESIS_STRUCTURE.points)
    low, high = (truth.min(axis=0) - 60, truth.max(axis=0) + 60) if near else \
        (np.zeros(2), np.array([1280.0, 1024.0]))
    clutter = []
    while len(clutter) < n_clutter:
        candidate = rng.uniform(low, high)
        if np.min(np.linalg.norm(truth - candidate, axis=1)) > 10:
            clutter.append(candidate)
    points = np.concatenate([truth + rng.normal(0, noise, truth.shape),
                             np.reshape(clutter, (-1, 2))])
    is_bead = np.arange(len(points)) < len(truth)
    order = rng.permutation(len(points))
    return points[order], truth, is_bead[order], rng


def assert_all_named(found, truth, tolerance=1.5):
    assert found.matched.all()
    np.testing.assert_allclose(found.uv, truth, atol=tolerance)


# ---------------------------------------------------------------------------
# the corrections file always wins: any number of placed beads
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n_placed", range(1, 13))
def test_any_number_of_placed_beads_identifies_every_bead(n_placed):
    # the case of the issue: 22 candidates (12 beads, 10 clutter)
    points, truth, _, rng = beads_and_clutter(7, n_clutter=10)
    placed = rng.permutation(12)[:n_placed]
    fixed = {NAMES[j]: tuple(truth[j] + rng.normal(0, 0.2, 2)) for j in placed}
    found = identify_control_points(points, THESIS_STRUCTURE, fixed=fixed, camera_name="cam1")
    assert_all_named(found, truth)
    assert found.manual.sum() == n_placed and found.manual[placed].all()
    for j in placed:
        np.testing.assert_allclose(found.uv[j], fixed[NAMES[j]])
    assert found.rms < 1.0
    # six or more placed: calibrated from them, no search, no rival weighed
    assert np.isnan(found.runner_up_rms) == (n_placed >= 6)


def test_placed_beads_alone_calibrate_when_nothing_is_detected():
    _, truth, _, rng = beads_and_clutter(8, n_clutter=0)
    fixed = {NAMES[j]: tuple(truth[j]) for j in range(7)}
    found = identify_control_points(np.empty((0, 2)), THESIS_STRUCTURE, fixed=fixed)
    np.testing.assert_array_equal(found.matched, np.arange(12) < 7)
    predicted = project(found.camera, THESIS_STRUCTURE.points)
    np.testing.assert_allclose(predicted, truth, atol=1e-6)


def test_a_mistyped_placed_bead_is_named():
    points, truth, _, _ = beads_and_clutter(9, n_clutter=5)
    fixed = {NAMES[j]: tuple(truth[j]) for j in range(8)}
    fixed["CP3"] = tuple(truth[2] + [40.0, 0.0])
    with pytest.raises(CalibrationError, match=r"CP3 .* off the others.*'cam2,4,CP3,") as error:
        identify_control_points(points, THESIS_STRUCTURE, fixed=fixed, camera_name="cam2",
                                frame=4)
    assert "corrections file" in str(error.value)


def test_placed_beads_add_only_detections_that_agree():
    points, truth, _, rng = beads_and_clutter(10, n_clutter=10)
    # CP12's detection is replaced by a spot 8 px away: not the bead
    far = np.argmin(np.linalg.norm(points - truth[11], axis=1))
    points[far] = truth[11] + [8.0, 0.0]
    fixed = {NAMES[j]: tuple(truth[j] + rng.normal(0, 0.1, 2)) for j in range(6)}
    found = identify_control_points(points, THESIS_STRUCTURE, fixed=fixed)
    np.testing.assert_array_equal(found.matched, np.arange(12) < 11)
    np.testing.assert_allclose(found.uv[:11], truth[:11], atol=1.5)


# ---------------------------------------------------------------------------
# clutter and many candidates
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [12, 14])
def test_clutter_spread_over_the_room_does_not_make_it_refuse(seed):
    # (these cameras are identified from the beads alone, too)
    points, truth, _, _ = beads_and_clutter(seed, n_clutter=12, near=False)
    found = identify_control_points(points, THESIS_STRUCTURE)
    assert_all_named(found, truth)


def test_a_hundred_candidates_are_pruned_by_what_beads_share():
    points, truth, is_bead, rng = beads_and_clutter(12, n_clutter=88, near=False)
    # beads: one size (perspective +-10 %) and bright; clutter: any size, often dim
    diameter = np.where(is_bead, 6.0 * rng.uniform(0.9, 1.1, len(points)),
                        rng.uniform(2.5, 16.0, len(points)))
    peak = np.where(is_bead, rng.uniform(120, 160, len(points)), rng.uniform(15, 200, len(points)))
    count = np.where(is_bead, 8, rng.integers(5, 9, len(points)))
    constellation = StaticConstellation(points, np.full(len(points), 0.2), count,
                                        np.column_stack([diameter, peak]))
    priority = bead_likeness(constellation, 8, n_beads=12)
    assert np.sort(priority[is_bead]).min() >= np.quantile(priority[~is_bead], 0.7)
    found = identify_control_points(points, THESIS_STRUCTURE, priority=priority)
    assert_all_named(found, truth)


def test_bead_likeness_needs_kin_of_one_size():
    uv = np.zeros((14, 2))
    diameter = np.r_[np.full(12, 6.0), 3.0, 12.0]
    constellation = StaticConstellation(uv, np.zeros(14), np.full(14, 8),
                                        np.column_stack([diameter, np.full(14, 100.0)]))
    score = bead_likeness(constellation, 8, n_beads=12)
    np.testing.assert_allclose(score[:12], 1.0)
    assert score[12] == 0.0 and score[13] == 0.0
    # without attributes only presence counts
    bare = StaticConstellation(uv, np.zeros(14), np.r_[np.full(12, 8), 4, 2])
    np.testing.assert_allclose(bead_likeness(bare, 8, n_beads=12), np.r_[np.ones(12), 0.5, 0.25])


# ---------------------------------------------------------------------------
# a bead detected a few pixels off
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [3, 21])
def test_one_bead_a_few_pixels_off_does_not_make_it_refuse(seed):
    points, truth, is_bead, rng = beads_and_clutter(seed, n_clutter=3)
    bead = np.flatnonzero(is_bead)[0]
    wrong = int(np.argmin(np.linalg.norm(truth - points[bead], axis=1)))
    points[bead] += [3.2, -3.2]  # 4.5 px off, as on a poster's edge
    found = identify_control_points(points, THESIS_STRUCTURE)
    others = np.delete(np.arange(12), wrong)
    assert found.matched[others].all()
    np.testing.assert_allclose(found.uv[others], truth[others], atol=1.5)
    # the bead that far off is left out of the calibration, not kept at its wrong place
    assert not found.matched[wrong]
    assert found.rms < 1.0


@pytest.mark.parametrize("seed", [4, 9])
def test_two_beads_merged_with_clutter_do_not_make_it_refuse(seed):
    points, truth, is_bead, _ = beads_and_clutter(seed, n_clutter=3)
    beads = np.flatnonzero(is_bead)[:2]
    wrong = [int(np.argmin(np.linalg.norm(truth - points[b], axis=1))) for b in beads]
    points[beads] += [[3.0, 2.5], [-2.8, 3.0]]  # ~4 px off each
    found = identify_control_points(points, THESIS_STRUCTURE)
    others = np.delete(np.arange(12), wrong)
    np.testing.assert_allclose(found.uv[others], truth[others], atol=1.5)
    assert not found.matched[wrong].any() and found.matched[others].all()


def test_leaving_a_point_out_never_settles_true_symmetry():
    structure = symmetric_structure()
    points, truth, is_bead, _ = beads_and_clutter(5, n_clutter=0)
    truth = project(structure_camera(np.random.default_rng(5), structure.points), structure.points)
    points = truth + np.random.default_rng(6).normal(0, 0.3, truth.shape)
    points[4] += [3.0, 3.0]
    with pytest.raises(CalibrationError, match="ambiguous"):
        identify_control_points(points, structure, camera_name="cam1")
    points[9] += [-3.0, 2.0]
    with pytest.raises(CalibrationError, match="ambiguous"):
        identify_control_points(points, structure, camera_name="cam1")


# ---------------------------------------------------------------------------
# the still-frames test
# ---------------------------------------------------------------------------


def flickering_room(rng, n_still=8, n_after=6, n_clutter=20, presence=0.6):
    """Frames: 12 still beads, clutter seen in ``presence`` of the frames; beads go after."""
    beads = rng.uniform(200, 800, (12, 2))
    clutter = rng.uniform(0, 1000, (n_clutter, 2))
    frames = []
    for k in range(n_still + n_after):
        shown = clutter[rng.random(n_clutter) < presence]
        parts = [shown + rng.normal(0, 0.2, shown.shape)]
        if k < n_still:
            parts.append(beads + rng.normal(0, 0.2, beads.shape))
        frames.append(np.concatenate(parts))
    return beads, frames


@pytest.mark.parametrize("seed", range(5))
def test_still_frames_are_counted_through_flickering_clutter(seed):
    _, frames = flickering_room(np.random.default_rng(seed))
    assert count_static_frames(frames, tolerance_px=1.0) == 8


def scan_of(frames, camera="cam1", path="cam1.mkv", diameter=None, peak=None):
    """A stand-in for a video's scan: blobs per frame, one timeline segment."""
    sizes = [len(f) for f in frames]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    uv = np.concatenate(frames)
    return SimpleNamespace(
        camera=camera, path=path, n_frames=len(frames),
        timeline=SimpleNamespace(flag=np.array([""] * len(frames)),
                                 segment=np.zeros(len(frames), int)),
        offsets=offsets, uv=uv,
        diameter=np.full(len(uv), 5.0) if diameter is None else np.concatenate(diameter),
        peak=np.full(len(uv), 100.0) if peak is None else np.concatenate(peak),
        frame_uv=lambda i: uv[offsets[i]:offsets[i + 1]],
    )


def test_cp_rows_settle_the_calibration_frames_when_the_still_test_cannot():
    rng = np.random.default_rng(4)
    # the structure stands only 3 frames: too short for the automatic test
    beads, frames = flickering_room(rng, n_still=3, n_after=5)
    scan = scan_of(frames)
    params = TrackParams()
    with pytest.raises(CalibrationError, match=r"'cam1,0,CP1,u,v'") as error:
        calibration_split(scan, params)
    assert "count_static_frames" not in str(error.value)
    fixed = {"CP1": tuple(beads[0]), "CP2": tuple(beads[1])}
    frames_used = calibration_split(scan, params, fixed=fixed, placed_frames=[2])
    np.testing.assert_array_equal(frames_used, [0, 1, 2])


def test_twelve_cp_rows_calibrate_a_camera_from_its_scan():
    points, truth, _, rng = beads_and_clutter(13, n_clutter=10)
    frames = [points + rng.normal(0, 0.1, points.shape) for _ in range(8)]
    frames += [rng.uniform(0, 1000, (5, 2)) for _ in range(4)]
    scan = scan_of(frames)
    manual = [ManualPoint(0, name, truth[j] + rng.normal(0, 0.2, 2)) for j, name in
              enumerate(NAMES)]
    result = identify_camera(scan, None, THESIS_STRUCTURE, manual, TrackParams())
    np.testing.assert_array_equal(result.frames, np.arange(8))
    assert result.identification.manual.all()
    assert result.identification.rms < 1.0


def cluttered_small_render(seed, n_spots):
    """Blobs of camera 1 of the small standard render with ``n_spots`` more static spots
    (2.5-8 px, peak 25-160) anywhere but on the beads and the panel; and the beads' truth."""
    import dataclasses

    import cv2

    from tracker.blobs.detect import detect_blobs
    from tracker.render import render_camera, standard_trial

    scene = standard_trial("small", seed=5)
    camera = scene.cameras[0]
    rng = np.random.default_rng(seed)
    beads = camera.model.project(scene.structure.points)
    corners = np.asarray(camera.panel_corners, np.float32)
    spots = []
    while len(spots) < n_spots:
        uv = rng.uniform([5, 5], [camera.width - 5, camera.height - 5])
        if (np.min(np.linalg.norm(beads - uv, axis=1)) < 10
                or cv2.pointPolygonTest(corners, tuple(map(float, uv)), True) > -8
                or (spots and np.min(np.linalg.norm(np.array(spots)[:, :2] - uv, axis=1)) < 8)):
            continue
        spots.append([*uv, rng.uniform(2.5, 8.0), rng.uniform(25, 160)])
    camera = dataclasses.replace(camera, distractors=np.concatenate([camera.distractors, spots]))
    scene = dataclasses.replace(scene, cameras=(camera, *scene.cameras[1:]))
    mask = np.zeros((camera.height, camera.width), np.uint8)
    cv2.fillPoly(mask, [np.round(corners).astype(np.int32)], 1)
    blobs = []
    for frame in render_camera(scene, 0):
        blobs.append(detect_blobs(frame.image, mask=mask.astype(bool)))
        if len(blobs) == camera.calibration_frames + 4:
            break
    scan = scan_of([b.uv for b in blobs], diameter=[b.diameter for b in blobs],
                   peak=[b.peak for b in blobs])
    return scan, beads, camera.calibration_frames


def test_a_cluttered_render_is_calibrated_from_its_blobs_alone():
    scan, beads, n_calibration = cluttered_small_render(2, 30)
    assert len(scan.frame_uv(0)) > 35  # 12 beads, the scene's 2 spots and the clutter
    result = identify_camera(scan, None, THESIS_STRUCTURE, [], TrackParams())
    np.testing.assert_array_equal(result.frames, np.arange(n_calibration))
    assert_all_named(result.identification, beads, tolerance=0.3)
