"""Each camera's shutter model (option and the panel's estimate) and its detections timed by their rows."""

import numpy as np
import pytest

from tracker.artefacts import Timeline, Tracks2D
from tracker.errors import ConfigError
from tracker.stages.shutter import Shutter, resolve_shutters, rolling_hint, row_timed, scan_readouts, shutter_record


def _timeline(readout_s, rate=100.0, frames=50, time0=1.0):
    n = frames
    time = time0 + np.arange(n) / rate
    return Timeline(time=time, confidence=np.ones(n), segment=np.zeros(n, int), flag=np.full(n, ""), slot=None,
                    reading=None, residual_ms=None, segments=None, exposure_s=0.004, readout_s=readout_s,
                    image_height=480)


def test_the_option_asks_each_cameras_scan_for_its_shutter():
    assert scan_readouts((), 2) == (0.0, 0.0)
    assert scan_readouts((None, "auto", 0.008, 0.0), 4) == (0.0, None, 0.008, 0.0)


def test_without_the_option_a_camera_is_global_and_auto_takes_the_estimate():
    timelines = [_timeline(0.0), _timeline(0.007), _timeline(0.007), _timeline(0.0)]
    default, auto, given, forced = resolve_shutters((None, "auto", 0.006, 0.0), timelines, [480] * 4, "abcd")
    assert default == Shutter() and not default.rolling
    assert (auto.readout_s, auto.source, auto.rolling, auto.estimated_s) == (0.007, "estimated", True, 0.007)
    assert (given.readout_s, given.source, given.image_height) == (0.006, "given", 480)
    assert (forced.readout_s, forced.source, forced.rolling) == (0.0, "given", False)
    assert resolve_shutters((), timelines[:2], [480] * 2, "ab") == (Shutter(), Shutter())
    # the panel showing no rolling shutter: auto is a global shutter, its estimate said
    assert not resolve_shutters(("auto",), [_timeline(0.0)], [480], "a")[0].rolling


def test_a_readout_not_shorter_than_the_lights_frame_interval_is_refused():
    with pytest.raises(ConfigError, match=r"--rolling-shutter b=0.02: the readout given, 20 ms, is not shorter "
                                          r"than b's frame interval, 10 ms"):
        resolve_shutters((None, 0.02), [_timeline(0.0), _timeline(0.0)], [480, 480], "ab")
    with pytest.raises(ConfigError, match=r"b=auto: the panel's estimate, 12 ms"):
        resolve_shutters((None, "auto"), [_timeline(0.0), _timeline(0.012)], [480, 480], "ab")


def test_rows_are_timed_from_the_middle_row_and_a_global_shutter_changes_nothing():
    tracks = Tracks2D(frame=np.array([0, 0, 1, 1]), time=np.array([2.0, 2.0, 2.01, 2.01]),
                      target=np.array(["A", "B", "A", "B"]), u=np.array([5.0, 6, 7, 8]),
                      v=np.array([0.0, 239.5, 479.0, np.nan]), source=np.full(4, "detected"))
    timed = row_timed(tracks, Shutter(0.0048, 480, "given"))  # 10 µs per row
    np.testing.assert_allclose(timed.time, [2.0 - 0.0023950, 2.0, 2.01 + 0.0023950, 2.01], atol=1e-12)
    assert timed.time[3] == 2.01  # no position: the frame's time
    np.testing.assert_array_equal(tracks.time, [2.0, 2.0, 2.01, 2.01])  # the input is unchanged
    assert row_timed(tracks, Shutter()) is tracks


def test_the_record_says_model_readout_and_source():
    assert shutter_record(Shutter(0.008, 480, "estimated", 0.00801)) == {
        "model": "rolling", "readout_ms": 8.0, "source": "estimated", "estimated_ms": 8.01}
    assert shutter_record(Shutter()) == {"model": "global", "readout_ms": 0.0, "source": "default"}
    with pytest.raises(ValueError, match="image height"):
        Shutter(0.008, None)


def test_a_global_camera_whose_lights_read_doubtfully_is_told_of_the_option():
    import dataclasses

    clean = _timeline(0.0)
    flag = clean.flag.astype(object)
    flag[:2] = "low-confidence"  # 2 of 50: a few doubtful frames say nothing
    assert rolling_hint("cam2", dataclasses.replace(clean, flag=flag.astype(str))) == ""
    flag[2:6] = "misread"  # 6 of 50
    hint = rolling_hint("cam2", dataclasses.replace(clean, flag=flag.astype(str)))
    assert hint.startswith("cam2's timing lights read doubtfully in 6 of 50 frames") and "--rolling-shutter cam2=auto" in hint
    # lights read for a rolling shutter already (auto or given): no hint
    assert rolling_hint("cam2", dataclasses.replace(clean, flag=flag.astype(str), readout_source="given")) == ""
