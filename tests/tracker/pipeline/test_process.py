"""End to end: a small standard render through every stage (SPEC §3–§5).

The render's truth is exact, so the bounds below are truths about the whole
chain: lights → control points → DLT → tracking → naming → time matching →
intersection → filtering → angles.
"""

import dataclasses
import os
import shutil
import signal
import time
from pathlib import Path

import cv2
import ezc3d
import numpy as np
import pytest

from tracker.cli import main
from tracker.formats.points3d_csv import read_points3d_csv
from tracker.formats.timestamps_csv import read_timestamps_csv
from tracker.formats.tracks2d_csv import read_tracks2d_csv
from tracker.render import PinholeCamera, look_at, render_trial, standard_trial
from tracker.pipeline.demo import compare_with_truth, write_demo_inputs
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.process import run_process
from tracker.corrections import read_corrections
from tracker.formats.jca_toml import read_jca_toml
from tracker.trial import TrialFolder

from tests.conftest import DATA_FILES
from tests.tracker.trial.test_output_set import alive, children

OUTPUTS = DATA_FILES + ("report.txt", "trajectories_3d.png", "trajectories_views.png", "angles.png")


@pytest.fixture(scope="module")
def processed(standard_processed):
    """The session's processed standard render (:func:`tests.conftest.standard_processed`); read-only."""
    return standard_processed


def _copy(trial, folder: Path) -> Path:
    """A copy of the processed output folder (its cached scans too) that a test may re-run into."""
    shutil.copytree(trial.out, folder)
    return folder


def test_track_command_writes_one_camera(standard_render, tmp_path):
    """First in the file: it needs the session's render only, not its run (the next test pays for that)."""
    truth = standard_render
    code = main(["track", str(truth.video_paths[0]), "--out", str(tmp_path), "--quiet"])
    assert code == 0
    name = truth.cameras[0].name
    stamps = read_timestamps_csv(tmp_path / "timestamps.csv")
    assert list(stamps) == [name] and len(stamps[name].time) == truth.cameras[0].n_frames
    tracks = read_tracks2d_csv(tmp_path / "tracks2d.csv")[name]
    assert {f"CP{i}" for i in range(1, 13)} <= set(tracks.target)
    assert set(tracks.source) <= {"detected", "predicted", "manual"}


def test_every_output_is_written(processed):
    out = processed.out
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name


def test_3d_error_against_truth(processed):
    comparison = compare_with_truth(processed.result, processed.truth, processed.options.structure,
                                    processed.options.jca)
    assert comparison.rms_error < 0.1  # cm, inside the control volume; measured 0.03
    assert comparison.coverage >= 0.99
    assert comparison.invented == 0
    assert max(comparison.angle_rms_deg.values()) < 1.5  # degrees, filtered angles


def test_every_frame_is_timed_close_to_truth(processed):
    timelines = read_timestamps_csv(processed.out / "timestamps.csv")
    for camera in processed.truth.cameras:
        time = timelines[camera.name].time
        assert len(time) == camera.n_frames
        error_ms = 1e3 * (time - camera.frame_times)
        assert np.all(np.isfinite(error_ms))
        assert np.sqrt(np.mean(error_ms**2)) < 0.2 and np.abs(error_ms).max() < 0.5


def test_control_points_are_named_in_calibration_frames(processed):
    truth = processed.truth
    camera = truth.cameras[0]
    tracks = read_tracks2d_csv(processed.out / "tracks2d.csv")[camera.name]
    for m, name in enumerate(truth.structure.names):
        rows = tracks.target == name
        assert rows.sum() == camera.calibration.sum()
        uv = np.column_stack([tracks.u[rows], tracks.v[rows]])
        assert np.abs(uv - camera.control_points_uv[m]).max() < 0.5


def test_targets_seen_by_one_camera_stay_missing_and_are_reported(processed):
    """Camera 2 cannot see E for 0.05 s mid-motion: no 3D there, and report.txt says so."""
    truth = processed.truth
    points = read_points3d_csv(processed.out / "points3d.csv")
    assert not np.isfinite(points.points[points.n_cameras < 2]).any()  # nothing invented from one camera
    e = points.names.index("E")
    missing = ~np.isfinite(points.points[:, e, 0])
    assert missing.any()
    cam2 = truth.cameras[1]
    hidden = cam2.frame_times[~cam2.visible[:, truth.target_names.index("E")]]
    assert hidden.size
    interval = 1.0 / min(c.rate_hz for c in truth.cameras)  # the slowest camera's frame interval, s
    gone = points.times[missing]  # within the hidden span, give or take a frame either side
    assert gone.min() >= hidden.min() - interval and gone.max() <= hidden.max() + interval
    warnings = [line for line in (processed.out / "report.txt").read_text().splitlines()
                if line.startswith("WARNING") and "target E" in line]
    assert any("fewer than two cameras" in line for line in warnings)


def test_c3d_reads_back(processed):
    """points3d.c3d holds points3d.csv's trajectories, in mm, at its rate, missing samples as NaN."""
    c3d = ezc3d.c3d(str(processed.out / "points3d.c3d"))
    labels = c3d["parameters"]["POINT"]["LABELS"]["value"]
    points = read_points3d_csv(processed.out / "points3d.csv")
    assert labels == list(points.names) and sorted(labels) == sorted(processed.result.points.names)
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    assert c3d["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(1 / np.diff(points.times).mean())
    xyz = np.moveaxis(c3d["data"]["points"][:3], (0, 1, 2), (2, 1, 0))  # (T, P, 3), mm
    np.testing.assert_array_equal(np.isnan(xyz), np.isnan(points.points))
    np.testing.assert_allclose(xyz, 10.0 * points.points, atol=1e-3, equal_nan=True)  # the CSV's 4 decimals, cm


def test_rerun_with_new_corrections_reuses_the_scans_and_the_other_cameras_tracks(processed, tmp_path):
    """One camera's corrections edited: no scan is made again, that camera is tracked again, the other's
    tracks are loaded; the bytes are those of a run that identifies and tracks every camera."""
    out = _copy(processed, tmp_path / "out")
    scans = sorted((out / "stages").glob("*.scan.npz"))
    assert len(scans) == 2
    before = {p.name: p.stat().st_mtime_ns for p in (out / "stages").glob("*.npz")}
    camera, other = processed.truth.cameras[0], processed.truth.cameras[1]
    frame = int(np.flatnonzero(~camera.calibration)[5])
    edited = tmp_path / "corrections2.csv"
    edited.write_text(processed.corrections.read_text() + f"{camera.name},{frame},A,,\n")
    options = dataclasses.replace(processed.options, out=out, corrections=read_corrections(edited), workers=0)
    run_process(options, TrialFolder(out))
    after = {p.name: p.stat().st_mtime_ns for p in (out / "stages").glob("*.npz")}
    assert {p.name: after[p.name] for p in scans} == {p.name: before[p.name] for p in scans}
    assert after[f"{other.name}.tracks.npz"] == before[f"{other.name}.tracks.npz"]  # loaded
    assert after[f"{camera.name}.tracks.npz"] != before[f"{camera.name}.tracks.npz"]  # tracked again
    assert after["calibration.npz"] == before["calibration.npz"]  # the same control points: loaded
    tracks = read_tracks2d_csv(out / "tracks2d.csv")[camera.name]
    hidden = (tracks.frame == frame) & (tracks.target == "A")
    assert set(tracks.source[hidden]) <= {"predicted"}  # not seen there: at most the tracker's estimate
    before_edit = read_tracks2d_csv(processed.out / "tracks2d.csv")[camera.name]
    was = (before_edit.frame == frame) & (before_edit.target == "A")
    assert set(before_edit.source[was]) == {"detected"}  # the correction changed it
    fresh = _copy(processed, tmp_path / "fresh")
    for path in (fresh / "stages").glob("*.tracks.npz"):
        path.unlink()  # every camera identified and tracked (from the same cached scans)
    run_process(dataclasses.replace(options, out=fresh), TrialFolder(fresh))
    for name in DATA_FILES:
        assert (out / name).read_bytes() == (fresh / name).read_bytes(), name


def _copy_frames(source: Path, target: Path, keep=lambda i: True, paint=None):
    """Re-encode a video (FFV1), keeping some frames and painting over others."""
    capture = cv2.VideoCapture(str(source))
    writer = None
    index = 0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        if keep(index):
            if paint is not None:
                frame = paint(frame)
            if writer is None:
                h, w = frame.shape[:2]
                writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*"FFV1"), 100, (w, h))
            writer.write(frame)
        index += 1
    writer.release()


def _process_cli(videos, out, capsys, *options):
    code = main(["process", *map(str, videos), "--out", str(out), "--quiet", *options])
    return code, capsys.readouterr().err


def test_videos_sharing_no_time_are_refused(tmp_path, capsys):
    scene = standard_trial("small", seed=4, motion_seconds=0.1)  # refused after the scans: short
    late = dataclasses.replace(scene.cameras[1], calibration_start_s=scene.cameras[1].calibration_start_s + 5.0,
                               motion_start_s=scene.cameras[1].motion_start_s + 5.0)
    truth = render_trial(dataclasses.replace(scene, cameras=(scene.cameras[0], late)), tmp_path / "v")
    code, err = _process_cli(truth.video_paths, tmp_path / "out", capsys, "--workers", "0")  # checked after the scans
    assert code == 2 and err.count("\n") == 1
    assert "share no time" in err and "cam1" in err and "cam2" in err


def test_unreadable_lights_name_the_video(separate_render, tmp_path, capsys):
    truth = separate_render[0]
    dark = tmp_path / "cam2.mkv"

    def black(frame):
        frame[:] = 0
        return frame

    _copy_frames(truth.video_paths[1], dark, paint=black)
    code, err = _process_cli([truth.video_paths[0], dark], tmp_path / "out", capsys, "--workers", "0")  # lanes are not the point
    assert code == 2 and err.count("\n") == 1
    assert f"{dark}: frame 0: no 4 x 10 timing-light lamp grid" in err and "check the panel is in view" in err


def test_missing_structure_is_a_calibration_error(separate_render, tmp_path, capsys):
    """Motion videos without the calibration sequence (it went to the separate videos), given alone."""
    truth = separate_render[0]
    code, err = _process_cli(truth.video_paths, tmp_path / "out", capsys, "--workers", "0")  # refused after the scans
    assert code == 2 and err.count("\n") == 1
    assert "calibration structure was not seen standing still" in err and "--calibration-videos" in err
    assert str(truth.video_paths[0]) in err or str(truth.video_paths[1]) in err


def test_unwritable_output_folder(short_videos, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    before = sorted(tmp_path.iterdir())
    code, err = _process_cli(short_videos, blocker / "out", capsys)
    assert code == 2 and err.count("\n") == 1
    # names the folder, says why and what to do
    assert f"output folder {blocker / 'out'}: " in err and "choose an --out folder you can write" in err
    assert sorted(tmp_path.iterdir()) == before and blocker.read_text() == "not a folder"  # nothing written


def test_dropped_and_duplicated_frames_keep_sync(tmp_path):
    truth = render_trial(standard_trial("small", seed=5, frame_faults=True, motion_seconds=0.25), tmp_path / "videos")
    corrections, jca_path = write_demo_inputs(tmp_path, truth)
    jca = read_jca_toml(jca_path)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=tmp_path / "out", show_progress=False,
                             corrections=read_corrections(corrections), jca=jca, workers=0)
    result = run_process(options, TrialFolder(tmp_path / "out"))
    flags = {flag for r in result.camera_results for flag in r.motion.timeline.flag}
    assert {"dropped-before", "duplicate"} <= flags
    comparison = compare_with_truth(result, truth, options.structure, jca)
    assert comparison.rms_error < 0.1 and comparison.coverage >= 0.99 and comparison.invented == 0
    assert "dropped-before" in (tmp_path / "out" / "report.txt").read_text()


def test_three_cameras_name_and_intersect_together(tmp_path):
    """A third camera at another rate and phase joins every target and tightens the 3D."""
    scene = standard_trial("small", seed=6, motion_seconds=0.25)
    first = scene.cameras[0]
    aim = scene.structure.points.mean(axis=0)
    azimuth, elevation = np.deg2rad(160.0), np.deg2rad(20.0)
    centre = aim + 280.0 * np.array([np.cos(elevation) * np.cos(azimuth),
                                     np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    model = PinholeCamera(principal_distance_px=first.model.principal_distance_px,
                          principal_point=first.model.principal_point, rotation=look_at(centre, aim), centre=centre)
    third = dataclasses.replace(first, name="cam3", model=model, rate_hz=110.0, distractors=np.empty((0, 4)),
                                calibration_start_s=first.calibration_start_s + 0.0031,
                                motion_start_s=first.motion_start_s + 0.0043)
    truth = render_trial(dataclasses.replace(scene, cameras=scene.cameras + (third,)), tmp_path / "videos")
    corrections, jca_path = write_demo_inputs(tmp_path, truth)
    jca = read_jca_toml(jca_path)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=tmp_path / "out", show_progress=False,
                             corrections=read_corrections(corrections), jca=jca, workers=0)
    result = run_process(options, TrialFolder(tmp_path / "out"))
    assert set(result.naming.cameras_per_target.values()) == {3}
    assert (result.points.n_cameras == 3).mean() > 0.5
    comparison = compare_with_truth(result, truth, options.structure, jca)
    assert comparison.rms_error < 0.1 and comparison.coverage >= 0.99 and comparison.invented == 0


@pytest.fixture(scope="module")
def separate_render(tmp_path_factory):
    """A render whose calibration sequences are separate videos: ``(truth, corrections, jca)`` (0.25 s of motion)."""
    folder = tmp_path_factory.mktemp("separate")
    truth = render_trial(standard_trial("small", seed=6, calibration_videos=True, motion_seconds=0.25),
                         folder / "videos")
    return truth, *write_demo_inputs(folder, truth)


@pytest.fixture(scope="module")
def separate_calibration(separate_render, tmp_path_factory):
    """:func:`separate_render` processed once with its calibration videos: ``(truth, options, result)``."""
    truth, corrections, jca = separate_render
    out = tmp_path_factory.mktemp("separate-out")
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out,
                             calibration_videos=tuple(truth.calibration_video_paths),
                             corrections=read_corrections(corrections), jca=read_jca_toml(jca),
                             show_progress=False, workers=0)  # in one process: the lanes are not the point here
    return truth, options, run_process(options, TrialFolder(out))


def test_separate_calibration_videos_calibrate_the_cameras(separate_calibration):
    truth, options, result = separate_calibration
    stages = options.out / "stages"
    assert len(list(stages.glob("*.calscan.npz"))) == 2 and len(list(stages.glob("*.scan.npz"))) == 2
    for camera, outcome in zip(truth.cameras, result.camera_results):
        uv = outcome.identification.uv  # (12, 2) the control points where this camera saw them, px
        assert np.abs(uv - camera.control_points_uv).max() < 0.5
    comparison = compare_with_truth(result, truth, options.structure, options.jca)
    assert comparison.rms_error < 0.05 and comparison.coverage >= 0.99 and comparison.invented == 0


def test_a_rerun_from_cached_scans_gives_the_same_outputs(separate_calibration, tmp_path):
    """Every scan cached (motion and calibration videos): none is made again and every output is the same."""
    truth, options, first = separate_calibration
    out = shutil.copytree(options.out, tmp_path / "out")
    scans = {p: p.stat().st_mtime_ns for p in (out / "stages").glob("*scan.npz")}
    assert len(scans) == 4
    second = run_process(dataclasses.replace(options, out=out, workers=0), TrialFolder(out))
    assert {p: p.stat().st_mtime_ns for p in scans} == scans  # read back, not scanned and written again
    for name in DATA_FILES:
        assert (out / name).read_bytes() == (options.out / name).read_bytes(), name
    for a, b in zip(first.camera_results, second.camera_results, strict=True):
        assert a.camera == b.camera
        np.testing.assert_array_equal(a.identification.uv, b.identification.uv)
        np.testing.assert_array_equal(a.calibration_frames, b.calibration_frames)


def test_one_lane_or_two_give_the_same_bytes(processed, tmp_path):
    """The shared run scanned on two lanes (this process and a worker); here everything runs in one."""
    alone = tmp_path / "alone"
    run_process(dataclasses.replace(processed.options, out=alone, workers=0), TrialFolder(alone))
    for name in DATA_FILES:
        assert (alone / name).read_bytes() == processed.data[name], name


def test_the_same_command_twice_gives_the_same_bytes(processed, tmp_path):
    """Run again on the cached scans: the same bytes under a new run id.

    In one process: that the lanes do not change the bytes is
    :func:`test_one_lane_or_two_give_the_same_bytes`.
    """
    again = _copy(processed, tmp_path / "again")  # with the cached scans and tracks
    cached = {p: p.stat().st_mtime_ns for p in (again / "stages").glob("*.npz")}
    assert len(cached) == 5  # each camera's scan and tracks, the calibration
    run_process(dataclasses.replace(processed.options, out=again, workers=0), TrialFolder(again))
    assert {p: p.stat().st_mtime_ns for p in (again / "stages").glob("*.npz")} == cached  # loaded, not made again
    assert {name: (again / name).read_bytes() for name in DATA_FILES} == processed.data
    assert TrialFolder(again).load_manifest()["run_id"] != TrialFolder(processed.out).load_manifest()["run_id"]


def test_a_rerun_with_every_camera_cached_runs_in_this_process_only(processed, tmp_path, monkeypatch):
    """``cine3d process`` again on a folder whose scans and tracks are all cached: no worker is started."""
    from tracker.pipeline import commands, process
    from tracker.pipeline.pool import camera_pool

    asked = []

    def pool(n_cameras, workers=None):
        asked.append(n_cameras)
        return camera_pool(n_cameras, workers)

    monkeypatch.setattr(commands, "camera_pool", pool)
    monkeypatch.setattr(process, "camera_pool", pool)
    out = _copy(processed, tmp_path / "out")
    videos = [str(v) for v in processed.truth.video_paths]
    command = ["process", *videos, "--out", str(out), "--corrections", str(processed.corrections),
               "--jca", str(processed.jca), "--quiet"]
    assert main(command) == 0
    assert asked == [0]  # asked for no worker: every camera's tracks were cached
    assert {name: (out / name).read_bytes() for name in DATA_FILES} == processed.data


def test_loading_a_cameras_cached_tracks_imports_neither_the_linker_nor_the_search(processed):
    """filterpy, scipy.stats (the linker), the identification search and blob detection stay unimported."""
    import subprocess
    import sys

    name = processed.truth.cameras[0].name
    code = (
        "import sys\n"
        "import tracker.pipeline.commands, tracker.pipeline.options, tracker.pipeline.cameras\n"
        "from tracker.formats.stage_npz import load_stage\n"
        "from tracker.formats.scan_npz import CacheMiss\n"
        f"try:\n    load_stage({str(processed.out / 'stages' / (name + '.tracks.npz'))!r}, name={name!r}, key='')\n"
        "except CacheMiss as miss:\n    assert 'changed' in str(miss), miss\n"
        "heavy = ('filterpy', 'scipy.stats', 'tracker.tracking.linker', 'tracker.identify.identify', "
        "'tracker.blobs.detect', 'tracker.scan')\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path(__file__).parents[3])
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_run_signalled_mid_scan_leaves_the_earlier_set_and_no_process(processed, tmp_path, sig):
    import subprocess
    import sys

    truth, corrections = processed.truth, processed.corrections
    out = _copy(processed, tmp_path / "out")
    shutil.rmtree(out / "stages")  # so that the run decodes
    before = {name: (out / name).read_bytes() for name in DATA_FILES}  # whatever set is there
    root = Path(__file__).resolve().parents[3]
    child = subprocess.Popen(
        [sys.executable, "-m", "tracker.cli", "process", *map(str, truth.video_paths), "--out", str(out),
         "--corrections", str(corrections)],
        cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, stderr=subprocess.DEVNULL)
    try:
        # Mid-scan: the workers are up, the staging folder is there, no scan is cached yet.
        deadline = time.monotonic() + 60
        while not (len(children(child.pid)) >= 2 and (tmp_path / ".out.cine3d-new").is_dir()):
            assert time.monotonic() < deadline and child.poll() is None, "the run never started scanning"
            time.sleep(0.02)
        assert not list((out / "stages").glob("*.scan.npz"))
        workers = children(child.pid)
        os.kill(child.pid, sig)
        code = child.wait(timeout=60)
    finally:
        child.kill()
    assert code == (-9 if sig == signal.SIGKILL else 130)
    deadline = time.monotonic() + 10
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(w) for w in workers)
    TrialFolder(out)  # what the next start does: recovers, if anything is left to recover
    assert {name: (out / name).read_bytes() for name in DATA_FILES} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.cine3d-lock", "out"]
