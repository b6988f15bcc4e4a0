"""Damaged frames: missing in the scan, flagged in timestamps.csv and the report, suspect 3D samples named."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tracker.render import render_trial, standard_trial
from tracker.stages.damage import damaged_warnings, suspect_3d_warnings, suspect_samples, untimed_warnings
from tracker.scan import scan_video
from tracker.artefacts import Tracks2D

from tests.tracker.test_video import _jpeg_spans


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    folder = tmp_path_factory.mktemp("render")
    truth = render_trial(standard_trial("small", seed=5, codec="MJPG"), folder, show_progress=False)
    return truth.video_paths[0], scan_video(truth.video_paths[0], "cam1")


def test_an_undecodable_frame_is_a_missing_frame_and_the_scan_goes_on(video, tmp_path):
    video, clean = video
    damaged = tmp_path / video.name
    data = bytearray(video.read_bytes())
    spans = _jpeg_spans(bytes(data))
    data[spans[30][0] : spans[30][0] + 4] = bytes(4)
    damaged.write_bytes(bytes(data))
    scan = scan_video(damaged, "cam1")
    assert scan.n_frames == clean.n_frames == len(spans)
    assert scan.timeline.flag[30] == "damaged" and scan.timeline.confidence[30] == 0
    assert len(scan.frame_uv(30)) == 0 and len(clean.frame_uv(30)) > 0
    for f in (29, 31):
        np.testing.assert_array_equal(scan.frame_uv(f), clean.frame_uv(f))
    np.testing.assert_allclose(scan.timeline.time, clean.timeline.time, atol=1e-9)  # its time from its neighbours
    (line,) = damaged_warnings([scan])
    assert line.startswith(f"cam1: 1 frame(s) of {damaged} cannot be decoded") and "frames 30)" in line


def _points(times, names):
    points = np.zeros((len(times), len(names), 3))
    return SimpleNamespace(times=np.asarray(times), names=tuple(names), points=points)


def test_3d_samples_near_a_suspect_detection_are_named():
    frames = np.arange(10)
    flag = np.array([""] * 10, dtype=object)
    flag[4] = "misread"
    timeline = SimpleNamespace(flag=flag.astype(str), time=frames * 0.01)
    tracks = Tracks2D(np.r_[frames, frames], np.r_[frames, frames] * 0.01, np.array(["A"] * 10 + ["B"] * 10),
                      np.zeros(20), np.zeros(20), np.array(["detected"] * 10 + ["detected"] * 4 + ["predicted"]
                                                           + ["detected"] * 5))
    points = _points(np.arange(20) * 0.005 + 0.001, ["A", "B"])
    suspect = suspect_samples(points, tracks, timeline, 0.01)
    # A's detection at 0.04 s touches the samples within two frame intervals; B was only predicted there.
    np.testing.assert_array_equal(np.flatnonzero(suspect[:, 0]), np.arange(4, 12))  # 0.021–0.056 s
    assert not suspect[:, 1].any()
    result = SimpleNamespace(camera="cam1", motion=SimpleNamespace(timeline=timeline))
    (line,) = suspect_3d_warnings(points, [result], [tracks])
    assert line.startswith("cam1: 8 3D sample(s) of A at 0.021–0.056 s use detections in frames whose image")


def test_frames_without_a_time_are_named():
    time = np.r_[np.arange(8) * 0.01, [np.nan] * 3, 5 + np.arange(5) * 0.01]
    scan = SimpleNamespace(camera="cam1", path="cam1.avi", timeline=SimpleNamespace(time=time))
    (line,) = untimed_warnings([scan])
    assert line.startswith("cam1: 3 frame(s) of cam1.avi have no time (frames 8, 9, 10)")
    assert untimed_warnings([SimpleNamespace(camera="c", path="p", timeline=SimpleNamespace(time=np.zeros(3)))]) == []
