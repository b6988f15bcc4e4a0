"""Row times of a rolling-shutter frame (solver.rolling_shutter) and Timeline.row_times."""

import numpy as np
import pytest

from solver.rolling_shutter import reference_row, row_time_offset_s
from tracker.artefacts import Timeline


def test_middle_row_is_at_the_frame_time_and_rows_step_by_readout_over_height():
    height, readout = 480, 0.008
    assert reference_row(height) == 239.5
    assert row_time_offset_s(239.5, readout, height) == 0.0
    rows = np.array([0.0, 1.0, 479.0])
    offsets = row_time_offset_s(rows, readout, height)
    np.testing.assert_allclose(np.diff(offsets), np.diff(rows) * readout / height, rtol=1e-12)
    # the top and bottom rows are symmetric about the middle, and together span (H-1)/H of the readout
    assert offsets[0] == pytest.approx(-offsets[2])
    assert offsets[2] - offsets[0] == pytest.approx(readout * 479 / 480)


def test_global_shutter_offsets_are_zero_and_need_no_height():
    assert row_time_offset_s(100.0, 0.0, None) == 0.0
    out = row_time_offset_s(np.array([0.0, np.nan]), 0.0, None)
    assert out[0] == 0.0 and np.isnan(out[1])


def test_rolling_shutter_without_height_is_refused():
    with pytest.raises(ValueError, match="height"):
        row_time_offset_s(1.0, 0.01, None)


def _timeline(time, readout_s=0.0, height=None):
    f = len(time)
    return Timeline(time=np.asarray(time, float), confidence=np.ones(f), segment=np.zeros(f, int),
                    flag=np.full(f, "", object), slot=None, reading=None, residual_ms=None,
                    segments=None, exposure_s=np.nan, readout_s=readout_s, image_height=height)


def test_timeline_row_times_add_the_row_offset_to_the_frame_time():
    timeline = _timeline([0.0, 0.01, 0.02], readout_s=0.008, height=100)
    got = timeline.row_times(np.array([0, 2]), np.array([49.5, 99.0]))
    np.testing.assert_allclose(got, [0.0, 0.02 + 49.5 * 0.008 / 100])
    assert _timeline([1.0, 2.0]).readout_s == 0.0 and _timeline([1.0]).image_height is None
    np.testing.assert_array_equal(_timeline([1.0, 2.0]).row_times([1, 0], [7.0, 3.0]), [2.0, 1.0])
