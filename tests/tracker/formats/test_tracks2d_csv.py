"""tracks2d.csv: each camera's Tracks2D written and read back, and every rejection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tracker.artefacts import SOURCES, Tracks2D
from tracker.errors import ConfigError, InputError
from tracker.formats.tracks2d_csv import read_tracks2d_csv, write_tracks2d_csv

from .arrays import SETTINGS, assert_close, finite_or_nan


def _tracks(rng, uv: np.ndarray) -> Tracks2D:
    n = uv.shape[0]
    return Tracks2D(rng.integers(0, 1000, n), rng.uniform(0, 10, n), rng.choice(["A", "B", "CP1"], n),
                    uv[:, 0], uv[:, 1], rng.choice(list(SOURCES), n))


@SETTINGS
@given(uv=hnp.arrays(float, st.tuples(st.integers(0, 25), st.just(2)), elements=finite_or_nan),
       seed=st.integers(0, 2**31))
def test_round_trip(tmp_path, uv, seed):
    rng = np.random.default_rng(seed)
    tracks = {"cam1": _tracks(rng, uv), "cam 2": _tracks(rng, uv[::-1])}
    write_tracks2d_csv(tmp_path / "tracks2d.csv", tracks)
    back = read_tracks2d_csv(tmp_path / "tracks2d.csv")
    assert list(back) == (["cam1", "cam 2"] if len(uv) else [])
    for camera, rows in back.items():
        for name in ("frame", "target", "source"):
            assert getattr(rows, name).tolist() == getattr(tracks[camera], name).tolist()
        assert_close(rows.uv, tracks[camera].uv, 5e-5)
        assert_close(rows.time, tracks[camera].time, 5e-7)
        # the file holds the rows only
        assert rows.static_spots is None and rows.merged is None and rows.dropped is None


def test_rows_of_one_camera_need_not_be_together(tmp_path):
    (tmp_path / "t.csv").write_text("camera,frame,time,target,u,v,source\n"
                                    "a,0,0.1,A,1,2,detected\nb,0,0.1,A,3,4,manual\na,1,,A,,,predicted\n")
    back = read_tracks2d_csv(tmp_path / "t.csv")
    assert list(back) == ["a", "b"] and back["a"].frame.tolist() == [0, 1] and back["b"].source.tolist() == ["manual"]
    assert np.isnan(back["a"].time[1]) and np.isnan(back["a"].u[1])


def test_unknown_source_is_refused_on_writing_and_reading(tmp_path):
    guessed = Tracks2D(np.array([0]), np.array([0.0]), np.array(["A"]), np.array([1.0]), np.array([2.0]),
                       np.array(["guessed"]))
    with pytest.raises(InputError, match="source 'guessed'"):
        write_tracks2d_csv(tmp_path / "t.csv", {"c": guessed})
    (tmp_path / "t.csv").write_text("camera,frame,time,target,u,v,source\nc,0,0.1,A,1,2,guessed\n")
    with pytest.raises(ConfigError, match=r"t.csv:2: source 'guessed' is not one of detected"):
        read_tracks2d_csv(tmp_path / "t.csv")


def test_uneven_columns_are_refused(tmp_path):
    uneven = Tracks2D(np.array([0, 1]), np.array([0.0]), np.array(["A", "A"]), np.zeros(2), np.zeros(2),
                      np.array(["detected"] * 2))
    with pytest.raises(InputError, match="camera c: columns of different lengths"):
        write_tracks2d_csv(tmp_path / "t.csv", {"c": uneven})


@pytest.mark.parametrize("text, message", [
    ("camera,frame,time,target,u,v\n", r"t.csv:1: header lacks column\(s\) source"),
    ("", r"t.csv: the file is empty"),
    ("camera,frame,time,target,u,v,source\nc,0,0.1,A,1,two,detected\n", r"t.csv:2: column v holds 'two'"),
])
def test_malformed_files_name_file_and_line(tmp_path, text, message):
    (tmp_path / "t.csv").write_text(text)
    with pytest.raises(ConfigError, match=message):
        read_tracks2d_csv(tmp_path / "t.csv")


def test_empty_round_trip_and_missing_file(tmp_path):
    write_tracks2d_csv(tmp_path / "t.csv", {})
    assert read_tracks2d_csv(tmp_path / "t.csv") == {}
    with pytest.raises(ConfigError, match="cannot read .*absent.csv.*check the path"):
        read_tracks2d_csv(tmp_path / "absent.csv")
