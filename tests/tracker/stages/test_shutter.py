"""Each camera's shutter model (option and the panel's estimate) and its detections timed by their rows."""

import numpy as np
import pytest

from tracker.artefacts import Timeline, Tracks2D
from tracker.errors import ConfigError
from tracker.stages.shutter import DETECTED_READOUT_FRACTION, Shutter, resolve_shutters, row_timed, shutter_record


def _timeline(readout_s, rate=100.0, frames=50, time0=1.0):
    n = frames
    time = time0 + np.arange(n) / rate
    return Timeline(time=time, confidence=np.ones(n), segment=np.zeros(n, int), flag=np.full(n, ""), slot=None,
                    reading=None, residual_ms=None, segments=None, exposure_s=0.004, readout_s=readout_s,
                    image_height=480)


def test_without_the_option_only_a_clear_estimate_makes_a_camera_rolling():
    clear, faint = DETECTED_READOUT_FRACTION * 0.01 * 1.01, DETECTED_READOUT_FRACTION * 0.01 * 0.99
    shutters = resolve_shutters((), [_timeline(clear), _timeline(faint), _timeline(0.0)], [480] * 3, "abc")
    assert [s.rolling for s in shutters] == [True, False, False]
    assert shutters[0].readout_s == clear and shutters[1].readout_s == 0.0 and shutters[1].estimated_s == faint
    assert {s.source for s in shutters} == {"default"}


def test_auto_takes_the_estimate_and_seconds_are_the_readout():
    timelines = [_timeline(0.0003), _timeline(0.007), _timeline(0.007)]
    auto, given, forced = resolve_shutters(("auto", 0.006, 0.0), timelines, [480] * 3, "abc")
    assert (auto.readout_s, auto.source, auto.rolling) == (0.0003, "estimated", True)
    assert (given.readout_s, given.source, given.estimated_s) == (0.006, "given", 0.007)
    assert (forced.readout_s, forced.source, forced.rolling) == (0.0, "given", False)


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
