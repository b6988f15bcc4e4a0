"""End to end: a small standard render through every stage (SPEC §3–§5).

The render's truth is exact, so the bounds below are truths about the whole
chain: lights → control points → DLT → tracking → naming → time matching →
intersection → filtering → angles.
"""

import dataclasses
import logging
import os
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
from tracker.parallel import worker_pool
from tracker.trial import TrialFolder

from tests.tracker.trial.test_output_set import alive, children

DATA_FILES = ("timestamps.csv", "tracks2d.csv", "calibration.json", "points3d.csv", "points3d.c3d", "angles.csv")
FIRST_RUN: dict[str, bytes] = {}  # the data files of the ``processed`` run, as it wrote them

OUTPUTS = ("timestamps.csv", "tracks2d.csv", "calibration.json", "points3d.csv", "points3d.c3d",
           "angles.csv", "report.txt", "trajectories_3d.png", "trajectories_views.png", "angles.png")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    folder = tmp_path_factory.mktemp("render")
    truth = render_trial(standard_trial("small", seed=3), folder / "videos")
    corrections, jca = write_demo_inputs(folder, truth)
    return folder, truth, corrections, jca


@pytest.fixture(scope="module")
def processed(rendered, tmp_path_factory):
    folder, truth, corrections, jca_path = rendered
    out = tmp_path_factory.mktemp("out")
    jca = read_jca_toml(jca_path)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out, corrections=read_corrections(corrections),
                             jca=jca, show_progress=False)
    result = run_process(options, TrialFolder(out))
    FIRST_RUN.update({name: (out / name).read_bytes() for name in DATA_FILES})  # later tests re-run into out
    return out, result, truth, jca, options


def test_every_output_is_written(processed):
    out = processed[0]
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name


def test_3d_error_against_truth(processed):
    out, result, truth, jca, options = processed
    comparison = compare_with_truth(result, truth, options.structure, jca)
    assert comparison.rms_error < 0.1  # cm, inside the control volume; measured 0.03
    assert comparison.coverage >= 0.99
    assert comparison.invented == 0
    assert max(comparison.angle_rms_deg.values()) < 1.5  # degrees, filtered angles


def test_every_frame_is_timed_close_to_truth(processed):
    out, result, truth, _, _ = processed
    timelines = read_timestamps_csv(out / "timestamps.csv")
    for camera in truth.cameras:
        time = timelines[camera.name].time
        assert len(time) == camera.n_frames
        error_ms = 1e3 * (time - camera.frame_times)
        assert np.all(np.isfinite(error_ms))
        assert np.sqrt(np.mean(error_ms**2)) < 0.2 and np.abs(error_ms).max() < 0.5


def test_control_points_are_named_in_calibration_frames(processed):
    out, _, truth, _, _ = processed
    camera = truth.cameras[0]
    tracks = read_tracks2d_csv(out / "tracks2d.csv")[camera.name]
    for m, name in enumerate(truth.structure.names):
        rows = tracks.target == name
        assert rows.sum() == camera.calibration.sum()
        uv = np.column_stack([tracks.u[rows], tracks.v[rows]])
        assert np.abs(uv - camera.control_points_uv[m]).max() < 0.5


def test_targets_seen_by_one_camera_stay_missing_and_are_reported(processed):
    out, result, _, _, _ = processed
    points = read_points3d_csv(out / "points3d.csv")
    missing = ~np.isfinite(points.points[..., 0]) & (points.n_cameras < 2)
    report = (out / "report.txt").read_text()
    if missing.any():
        assert "WARNING" in report and "fewer than two cameras" in report
    assert not np.isfinite(points.points[points.n_cameras < 2]).any()


def test_c3d_reads_back(processed):
    out, result, _, _, _ = processed
    c3d = ezc3d.c3d(str(out / "points3d.c3d"))
    labels = c3d["parameters"]["POINT"]["LABELS"]["value"]
    assert sorted(labels) == sorted(result.points.names)


def test_rerun_with_new_corrections_reuses_the_scans(rendered, processed):
    folder, truth, corrections, jca_path = rendered
    out = processed[0]
    scans = sorted((out / "stages").glob("*.scan.npz"))
    before = {p: p.stat().st_mtime_ns for p in scans}
    camera = truth.cameras[0]
    frame = int(np.flatnonzero(~camera.calibration)[5])
    edited = folder / "corrections2.csv"
    edited.write_text(corrections.read_text() + f"{camera.name},{frame},A,,\n")
    options = dataclasses.replace(processed[4], corrections=read_corrections(edited))
    run_process(options, TrialFolder(out))
    assert {p: p.stat().st_mtime_ns for p in scans} == before
    tracks = read_tracks2d_csv(out / "tracks2d.csv")[camera.name]
    hidden = (tracks.frame == frame) & (tracks.target == "A")
    assert set(tracks.source[hidden]) <= {"predicted"}  # not seen there: at most the tracker's estimate


def test_track_command_writes_one_camera(rendered, tmp_path, capsys):
    _, truth, _, _ = rendered
    code = main(["track", str(truth.video_paths[0]), "--out", str(tmp_path), "--quiet"])
    assert code == 0
    name = truth.cameras[0].name
    stamps = read_timestamps_csv(tmp_path / "timestamps.csv")
    assert list(stamps) == [name] and len(stamps[name].time) == truth.cameras[0].n_frames
    tracks = read_tracks2d_csv(tmp_path / "tracks2d.csv")[name]
    assert {f"CP{i}" for i in range(1, 13)} <= set(tracks.target)
    assert set(tracks.source) <= {"detected", "predicted", "manual"}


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


def _process_cli(videos, out, capsys):
    code = main(["process", *map(str, videos), "--out", str(out), "--quiet"])
    return code, capsys.readouterr().err


def test_videos_sharing_no_time_are_refused(tmp_path, capsys):
    scene = standard_trial("small", seed=4)
    late = dataclasses.replace(scene.cameras[1], calibration_start_s=scene.cameras[1].calibration_start_s + 5.0,
                               motion_start_s=scene.cameras[1].motion_start_s + 5.0)
    truth = render_trial(dataclasses.replace(scene, cameras=(scene.cameras[0], late)), tmp_path / "v")
    code, err = _process_cli(truth.video_paths, tmp_path / "out", capsys)
    assert code == 2 and "share no time" in err and err.count("\n") == 1


def test_unreadable_lights_name_the_video(rendered, tmp_path, capsys):
    _, truth, _, _ = rendered
    dark = tmp_path / "cam2.mkv"

    def black(frame):
        frame[:] = 0
        return frame

    _copy_frames(truth.video_paths[1], dark, paint=black)
    code, err = _process_cli([truth.video_paths[0], dark], tmp_path / "out", capsys)
    assert code == 2 and "cam2.mkv" in err and err.count("\n") == 1


def test_missing_structure_is_a_calibration_error(rendered, tmp_path, capsys):
    _, truth, _, _ = rendered
    videos = []
    for camera, path in zip(truth.cameras, truth.video_paths):
        motion_only = tmp_path / path.name
        first = int(np.flatnonzero(~camera.calibration)[0])
        _copy_frames(path, motion_only, keep=lambda i, first=first: i >= first)
        videos.append(motion_only)
    code, err = _process_cli(videos, tmp_path / "out", capsys)
    assert code == 2 and "calibration" in err and err.count("\n") == 1


def test_unwritable_output_folder(rendered, tmp_path, capsys):
    _, truth, _, _ = rendered
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, err = _process_cli(truth.video_paths, blocker / "out", capsys)
    assert code == 2 and "out" in err and err.count("\n") == 1


def test_dropped_and_duplicated_frames_keep_sync(tmp_path):
    truth = render_trial(standard_trial("small", seed=5, frame_faults=True), tmp_path / "videos")
    corrections, jca_path = write_demo_inputs(tmp_path, truth)
    jca = read_jca_toml(jca_path)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=tmp_path / "out", show_progress=False,
                             corrections=read_corrections(corrections), jca=jca)
    result = run_process(options, TrialFolder(tmp_path / "out"))
    flags = {flag for r in result.camera_results for flag in r.motion.timeline.flag}
    assert {"dropped-before", "duplicate"} <= flags
    comparison = compare_with_truth(result, truth, options.structure, jca)
    assert comparison.rms_error < 0.1 and comparison.coverage >= 0.99 and comparison.invented == 0
    assert "dropped-before" in (tmp_path / "out" / "report.txt").read_text()


def test_three_cameras_name_and_intersect_together(tmp_path):
    """A third camera at another rate and phase joins every target and tightens the 3D."""
    scene = standard_trial("small", seed=6)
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
                             corrections=read_corrections(corrections), jca=jca)
    result = run_process(options, TrialFolder(tmp_path / "out"))
    assert set(result.naming.cameras_per_target.values()) == {3}
    assert (result.points.n_cameras == 3).mean() > 0.5
    comparison = compare_with_truth(result, truth, options.structure, jca)
    assert comparison.rms_error < 0.1 and comparison.coverage >= 0.99 and comparison.invented == 0


def test_separate_calibration_videos_and_cached_rerun_agree(tmp_path, caplog):
    truth = render_trial(standard_trial("small", seed=6, calibration_videos=True), tmp_path / "videos")
    corrections, jca_path = write_demo_inputs(tmp_path, truth)
    out = tmp_path / "out"
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out,
                             calibration_videos=tuple(truth.calibration_video_paths),
                             corrections=read_corrections(corrections), jca=read_jca_toml(jca_path),
                             show_progress=False)
    first = run_process(options, TrialFolder(out))  # scanned, identified and tracked in the workers
    assert len(list((out / "stages").glob("*.calscan.npz"))) == 2
    comparison = compare_with_truth(first, truth, options.structure, options.jca)
    assert comparison.rms_error < 0.05
    written = (out / "points3d.csv").read_bytes()
    second = run_process(options, TrialFolder(out))  # every scan cached: identified and tracked here
    assert (out / "points3d.csv").read_bytes() == written
    caplog.set_level(logging.INFO)
    with worker_pool(1) as pool:  # started workers share the cached cameras
        while not pool.ready():
            time.sleep(0.05)
        third = run_process(options, TrialFolder(out), pool=pool)
    assert (out / "points3d.csv").read_bytes() == written
    reused_in = {r.processName for r in caplog.records if "reusing the scan" in r.getMessage()}
    assert "MainProcess" in reused_in and len(reused_in) == 2  # one camera here, one in the worker
    assert [r.camera for r in third.camera_results] == [r.camera for r in first.camera_results]
    for a, b in zip(first.camera_results, second.camera_results):
        np.testing.assert_array_equal(a.identification.uv, b.identification.uv)
        np.testing.assert_array_equal(a.calibration_frames, b.calibration_frames)


def test_one_lane_or_two_give_the_same_bytes(processed, tmp_path):
    """The run in ``processed`` scanned on two lanes (this process and a worker); here everything runs in one."""
    options = processed[4]
    alone = tmp_path / "alone"
    run_process(dataclasses.replace(options, out=alone, workers=0), TrialFolder(alone))
    for name in DATA_FILES:
        assert (alone / name).read_bytes() == FIRST_RUN[name], name


def test_the_same_command_twice_gives_the_same_bytes(processed, tmp_path):
    import shutil

    out, _, _, _, options = processed
    again = tmp_path / "again"
    shutil.copytree(out, again)  # with the cached scans
    run_process(dataclasses.replace(options, out=again), TrialFolder(again))
    assert {name: (again / name).read_bytes() for name in DATA_FILES} == FIRST_RUN
    assert TrialFolder(again).load_manifest()["run_id"] != TrialFolder(out).load_manifest()["run_id"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_run_signalled_mid_scan_leaves_the_earlier_set_and_no_process(rendered, processed, tmp_path, sig):
    import shutil
    import subprocess
    import sys

    _, truth, corrections, _ = rendered
    out = tmp_path / "out"
    shutil.copytree(processed[0], out)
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
