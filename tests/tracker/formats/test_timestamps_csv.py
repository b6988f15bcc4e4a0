"""timestamps.csv: Timeline values written and read back, and every rejection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tracker.artefacts import Timeline
from tracker.errors import ConfigError, InputError
from tracker.formats.timestamps_csv import read_timestamps_csv, write_timestamps_csv

from .arrays import SETTINGS, assert_close, finite_or_nan


def _timeline(time, confidence=None, segment=None, flag=None) -> Timeline:
    n = len(time)
    return Timeline(
        time=np.asarray(time, float), confidence=np.full(n, np.nan) if confidence is None else confidence,
        segment=np.zeros(n, np.int64) if segment is None else segment,
        flag=np.full(n, "", object) if flag is None else np.asarray(flag, object),
        slot=np.arange(n), reading=np.asarray(time, float), residual_ms=np.zeros(n), segments=(), exposure_s=0.001,
    )


@SETTINGS
@given(time=hnp.arrays(float, st.integers(1, 30), elements=finite_or_nan), seed=st.integers(0, 2**31))
def test_round_trip(tmp_path, time, seed):
    rng = np.random.default_rng(seed)
    n = time.shape[0]
    timelines = {
        "cam1": _timeline(time, rng.uniform(0, 1, n), rng.integers(0, 3, n), rng.choice(["", "unread", "jump"], n)),
        "cam 2": _timeline(time[::-1]),
    }
    write_timestamps_csv(tmp_path / "timestamps.csv", timelines)
    back = read_timestamps_csv(tmp_path / "timestamps.csv")
    assert list(back) == ["cam1", "cam 2"]
    for camera, timeline in timelines.items():
        assert_close(back[camera].time, timeline.time, 5e-7)
        assert_close(back[camera].confidence, timeline.confidence, 5e-5)
        assert back[camera].segment.tolist() == timeline.segment.tolist()
        assert back[camera].flag.tolist() == timeline.flag.tolist()
        # what the file does not hold is not made up
        assert back[camera].slot is None and back[camera].reading is None and back[camera].segments is None
        assert back[camera].residual_ms is None and np.isnan(back[camera].exposure_s)


def test_columns_and_empty_cells(tmp_path):
    write_timestamps_csv(tmp_path / "t.csv", {"cam1": _timeline([1.0, np.nan, 1.02], flag=["", "unread", ""])})
    assert (tmp_path / "t.csv").read_text().splitlines() == [
        "camera,frame,time,confidence,segment,flag",
        "cam1,0,1.000000,,0,",
        "cam1,1,,,0,unread",
        "cam1,2,1.020000,,0,",
    ]


def test_empty_round_trip(tmp_path):
    write_timestamps_csv(tmp_path / "t.csv", {})
    assert (tmp_path / "t.csv").read_text() == "camera,frame,time,confidence,segment,flag\n"
    assert read_timestamps_csv(tmp_path / "t.csv") == {}


def test_the_spec_columns_alone_leave_the_others_unknown(tmp_path):
    (tmp_path / "t.csv").write_text("camera,frame,time\nc,0,0.5\nc,1,\n")
    (timeline,) = read_timestamps_csv(tmp_path / "t.csv").values()
    assert_close(timeline.time, [0.5, np.nan], 0)
    assert np.isnan(timeline.confidence).all() and timeline.segment is None and timeline.flag is None


@pytest.mark.parametrize("rows, message", [
    ("c,0,0.5\nc,2,0.6\n", r"t.csv:3: camera c frame 2 where 1 was expected"),
    ("c,0,0.5\nd,0,0.1\nc,0,0.6\n", r"t.csv:4: camera c frame 0 where 1 was expected"),
    ("c,1,0.5\n", r"t.csv:2: camera c frame 1 where 0 was expected"),
    ("c,0,soon\n", r"t.csv:2: column time holds 'soon', not a number"),
    ("c,zero,0.5\n", r"t.csv:2: column frame holds 'zero', not an integer"),
    ("c,0\n", r"t.csv:2: 2 cells where the header has 3"),
])
def test_rejections_name_the_line(tmp_path, rows, message):
    (tmp_path / "t.csv").write_text("camera,frame,time\n" + rows)
    with pytest.raises(ConfigError, match=message):
        read_timestamps_csv(tmp_path / "t.csv")


def test_a_timeline_of_uneven_columns_is_refused(tmp_path):
    timeline = _timeline([0.0, 0.01])
    bad = Timeline(**{**timeline.__dict__, "flag": np.array([""], object)})
    with pytest.raises(InputError, match="camera cam1: column flag has 1 values, expected 2"):
        write_timestamps_csv(tmp_path / "t.csv", {"cam1": bad})
    assert not (tmp_path / "t.csv").exists()
