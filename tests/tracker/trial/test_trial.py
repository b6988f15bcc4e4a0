"""TrialFolder and its in-memory twin: every artefact, whole files, the scan cache's address."""

from __future__ import annotations

import os

import numpy as np
import pytest

from solver.dlt import DLTCamera
from solver.jca import AnkleAngles
from solver.structure import THESIS_STRUCTURE
from tracker.artefacts import AnglesResult, Points3D, Timeline, Tracks2D
from tracker.errors import ConfigError, OutputError
from tracker.formats.calibration_json import Calibration, CameraCalibration
from tracker.provenance import file_fingerprint, fingerprint
from tracker.trial import FILE_NAMES, MemoryTrial, TrialFolder


@pytest.fixture(params=["folder", "memory"])
def trial(request, tmp_path):
    return TrialFolder(tmp_path / "out") if request.param == "folder" else MemoryTrial()


def _points() -> Points3D:
    rng = np.random.default_rng(7)
    points = rng.uniform(0, 30, (5, 2, 3))
    points[2, 1] = np.nan
    residual = np.where(np.isfinite(points[..., 0]), 0.2, np.nan)
    return Points3D(np.arange(5) / 100.0, ("A", "B"), points, residual, np.where(np.isnan(residual), 0, 2),
                    filtered=points, cutoff_hz=np.full(2, 6.0))


def _timeline(time) -> Timeline:
    n = len(time)
    return Timeline(np.asarray(time, float), np.full(n, 0.9), np.zeros(n, int), np.full(n, "", object),
                    np.arange(n), np.asarray(time, float), np.zeros(n), (), 0.002)


def _tracks() -> Tracks2D:
    return Tracks2D(np.array([0]), np.array([1.0]), np.array(["A"]), np.array([10.5]), np.array([20.25]),
                    np.array(["manual"]))


def test_every_artefact_round_trips(trial):
    camera = DLTCamera.from_coefficients(np.arange(1.0, 12.0) / 10.0, np.full(12, 0.1))
    calibration = Calibration(THESIS_STRUCTURE, (CameraCalibration("cam1", camera, np.zeros((12, 2)), 5),))
    angles = AnglesResult(np.array([0.0, 0.01]), AnkleAngles(*np.array([[1.0, 4], [2, 5], [3, np.nan]])),
                          AnkleAngles(*np.zeros((3, 2))))

    assert not any(trial.exists(name) for name in FILE_NAMES) and not trial.exists("angles.png")
    trial.save_timestamps({"cam1": _timeline([1.0, 1.01, np.nan]), "cam2": _timeline([2.0])})
    trial.save_tracks2d({"cam1": _tracks()})
    trial.save_calibration(calibration)
    trial.save_points3d(_points())
    trial.save_angles(angles)
    trial.save_report("cine3d report\nWARNING x\n")
    trial.save_plot("angles", b"\x89PNG fake")

    assert all(trial.exists(name) for name in FILE_NAMES if name != "manifest") and trial.exists("angles.png")
    with pytest.raises(KeyError, match="neither"):
        trial.exists("angles.pdf")
    stamps = trial.load_timestamps()
    assert list(stamps) == ["cam1", "cam2"] and np.array_equal(stamps["cam1"].time, [1.0, 1.01, np.nan], equal_nan=True)
    assert trial.load_tracks2d()["cam1"].source.tolist() == ["manual"]
    assert np.array_equal(trial.load_calibration().dlt[0].coefficients, camera.coefficients)
    back = trial.load_points3d()
    assert back.names == ("A", "B") and np.allclose(back.points, _points().points, equal_nan=True, atol=1e-4)
    assert np.array_equal(trial.load_angles().unfiltered.medial_lateral, [3, np.nan], equal_nan=True)
    assert trial.load_report().splitlines()[1] == "WARNING x"


def test_folder_layout(tmp_path):
    trial = TrialFolder(tmp_path / "out")
    trial.save_points3d(_points())
    trial.save_tracks2d({"cam1": _tracks()})
    trial.save_plot("trajectories_xy.png", b"png")
    names = sorted(str(p.relative_to(trial.path)) for p in trial.path.rglob("*") if p.is_file())
    assert names == ["points3d.c3d", "points3d.csv", "points3d.trc", "tracks2d.csv", "trajectories_xy.png"]
    assert (trial.path / "stages").is_dir()


def test_one_sample_writes_no_c3d(trial):
    one = _points()
    trial.save_points3d(Points3D(**{**one.__dict__, "times": one.times[:1], "points": one.points[:1],
                                    "residual": one.residual[:1], "n_cameras": one.n_cameras[:1],
                                    "filtered": one.filtered[:1]}))
    assert trial.exists("points3d") and not trial.exists("points3d_c3d") and not trial.exists("points3d_trc")


def test_the_scan_cache_is_addressed_by_content_and_options(tmp_path):
    trial = TrialFolder(tmp_path / "out")
    video = tmp_path / "cam1.avi"
    video.write_bytes(b"frames")
    copy = tmp_path / "renamed.avi"
    copy.write_bytes(b"frames")
    cache = trial.scan_cache("cam1", video, "options")
    assert cache.path == trial.path / "stages" / "cam1.scan.npz" and cache.camera == "cam1"
    assert cache.key == fingerprint(file_fingerprint(video), "options")
    assert trial.scan_cache("cam1", copy, "options").key == cache.key  # the content, not the name
    assert trial.scan_cache("cam1", video, "other options").key != cache.key
    calibration = trial.scan_cache("cam1", video, "options", calibration=True)
    assert calibration.path.name == "cam1.calscan.npz" and calibration.key == cache.key
    known = trial.scan_cache("cam1", tmp_path / "gone.avi", "options", content=file_fingerprint(video))
    assert known.key == cache.key  # a fingerprint known already: the video is not read
    assert not cache.matches()
    with pytest.raises(ConfigError, match="cannot read .*gone.avi"):
        trial.scan_cache("cam1", tmp_path / "gone.avi", "options")


def test_the_tracks_cache_is_keyed_by_everything_a_camera_tracks_from(tmp_path):
    """Any change to a camera's scans, corrections rows, structure, lens or options gives another key."""
    import dataclasses

    from solver.board_lens import BoardLens
    from solver.structure import Structure
    from tracker.camera import TrackParams
    from tracker.formats.scan_npz import ScanCache
    from tracker.tracking import ManualPoint

    trial = TrialFolder(tmp_path / "out")
    scan = ScanCache(tmp_path / "cam1.scan.npz", "cam1", "s" * 64)
    rows = (ManualPoint(40, "A", np.array([100.25, 50.5])),)
    lens = BoardLens(model="pinhole", image_size=(640, 480), fx=500.0, fy=500.0, cx=320.0, cy=240.0,
                     terms=(-0.1, 0.01, 0.0, 0.0, 0.0))

    def key(scans=(scan,), manual=rows, structure=THESIS_STRUCTURE, params=TrackParams(), lens=None):
        return trial.tracks_cache("cam1", scans, manual=manual, structure=structure, params=params, lens=lens).key

    first = key()
    assert trial.tracks_cache("cam1", (scan,), manual=rows, structure=THESIS_STRUCTURE,
                              params=TrackParams()).path == trial.stages / "cam1.tracks.npz"
    assert key(manual=(ManualPoint(40, "A", np.array([100.25, 50.5])),)) == first  # equal values, one key
    nudged = THESIS_STRUCTURE.points.copy()
    nudged[3, 2] = np.nextafter(nudged[3, 2], np.inf)  # one bit: repr would not show it
    others = [
        key(scans=(dataclasses.replace(scan, key="t" * 64),)),
        key(scans=(scan, scan)),
        key(manual=()),
        key(manual=(ManualPoint(40, "A", np.array([100.25, np.nextafter(50.5, 51)])),)),
        key(manual=(ManualPoint(41, "A", np.array([100.25, 50.5])),)),
        key(structure=Structure(THESIS_STRUCTURE.names, nudged)),
        key(params=TrackParams(static_tolerance_px=1.5)),
        key(lens=lens),
        key(lens=dataclasses.replace(lens, terms=(-0.1, 0.02, 0.0, 0.0, 0.0))),
    ]
    assert len({first, *others}) == len(others) + 1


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
    with pytest.raises(ConfigError, match="angles.csv.*to make it first"):
        trial.load_angles()


def test_unwritable_output_folder(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(OutputError, match="cannot create output folder .*choose an --out folder"):
        TrialFolder(tmp_path / "file" / "out")


def test_memory_trial_keeps_its_files_in_memory_and_its_scan_cache_on_disk():
    trial = MemoryTrial()
    trial.save_report("hello\n")
    assert trial.files == {"report.txt": b"hello\n"}
    cache = trial.scan_cache("cam1", "unused.avi", "options", content="blake2b:0")
    assert cache.path.parent.is_dir() and not cache.path.exists()
