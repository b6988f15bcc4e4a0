"""Reconstruction with four cameras: a wrong blob in one camera is dropped, reported and written."""

import numpy as np

from tests.conftest import look_at_rotation
from solver import DLTCamera, calibrate_dlt, project
from solver.structure import THESIS_STRUCTURE
from tracker.report import warnings
from tracker.formats.points3d_csv import read_points3d_csv, write_points3d_csv
from tracker.stages.reconstruct import ReconstructParams, reconstruct
from tracker.report.report import StageReport
from tracker.artefacts import Tracks2D

CAMERAS = ("cam1", "cam2", "cam3", "cam4")


def _rig(rng):
    """Four cameras 300 cm from the structure, 60 deg apart, calibrated from noisy control points."""
    aim = THESIS_STRUCTURE.points.mean(axis=0)
    cameras = []
    for index in range(4):
        azimuth = np.radians(60.0 * index - 90.0)
        centre = aim + 300.0 * np.array([np.cos(azimuth), np.sin(azimuth), 0.3])
        rotation = look_at_rotation(centre, aim, 0.0)
        k = np.array([[1000.0, 0, 640], [0, 1000.0, 512], [0, 0, 1.0]])
        truth = DLTCamera.from_pinhole(k, rotation, -rotation @ centre)
        control = project(truth, THESIS_STRUCTURE.points) + rng.normal(0, 0.05, (12, 2))
        cameras.append((truth, calibrate_dlt(THESIS_STRUCTURE.points, control)))
    return cameras


def _tracks(rng, camera, paths, times, wrong=None):
    """One camera's detected tracks of the targets ``paths`` (T, P, 3); ``wrong``: (frames, target,
    other) shows target ``other``'s image as ``target``'s in those frames."""
    frames, targets = paths.shape[:2]
    uv = project(camera, paths) + rng.normal(0, 0.1, (frames, targets, 2))
    if wrong is not None:
        rows, target, other = wrong
        uv[rows, target] = project(camera, paths[rows, other])
    names = np.array([f"T{p}" for p in range(targets)])
    return Tracks2D(frame=np.repeat(np.arange(frames), targets), time=np.repeat(times, targets),
                    target=np.tile(names, frames), u=uv[..., 0].ravel(), v=uv[..., 1].ravel(),
                    source=np.full(frames * targets, "detected"))


def test_wrong_blob_in_one_camera_is_dropped_reported_and_written(tmp_path):
    rng = np.random.default_rng(4)
    rig = _rig(rng)
    times = np.arange(120) / 100.0
    centre = THESIS_STRUCTURE.points.mean(axis=0)
    phase = np.arange(4)[None, :, None]
    paths = centre + 10.0 * np.sin(2 * np.pi * 0.8 * times[:, None, None] + phase + np.arange(3))
    wrong = (slice(40, 60), 1, 2)                        # cam3 sees T2 where T1 is, 20 frames
    tracks = [_tracks(rng, truth, paths, times, wrong if c == 2 else None)
              for c, (truth, _) in enumerate(rig)]
    points = reconstruct([cal for _, cal in rig], tracks, ReconstructParams(cutoff_hz=0), camera_names=CAMERAS)
    sample = np.searchsorted(times, points.times)        # base is on the frames' times
    bad = np.zeros(points.dropped.shape[:2], dtype=bool)
    bad[(sample >= 40) & (sample < 60), 1] = True
    assert points.dropped[bad, 2].mean() >= 0.95
    assert points.dropped[~bad].any(axis=-1).mean() <= 0.01
    error = np.linalg.norm(points.points - paths[sample], axis=-1)
    assert np.sqrt(np.mean(error[bad] ** 2)) <= 1.5 * np.sqrt(np.mean(error[~bad] ** 2))
    assert (points.n_cameras[bad & points.dropped[..., 2]] == 3).all()

    stage = StageReport("reconstruct")
    warnings.points(stage, points, THESIS_STRUCTURE, cutoff_hz=0, cameras=CAMERAS)
    assert stage.figures["dropped_rays"]["cam3"]["T1"] >= 19
    assert set(stage.figures["pixel_noise_px"]) == set(CAMERAS)
    assert any(w.startswith("cam3: ray dropped as an outlier in") for w in stage.warnings)
    write_points3d_csv(tmp_path / "points3d.csv", points)
    cells = [line.rsplit(",", 1)[1] for line in (tmp_path / "points3d.csv").read_text().splitlines()[1:]]
    cells = np.array(cells, dtype=object).reshape(points.residual.shape)
    assert set(cells[bad & points.dropped[..., 2]]) == {"cam3"}
    assert set(cells[~points.dropped.any(axis=-1)]) == {""}
    assert np.array_equal(read_points3d_csv(tmp_path / "points3d.csv", CAMERAS).dropped, points.dropped)


def _rolling_tracks(camera, path, frame_times, readout_s, height=1024):
    """Detections of targets on ``path`` (t → (P, 3)) each at its own image row's time, as a rolling shutter
    exposes them: t = frame time + (v(t) - (H - 1) / 2) × readout / H, solved by fixed point."""
    times = np.repeat(frame_times[:, None], path(frame_times[:1]).shape[1], axis=1)  # (F, P)
    for _ in range(8):
        uv = np.stack([project(camera, path(times[:, p])[:, p]) for p in range(times.shape[1])], axis=1)
        times = frame_times[:, None] + (uv[..., 1] - (height - 1) / 2) * readout_s / height
    frames, targets = times.shape
    names = np.array([f"T{p}" for p in range(targets)])
    return Tracks2D(frame=np.repeat(np.arange(frames), targets), time=np.repeat(frame_times, targets),
                    target=np.tile(names, frames), u=uv[..., 0].ravel(), v=uv[..., 1].ravel(),
                    source=np.full(frames * targets, "detected")), times


def test_rolling_shutter_detections_timed_by_their_rows_give_the_global_shutters_accuracy():
    from tracker.stages.shutter import Shutter

    rig = _rig(np.random.default_rng(5))[:2]
    centre = THESIS_STRUCTURE.points.mean(axis=0)
    offsets = np.array([[0, 0, 0], [0, 0, 20.0], [0, 0, -20.0]])  # targets high, middle and low in the image

    def path(t):  # (n,) s → (n, P, 3) cm: 40 cm/s sideways with a sway
        t = np.asarray(t, float)[:, None, None]
        return centre + offsets + np.concatenate([40.0 * t, 5.0 * np.sin(2 * np.pi * t), 0 * t], axis=2)

    frames = [np.arange(100) / 100.0 + 0.0031, np.arange(120) / 120.0 - 0.0043]
    readouts = [0.8 / 100.0, 0.8 / 120.0]
    params = ReconstructParams(cutoff_hz=0)
    errors = {}
    for label, readout in (("global", (0.0, 0.0)), ("rolling", readouts)):
        made = [_rolling_tracks(truth, path, f, r) for (truth, _), f, r in zip(rig, frames, readout)]
        tracks = [t for t, _ in made]
        for shutters in ([Shutter(r, 1024, "given") for r in readout], None):
            points = reconstruct([truth for truth, _ in rig], tracks, params, shutters=shutters)
            error = np.linalg.norm(points.points - path(points.times), axis=-1)
            errors[label, shutters is None] = float(np.sqrt(np.nanmean(error**2)))
            assert np.isfinite(points.points).mean() > 0.95
    # a global shutter: the shutter model changes nothing, exactly
    assert errors["global", True] == errors["global", False]
    # timed by their own rows: as good as a global shutter (cubic matching leaves ~1e-7 cm of either);
    # at their frames' times: off by the motion during ±0.4 frame, ~0.02 cm
    assert errors["global", False] < 1e-6 and errors["rolling", False] < 2 * errors["global", False]
    assert errors["rolling", True] > 0.01
