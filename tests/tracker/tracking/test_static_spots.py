"""Static background (tracker.tracking.static_spots) against exact synthetic detections, and in the tracking input."""

from types import SimpleNamespace

import numpy as np
import pytest

from tracker.tracking import StaticParams, at_static_spots, static_spots
from tracker.errors import ConfigError
from tracker.artefacts import Scan
from tracker.camera import TrackParams, track_targets
from tracker.tracking import ManualPoint

RATE = 100.0
CLUTTER = np.array([[40.2, 30.7], [200.5, 60.1], [120.9, 180.4], [260.3, 200.8], [80.6, 220.2]])


def marker_path(n, pause=slice(100, 130), ramp=15):
    """A marker sweeping to and fro across the view that slows down, stands still for the ``pause``
    frames and speeds up again (over ``ramp`` frames each way): (n, 2) px."""
    speed = np.ones(n)
    speed[pause] = 0.0
    ease = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, ramp))  # 0 .. 1
    speed[pause.start - ramp : pause.start] = ease[::-1]
    speed[pause.stop : pause.stop + ramp] = ease
    tau = np.cumsum(speed) / RATE
    return np.stack([150.3 + 90 * np.sin(2 * np.pi * 0.4 * tau), 120.6 + 40 * np.sin(2 * np.pi * 0.6 * tau)], axis=1)


def detections(n=300, seed=0, presence=0.7, pause=slice(100, 130)):
    """Per frame: flickering clutter at fixed places (jitter 0.1 px) and one moving marker that pauses."""
    rng = np.random.default_rng(seed)
    marker = marker_path(n, pause)
    frames = []
    for k in range(n):
        seen = rng.random(len(CLUTTER)) < presence
        clutter = CLUTTER[seen] + rng.normal(0, 0.1, (seen.sum(), 2))
        frames.append(np.vstack([clutter, marker[k] + rng.normal(0, 0.05, 2)]))
    return frames, marker, np.arange(n) / RATE


@pytest.mark.parametrize("presence", [0.7, 0.5])
def test_flickering_clutter_is_static_and_a_pausing_marker_is_not(presence):
    frames, marker, times = detections(presence=presence)
    spots = static_spots(frames, times)
    assert spots.shape == (len(CLUTTER), 2)
    d = np.hypot(*(spots[:, None, :] - CLUTTER[None]).transpose(2, 0, 1))
    assert d.min(axis=0).max() < 0.1  # every clutter place found, within 0.1 px
    flags = at_static_spots(frames, spots, StaticParams().radius_px)
    for uv, flag, m in zip(frames, flags, marker):
        is_marker = np.hypot(*(uv - m).T) < 0.5
        assert not flag[is_marker].any() or np.hypot(*(spots - m).T).min() < 1.0  # only where it crosses a spot
        assert flag[~is_marker].all()


def test_a_long_pause_is_kept_and_a_short_trial_has_no_static_spots():
    frames, marker, times = detections(pause=slice(100, 220))  # still for 40 % of the trial
    spots = static_spots(frames, times)
    assert spots.shape == (len(CLUTTER), 2)
    assert np.hypot(*(spots - marker[150]).T).min() > 5
    short, _, short_times = detections(n=80, pause=slice(30, 50))  # 0.8 s: shorter than min_seconds
    assert static_spots(short, short_times).shape == (0, 2)


def test_a_spot_where_a_person_placed_a_target_is_not_static():
    frames, _, times = detections()
    spots = static_spots(frames, times, keep_near=CLUTTER[:1] + 0.5)
    assert len(spots) == len(CLUTTER) - 1
    assert np.hypot(*(spots - CLUTTER[0]).T).min() > 5


@pytest.mark.parametrize("kwargs", [{"radius_px": 0}, {"min_span": 1.5}, {"bins": 2.5}, {"min_seconds": np.nan}])
def test_bad_params_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        StaticParams(**kwargs)


def scan_of(frames, times):
    """A Scan holding these detections (sizes all alike), enough for track_targets."""
    counts = [len(f) for f in frames]
    uv = np.vstack(frames)
    return Scan(
        camera="cam1", path="cam1.mkv", shape=(256, 320), panel_corners=np.zeros((4, 2)),
        timeline=SimpleNamespace(time=np.asarray(times)),
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        uv=uv, diameter=np.full(len(uv), 5.0), peak=np.full(len(uv), 100.0),
    )


def test_tracking_input_drops_the_room_and_keeps_the_calibration_frames():
    rng = np.random.default_rng(3)
    motion, marker, _ = detections(presence=1.0)
    still = [CLUTTER + rng.normal(0, 0.1, CLUTTER.shape) for _ in range(8)]  # calibration: everything still
    frames = still + motion
    times = np.arange(len(frames)) / RATE
    scan = scan_of(frames, times)
    motion_frames = np.arange(len(still), len(frames))
    tracks = track_targets(scan, motion_frames, [], TrackParams())
    assert list(tracks.targets) == ["T1"]
    rows = tracks.for_target("T1")
    assert len(rows.frame) == len(motion_frames)
    np.testing.assert_allclose(np.column_stack([rows.u, rows.v])[rows.source == "detected"],
                               marker[rows.frame[rows.source == "detected"] - len(still)], atol=0.3)
    assert len(tracks.static_spots) == len(CLUTTER)
    for i in range(len(still)):  # the scan itself keeps every detection of the calibration frames
        np.testing.assert_array_equal(scan.frame_uv(i), still[i])
    every = track_targets(scan, motion_frames, [], TrackParams(background=None))
    assert every.targets == tracks.targets and len(every.static_spots) == len(CLUTTER)


def test_a_named_target_on_a_still_spot_is_tracked():
    motion, _, times = detections(presence=1.0)
    scan = scan_of(motion, times)
    placed = [ManualPoint(0, "heel", CLUTTER[2])]
    tracks = track_targets(scan, np.arange(len(motion)), placed, TrackParams())
    assert "heel" in tracks.targets
    assert (tracks.for_target("heel").source == "detected").sum() > 0.9 * len(motion)
