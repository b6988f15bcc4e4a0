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


# --- split_tracks: where a track passed from one object to another ---

def _table(pieces, source=None):
    """Tracks2D of ``pieces`` [(name, uv (F, 2)), ...], each track on frames 0..F-1, rows by frame then track."""
    from tracker.artefacts import Tracks2D

    rows = sorted((f, name, *p) for name, uv in pieces for f, p in enumerate(np.asarray(uv, float)))
    frame = np.array([r[0] for r in rows])
    return Tracks2D(frame, frame / RATE, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                    np.array([r[3] for r in rows]),
                    np.array(["detected"] * len(rows) if source is None else [source(r) for r in rows]))


def _definition_level_cut(level):
    """The first row k where the median of the 5 measured rows before and the 5 from it differ by ln 1.6, or None."""
    for k in range(5, len(level) - 5 + 1):
        if abs(np.median(level[k:k + 5]) - np.median(level[k - 5:k])) >= np.log(1.6):
            return k
    return None


def test_a_track_is_cut_where_its_brightness_level_changes_and_where_it_jumps():
    from tracker.tracking import split_tracks

    path = marker_path(60)
    jumped = marker_path(60, seed=1)
    jumped[30:] += [20.0, 0.0]  # rows 29 and 30 lie 10 px off their neighbours' midpoints: another object
    tracks = _table([("T1", path), ("T2", jumped)])
    brightness = np.where((tracks.target == "T1") & (tracks.frame >= 25), 2000.0, 1000.0)
    cut = split_tracks(tracks, brightness)
    # T1: the median of the five rows from row 23 on is the bright level already.
    # T2: a piece starts at each row off the path (29, then 30).
    for name, last, first in (("T1", 22, 23), ("T2", 28, 30)):
        rows = tracks.target == name
        assert set(cut.target[rows & (tracks.frame <= last)]) == {name}
        (after,) = set(cut.target[rows & (tracks.frame >= first)])
        assert after not in {"T1", "T2"}
    assert len(set(cut.target)) == 5  # T1, T1's second piece, T2 and its two pieces
    np.testing.assert_array_equal(cut.u, tracks.u)


def test_a_track_with_a_manual_row_is_not_cut():
    from tracker.tracking import split_tracks

    tracks = _table([("heel", marker_path(60))], source=lambda r: "manual" if r[0] == 0 else "detected")
    brightness = np.where(tracks.frame >= 25, 2000.0, 1000.0)
    assert split_tracks(tracks, brightness) is tracks


@pytest.mark.parametrize("seed", range(6))
def test_the_level_cut_is_the_first_row_of_the_definition(seed):
    from tracker.tracking.markers import _cuts

    rng = np.random.default_rng(seed)
    n = 40
    brightness = 1000 * np.exp(np.cumsum(rng.normal(0, 0.25, n)))  # drifts: five of the six series are cut
    brightness[rng.integers(0, n, 2)] = np.nan  # rows whose blob had no size
    measured = rng.random(n) > 0.1
    uv = np.stack([np.arange(n) * 3.0, np.zeros(n)], axis=1)  # a straight, steady path: no jump
    k = _definition_level_cut(np.log(np.maximum(brightness[measured], 1e-9)))
    expected = [] if k is None else [int(np.flatnonzero(measured)[k])]
    assert _cuts(np.arange(n), uv, measured, brightness, MarkerTestParams()) == expected


def test_track_rows_are_each_track_s_rows_by_frame_in_order_of_first_appearance():
    from tracker.artefacts import Tracks2D
    from tracker.tracking.markers import _track_rows

    rng = np.random.default_rng(3)
    frame = rng.integers(0, 20, 200)
    target = rng.choice(["T3", "T1", "A", "T10"], 200)
    zeros = np.zeros(200)
    tracks = Tracks2D(frame, zeros, target, zeros, zeros, np.array(["detected"] * 200))
    got = list(_track_rows(tracks))
    assert [name for name, _ in got] == list(tracks.targets)
    for name, rows in got:
        own = np.flatnonzero(target == name)
        np.testing.assert_array_equal(rows, own[np.argsort(frame[own], kind="stable")])
