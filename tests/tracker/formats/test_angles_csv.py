"""angles.csv: an AnglesResult written and read back, and every rejection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from solver.jca import AnkleAngles
from tracker.artefacts import AnglesResult
from tracker.errors import ConfigError, InputError
from tracker.formats.angles_csv import ANGLE_NAMES, read_angles_csv, write_angles_csv

from .arrays import SETTINGS, assert_close, finite_or_nan


def _angles(times, columns: np.ndarray) -> AnglesResult:
    return AnglesResult(np.asarray(times, float), AnkleAngles(*columns[:, :3].T), AnkleAngles(*columns[:, 3:].T))


@SETTINGS
@given(columns=hnp.arrays(float, st.tuples(st.integers(0, 20), st.just(6)), elements=finite_or_nan))
def test_round_trip(tmp_path, columns):
    angles = _angles(np.arange(columns.shape[0]) * 0.01, columns)
    write_angles_csv(tmp_path / "angles.csv", angles)
    back = read_angles_csv(tmp_path / "angles.csv")
    assert_close(back.times, angles.times, 5e-7)
    for which in ("unfiltered", "filtered"):
        for name in ANGLE_NAMES:
            assert_close(getattr(getattr(back, which), name), getattr(getattr(angles, which), name), 5e-5)
    assert (tmp_path / "angles.csv").read_text().splitlines()[0] == (
        "time,dorsi_plantar,inversion_eversion,medial_lateral,"
        "dorsi_plantar_filtered,inversion_eversion_filtered,medial_lateral_filtered")


def test_the_filtered_columns_are_optional(tmp_path):
    (tmp_path / "a.csv").write_text("time,dorsi_plantar,inversion_eversion,medial_lateral\n0.1,1,2,3\n")
    back = read_angles_csv(tmp_path / "a.csv")
    assert back.unfiltered.medial_lateral.tolist() == [3.0] and np.isnan(back.filtered.dorsi_plantar).all()


def test_malformed_files_name_file_and_line(tmp_path):
    (tmp_path / "a.csv").write_text("time,dorsi_plantar,inversion_eversion,medial_lateral\n0.1,1,2,3\n0.2,x,2,3\n")
    with pytest.raises(ConfigError, match=r"a.csv:3: column dorsi_plantar holds 'x', not a number"):
        read_angles_csv(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("time,dorsi_plantar\n0.1,1\n")
    with pytest.raises(ConfigError, match=r"b.csv:1: header lacks column\(s\) inversion_eversion, medial_lateral"):
        read_angles_csv(tmp_path / "b.csv")


def test_angles_of_another_length_than_the_times_are_refused(tmp_path):
    with pytest.raises(InputError, match="filtered angle dorsi_plantar has 1 values, expected 2"):
        write_angles_csv(tmp_path / "a.csv", AnglesResult(np.array([0.0, 0.01]), AnkleAngles(*np.zeros((3, 2))),
                                                          AnkleAngles(*np.zeros((3, 1)))))


def test_empty_round_trip(tmp_path):
    write_angles_csv(tmp_path / "a.csv", _angles([], np.empty((0, 6))))
    assert read_angles_csv(tmp_path / "a.csv").filtered.dorsi_plantar.shape == (0,)
