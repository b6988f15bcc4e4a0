"""TrialFolder and its in-memory twin: same behaviour, whole files, manifest."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from solver.dlt import DLTCamera
from solver.structure import THESIS_STRUCTURE
from tracker.errors import ConfigError, OutputError
from tracker.formats.calibration_json import Calibration, CameraCalibration
from tracker.formats.csv_rows import AnglesTable, Points3DTable, TimestampsTable, Tracks2DTable
from tracker.trial import MemoryTrial, TrialFolder, file_fingerprint


@pytest.fixture(params=["folder", "memory"])
def trial(request, tmp_path):
    return TrialFolder(tmp_path / "out") if request.param == "folder" else MemoryTrial()


def _points() -> Points3DTable:
    rng = np.random.default_rng(7)
    points = rng.uniform(0, 30, (5, 2, 3))
    points[2, 1] = np.nan
    residual = np.where(np.isfinite(points[..., 0]), 0.2, np.nan)
    return Points3DTable(np.arange(5) / 100.0, ("A", "B"), points, residual, np.where(np.isnan(residual), 0, 2))


def test_every_artefact_round_trips(trial):
    stamps = TimestampsTable.for_camera("cam1", [1.0, 1.01, np.nan])
    tracks = Tracks2DTable(["cam1"], [0], [1.0], ["A"], [10.5], [20.25], ["manual"])
    camera = DLTCamera.from_coefficients(np.arange(1.0, 12.0) / 10.0, np.full(12, 0.1))
    calibration = Calibration(THESIS_STRUCTURE, (CameraCalibration("cam1", camera, np.zeros((12, 2)), 5),))
    angles = AnglesTable([0.0, 0.01], [[1, 2, 3], [4, 5, np.nan]])

    assert not trial.timestamps_exists() and not trial.points3d_exists() and not trial.plot_exists("angles")
    trial.save_timestamps(stamps)
    trial.save_timestamps(stamps, camera="cam1")
    trial.save_tracks2d(tracks)
    trial.save_tracks2d(tracks, camera="cam1")
    trial.save_calibration(calibration)
    trial.save_points3d(_points())
    trial.save_angles(angles)
    trial.save_report("cine3d report\nWARNING x\n")
    trial.save_plot("angles", b"\x89PNG fake")
    trial.save_stage_arrays("cam1.detections", {"uv": np.ones((3, 2)), "frame": np.arange(3)})

    assert trial.timestamps_exists() and trial.timestamps_exists("cam1") and not trial.timestamps_exists("cam2")
    assert np.array_equal(trial.load_timestamps().time, stamps.time, equal_nan=True)
    assert trial.load_tracks2d("cam1").source.tolist() == ["manual"]
    assert np.array_equal(trial.load_calibration().dlt[0].coefficients, camera.coefficients)
    back = trial.load_points3d()
    assert back.names == ("A", "B") and np.allclose(back.points, _points().points, equal_nan=True, atol=1e-4)
    assert trial.points3d_c3d_exists()
    assert np.array_equal(trial.load_angles().unfiltered, angles.unfiltered, equal_nan=True)
    assert trial.load_report().splitlines()[1] == "WARNING x"
    assert trial.load_plot("angles.png") == b"\x89PNG fake"
    arrays = trial.load_stage_arrays("cam1.detections")
    assert np.array_equal(arrays["frame"], [0, 1, 2]) and arrays["uv"].shape == (3, 2)
    assert trial.stage_arrays_exists("cam1.detections")


def test_folder_layout(tmp_path):
    trial = TrialFolder(tmp_path / "out")
    trial.save_points3d(_points())
    trial.save_tracks2d(Tracks2DTable(["cam1"], [0], [1.0], ["A"], [1.0], [2.0], ["detected"]), camera="cam1")
    trial.record("scan.cam1", "abc")
    names = sorted(str(p.relative_to(trial.path)) for p in trial.path.rglob("*") if p.is_file())
    assert names == ["points3d.c3d", "points3d.csv", "points3d.trc", "stages/cam1.tracks2d.csv",
                     "stages/manifest.json"]
    assert trial.file_path("tracks2d", "cam1") == trial.path / "stages" / "cam1.tracks2d.csv"
    assert trial.stage_path("cam1.scan.npz") == trial.path / "stages" / "cam1.scan.npz"
    assert json.loads((trial.stages / "manifest.json").read_text())["scan.cam1"]["fingerprint"] == "abc"


def test_manifest_freshness(trial):
    inputs = {"video": {"size": 10, "mtime_ns": 5}, "options": {"threshold": 3}}
    assert not trial.is_fresh("scan.cam1", inputs)
    trial.record("scan.cam1", inputs)
    assert trial.is_fresh("scan.cam1", {"options": {"threshold": 3}, "video": {"mtime_ns": 5, "size": 10}})
    assert not trial.is_fresh("scan.cam1", {**inputs, "options": {"threshold": 4}})
    assert not trial.is_fresh("scan.cam2", inputs)
    trial.record("scan.cam1", "other")
    assert trial.is_fresh("scan.cam1", "other") and not trial.is_fresh("scan.cam1", inputs)
    trial.forget("scan.cam1")
    assert not trial.is_fresh("scan.cam1", "other")


def test_manifest_survives_reopening_and_corruption(tmp_path):
    TrialFolder(tmp_path / "out").record("calibrate", "f1")
    assert TrialFolder(tmp_path / "out").is_fresh("calibrate", "f1")
    (tmp_path / "out" / "stages" / "manifest.json").write_text("{ not json")
    assert not TrialFolder(tmp_path / "out").is_fresh("calibrate", "f1")


def test_file_fingerprint_is_the_content(tmp_path):
    video = tmp_path / "cam1.avi"
    data = bytearray(bytes(range(256)) * 40_000)  # 10 MB: more than one read of the hash
    video.write_bytes(bytes(data))
    first = file_fingerprint(video)
    stat = video.stat()
    copy = tmp_path / "elsewhere.avi"
    copy.write_bytes(bytes(data))
    assert first.startswith("blake2b:") and file_fingerprint(copy) == first  # the content, not the name
    data[5_000_123] ^= 0x04  # one bit in the middle; same size, time stamp restored
    video.write_bytes(bytes(data))
    os.utime(video, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert video.stat().st_size == stat.st_size and video.stat().st_mtime_ns == stat.st_mtime_ns
    assert file_fingerprint(video) != first
    with pytest.raises(ConfigError, match="cannot read"):
        file_fingerprint(tmp_path / "missing.avi")


def test_loading_what_was_never_saved(trial):
    with pytest.raises(ConfigError, match="run the stage that makes it first"):
        trial.load_angles()


def test_unwritable_output_folder(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(OutputError, match="cannot create output folder .*choose an --out folder"):
        TrialFolder(tmp_path / "file" / "out")


def test_memory_trial_keeps_no_files(tmp_path):
    trial = MemoryTrial()
    trial.save_report("hello\n")
    assert trial.files["report.txt"] == b"hello\n"
    assert trial.stage_path("cam1.scan.npz").parent.is_dir()
