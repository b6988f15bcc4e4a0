"""Tracks that do not behave like markers on a moving body are told apart, each for its reason."""

import numpy as np
import pytest

from tracker.errors import ConfigError
from tracker.tracking import MarkerTestParams, filter_tracks, track_behaviour
from tracker.tracking import FrameDetections, ManualPoint, TrackingParams, link

RATE = 100.0


def verdict(uv, seen=None, brightness=None):
    """Reason for one track of positions ``uv`` (F, 2), rows where ``seen`` measured."""
    n = len(uv)
    frame = np.arange(n)
    measured = np.ones(n, bool) if seen is None else np.asarray(seen)
    return track_behaviour(frame, frame / RATE, np.asarray(uv, float), measured, brightness, MarkerTestParams())


def marker_path(n=60, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    return np.stack([300 + 400 * t + 30 * np.sin(6 * t), 200 + 50 * np.sin(5 * t)], axis=1) + rng.normal(0, 0.2, (n, 2))


def test_a_marker_on_a_moving_body_is_kept_even_through_a_still_phase():
    # Stance: the marker stops dead for 0.2 s, then moves on (steps 4-5 px, 0, then 4-5 px again).
    path = marker_path(80)
    uv = np.concatenate([path[:20], np.repeat(path[19:20], 20, axis=0), path[20:60]])
    uv += np.random.default_rng(1).normal(0, 0.2, uv.shape)
    assert verdict(uv, brightness=np.full(len(uv), 900.0)) == ""


def test_each_kind_of_room_spot_gets_its_reason():
    rng = np.random.default_rng(2)
    still = np.array([400.0, 300.0]) + rng.normal(0, 0.6, (60, 2))  # jitters past the tracker's 0.5 px
    assert verdict(still) == "static"
    assert verdict(marker_path()[:6]) == "short"
    seen = rng.random(60) < 0.5
    seen[[0, -1]] = True
    assert verdict(marker_path(), seen=seen) == "intermittent"
    spots = np.array([[400.0, 300.0], [405.0, 302.0], [401.0, 306.0]])
    hops = spots[np.repeat(np.arange(20) % 3, 3)] + rng.normal(0, 0.05, (60, 2))
    assert verdict(hops) == "hopping"
    brightness = np.where(np.arange(60) % 2, 300.0, 900.0)
    assert verdict(marker_path(), brightness=brightness) == "inconsistent brightness"


def test_filter_tracks_keeps_markers_and_named_tracks_and_counts_the_rest():
    rng = np.random.default_rng(3)
    path = marker_path(80)
    still = np.array([100.0, 100.0])
    frames = []
    for f in range(80):
        pts = [path[f], still + rng.normal(0, 0.6, 2), still + np.array([200.0, 0]) + rng.normal(0, 0.6, 2)]
        frames.append(FrameDetections(f, f / RATE, np.array(pts)))
    manual = [ManualPoint(0, "lamp", still + np.array([200.0, 0]))]
    tracks = link(frames, TrackingParams(), manual=manual)
    kept = filter_tracks(tracks)
    assert len(kept.targets) == 2 and "lamp" in kept.targets
    marker = [n for n in kept.targets if n != "lamp"][0]
    assert np.allclose(kept.for_target(marker).uv, path, atol=1e-9)
    assert kept.dropped["static"] >= 1
    assert sum(kept.dropped.values()) == len(tracks.targets) - 2


@pytest.mark.parametrize("kwargs", [{"min_rows": 0}, {"static_fraction": 1.5}, {"max_brightness_change": 1.0},
                                    {"hop_px": float("nan")}])
def test_bad_marker_test_params_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        MarkerTestParams(**kwargs)
