"""The forward pass: segments of one frame grid, a clock jump, misreadings left out."""

import numpy as np
import pytest

from tests.tracker.lights.scenes import camera_times
from tracker.errors import TimingError
from tracker.lights.segments import OpenSegment, Readable, find_segments, frame_period


def readable(times, period=0.01, spread=None):
    """A Readable of clock readings (s mod 10) for frames 0 .. F-1, all usable."""
    frames = np.arange(len(times))
    spread = np.zeros(len(times)) if spread is None else np.asarray(spread)
    return Readable(
        frames=frames,
        raw={int(f): float(t) % 10.0 for f, t in zip(frames, times)},
        spread={int(f): float(s) for f, s in zip(frames, spread)},
        weight={int(f): 1.0 for f in frames},
        period=period,
        n_frames=len(times),
    )


def never_same(a, b):
    return False


def walk(r, confirm=3):
    return find_segments(r, never_same, tolerance_s=0.3e-3, confirm=confirm, max_dropped=25)


def test_one_grid_is_one_segment_with_every_slot():
    times = camera_times(9.95, 100.0, 20, drop={7})  # through the 10 s wrap, one frame dropped
    segments, rejected = walk(readable(times))
    assert rejected == [] and len(segments) == 1
    seg = segments[0]
    assert seg.frames == list(range(19))
    assert seg.slots == list(range(7)) + list(range(8, 20))  # the drop skips slot 7
    np.testing.assert_allclose(seg.times, times, atol=1e-9)  # unwrapped past 10 s
    offset, period = seg.line()
    assert offset == pytest.approx(9.95) and period == pytest.approx(0.01)


def test_a_clock_jump_starts_a_segment_and_a_misreading_joins_none():
    first = camera_times(2.0, 100.0, 15)
    second = camera_times(6.5432, 100.0, 15)
    times = np.r_[first, second]
    times[5] += 0.0037  # a misread frame: off the grid by 3.7 ms
    segments, rejected = walk(readable(times))
    assert rejected == [5]
    assert [s.frames[0] for s in segments] == [0, 15]
    assert segments[1].times[0] == pytest.approx(6.5432)
    assert len(segments[0].frames) == 14 and len(segments[1].frames) == 15


def test_no_agreeing_readings_raise():
    rng = np.random.default_rng(0)
    with pytest.raises(TimingError, match="no run of 3 timing-light readings agrees"):
        walk(readable(rng.uniform(0, 10, 12)))


def test_frame_period_is_the_median_one_frame_step_and_needs_three():
    times = camera_times(1.0, 120.0, 10)
    frames = np.arange(10)
    assert frame_period(frames, times, None) == pytest.approx(1 / 120.0)
    # Only every other frame read: no one-frame steps; the nominal rate stands in.
    assert frame_period(frames[::2], times[::2], 100.0) == pytest.approx(0.01)
    with pytest.raises(TimingError, match="cannot tell the frame rate"):
        frame_period(frames[::2], times[::2], None)


def test_open_segment_line_is_the_least_squares_line():
    seg = OpenSegment(0.01, 5.0)
    for slot, t in [(0, 5.0001), (1, 5.0099), (3, 5.0301), (4, 5.0399)]:
        seg.add(slot, slot, t)
    offset, period = seg.line()
    slope, intercept = np.polyfit([0, 1, 3, 4], [5.0001, 5.0099, 5.0301, 5.0399], 1)
    assert period == pytest.approx(slope, rel=1e-9) and offset == pytest.approx(intercept, abs=1e-12)
    assert seg.predict(5, 5.05, 0.3e-3, 25) == (5, pytest.approx(5.05))
    assert seg.predict(5, 5.0537, 0.3e-3, 25) is None  # 3.7 ms off the grid
