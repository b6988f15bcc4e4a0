"""What a run writes from its results: the files' rows, and the plots drawn after the tables."""

from __future__ import annotations

import csv
import io
import pickle
from types import SimpleNamespace

import numpy as np
import pytest

from solver.dlt import project
from solver.structure import THESIS_STRUCTURE
from tracker.camera import TrackParams, identify_camera, track_camera
from tracker.pipeline import outputs
from tracker.stages.naming import rename_tracks
from tracker.trial import MemoryTrial

from tests.tracker.camera_scene import MOVING, RATE, STILL, camera, scan_of, target_uv


@pytest.fixture(scope="module")
def result():
    """One camera's finished 2D part on the hand-made scan (:mod:`tests.tracker.camera_scene`)."""
    scan = scan_of(project(camera(), THESIS_STRUCTURE.points), np.random.default_rng(5))
    calibrated = identify_camera(scan, None, THESIS_STRUCTURE, [], TrackParams())
    return track_camera(scan, calibrated, THESIS_STRUCTURE, [], TrackParams())


def _rows(trial: MemoryTrial, name: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(trial.files[name].decode())))


def test_timestamps_hold_every_frame_of_the_motion_video_with_its_time(result):
    trial = MemoryTrial()
    outputs.write_2d(trial, [result], [result.tracks], THESIS_STRUCTURE)
    rows = _rows(trial, "timestamps.csv")
    assert [int(r["frame"]) for r in rows] == list(range(STILL + MOVING))
    assert {r["camera"] for r in rows} == {"cam1"} and {r["flag"] for r in rows} == {""}
    np.testing.assert_allclose([float(r["time"]) for r in rows], np.arange(STILL + MOVING) / RATE, atol=1e-6)


def test_tracks2d_holds_the_control_points_then_the_named_targets(result):
    trial = MemoryTrial()
    named = rename_tracks(result.tracks, {name: "heel" for name in result.tracks.targets})
    outputs.write_2d(trial, [result], [named], THESIS_STRUCTURE)
    rows = _rows(trial, "tracks2d.csv")
    control = [r for r in rows if r["target"] in THESIS_STRUCTURE.names]
    assert len(control) == STILL * len(THESIS_STRUCTURE.names)
    assert {int(r["frame"]) for r in control} == set(range(STILL))
    assert rows[:len(control)] == control  # the control points first
    marker = [r for r in rows[len(control):] if r["source"] == "detected"]
    assert {r["target"] for r in rows[len(control):]} == {"heel"} and len(marker) == MOVING
    for r in marker:
        np.testing.assert_allclose([float(r["u"]), float(r["v"])], target_uv(int(r["frame"])), atol=1e-3)


def test_no_samples_no_trajectory_plot_and_a_job_a_worker_can_be_handed():
    empty = SimpleNamespace(points=SimpleNamespace(times=np.zeros(0)), angles=None)
    assert outputs.plot_jobs(empty, THESIS_STRUCTURE) == []
    points = SimpleNamespace(times=np.arange(3) / RATE, names=("heel",), filtered=np.zeros((3, 1, 3)))
    jobs = outputs.plot_jobs(SimpleNamespace(points=points, angles=None), THESIS_STRUCTURE)
    assert len(jobs) == 1  # no angles: the trajectories only
    copy = pickle.loads(pickle.dumps(jobs[0]))  # what a worker is handed
    assert copy.func is jobs[0].func and copy.args[1] == ("heel",)
    np.testing.assert_array_equal(copy.args[0], points.times)


def test_the_plots_are_drawn_after_the_tables_and_saved_as_they_return(result, monkeypatch):
    trial, order = MemoryTrial(), []
    run = SimpleNamespace(camera_results=(result,), cameras=("cam1",), points="points", angles=None,
                          report=SimpleNamespace(render=lambda header: "report\n"))
    for name in ("write_2d", "_calibration"):
        monkeypatch.setattr(outputs, name, lambda *a, name=name: order.append(name))
    monkeypatch.setattr(trial, "save_calibration", lambda value: None)
    monkeypatch.setattr(trial, "save_points3d", lambda value, unit: order.append("save_points3d"))

    def draw(name):
        order.append(name)
        return {name: b"\x89PNG " + name.encode()}

    options = SimpleNamespace(structure=THESIS_STRUCTURE, videos=("cam1.avi",))
    outputs.write_all(trial, run, [result.tracks], options, plots=[lambda: draw("a"), lambda: draw("b")])
    assert order == ["write_2d", "_calibration", "save_points3d", "a", "b"]
    assert trial.files["a.png"] == b"\x89PNG a" and trial.files["b.png"] == b"\x89PNG b"
    assert trial.files["report.txt"] == b"report\n"
