"""``points3d.trc`` read back by a strict reader written here from OpenSim's rules, not from our writer.

The reader follows OpenSim's ``TRCFileAdapter``: the first token of line 1
is ``PathFileType``; line 2 holds exactly the eight keys in OpenSim's order
and line 3 their values; line 4 ``Frame#``, ``Time`` and the marker names
(empty cells dropped) — NumMarkers + 2 of them; line 5 ``X1 Y1 Z1 …``; blank
lines until the data; every data row exactly 2 + 3 × NumMarkers tab-separated
cells, a marker with an empty cell is NaN. It is stricter than OpenSim in
also checking NumFrames and the frame numbers.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.errors import InputError
from tracker.artefacts import Points3D
from tracker.formats.trc import trc_text, write_points_trc
from tracker.trial import TrialFolder

KEYS = ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame",
        "OrigNumFrames"]


def read_trc_strictly(text):
    """(header line, metadata dict, marker names, times (T,), points (T, P, 3)) or AssertionError."""
    lines = text.split("\n")
    assert lines[-1] == "", "the file ends with a line break"
    lines = lines[:-1]
    assert lines[0].split()[0] == "PathFileType"
    keys = [k for k in lines[1].split("\t") if k]
    values = [v for v in lines[2].split("\t") if v]
    assert keys == KEYS and len(values) == len(keys)
    meta = dict(zip(keys, values))
    n_markers, n_frames = int(meta["NumMarkers"]), int(meta["NumFrames"])
    labels = [c for c in lines[3].split("\t") if c]
    assert len(labels) == n_markers + 2 and labels[:2] == ["Frame#", "Time"]
    xyz = [c for c in lines[4].split("\t") if c]
    assert xyz == [f"{axis}{m}" for m in range(1, n_markers + 1) for axis in "XYZ"]
    row = 5
    while row < len(lines) and not lines[row].strip():
        row += 1
    data = lines[row:]
    assert len(data) == n_frames == int(meta["OrigNumFrames"])
    times, points = [], np.full((n_frames, n_markers, 3), np.nan)
    for t, line in enumerate(data):
        cells = line.split("\t")
        assert len(cells) == 2 + 3 * n_markers, f"row {t + 1} has {len(cells)} cells"
        assert int(cells[0]) == t + int(meta["OrigDataStartFrame"])
        times.append(float(cells[1]))
        for m in range(n_markers):
            triple = cells[2 + 3 * m: 5 + 3 * m]
            if all(triple):
                points[t, m] = [float(c) for c in triple]
            else:
                assert not any(triple), "a marker is missing all three coordinates or none"
    return lines[0], meta, labels[2:], np.array(times), points


def _opensim(points_cm):
    """Structure frame (z up, cm) → OpenSim's (y up, mm), written out axis by axis."""
    x, y, z = points_cm[..., 0], points_cm[..., 1], points_cm[..., 2]
    return np.stack([x, z, -y], axis=-1) * 10.0


def test_known_points_read_back_in_opensim_axes_and_mm():
    times = 4.05 + np.arange(4) / 120.0
    points = np.array([[[1.0, 2.0, 3.0], [np.nan] * 3],
                       [[1.5, -2.0, 3.25], [10.0, 20.0, -30.0]],
                       [[np.nan] * 3, [11.0, 21.0, -31.0]],
                       [[2.0, 0.0, -0.00001], [12.0, 22.0, -32.0]]])
    header, meta, names, read_times, read_points = read_trc_strictly(trc_text(times, ["heel", "toe"], points))
    assert names == ["heel", "toe"]
    assert meta["Units"] == "mm" and float(meta["DataRate"]) == pytest.approx(120.0)
    assert "Y = z" in header and "Z = -y" in header
    np.testing.assert_allclose(read_times, times, atol=5e-7)
    np.testing.assert_array_equal(np.isnan(read_points), np.isnan(points))
    np.testing.assert_allclose(read_points, _opensim(points), atol=5e-5)
    assert read_points[1, 0].tolist() == [15.0, 32.5, 20.0]  # x, z, -y in mm
    assert "-0.0000" not in trc_text(times, ["heel", "toe"], points)


def test_a_marker_never_seen_is_listed_with_empty_rows():
    times = np.arange(3) / 100.0
    points = np.full((3, 2, 3), np.nan)
    points[:, 0] = [1.0, 2.0, 3.0]
    _, meta, names, _, read_points = read_trc_strictly(trc_text(times, ["A", "E"], points))
    assert names == ["A", "E"] and meta["NumMarkers"] == "2"
    assert np.isnan(read_points[:, 1]).all() and np.isfinite(read_points[:, 0]).all()


def test_units_other_than_cm():
    times = np.arange(2) / 50.0
    points = np.ones((2, 1, 3))
    assert read_trc_strictly(trc_text(times, ["A"], points, unit="m"))[4][0, 0].tolist() == [1000.0, 1000.0, -1000.0]
    _, meta, _, _, read = read_trc_strictly(trc_text(times, ["A"], points, unit="ft"))
    assert meta["Units"] == "ft" and read[0, 0].tolist() == [1.0, 1.0, -1.0]  # unknown unit: as it is


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 30), st.integers(1, 5), st.integers(0, 2**32 - 1), st.floats(0.2, 0.9))
def test_random_trajectories_round_trip(n_frames, n_markers, seed, keep):
    rng = np.random.default_rng(seed)
    times = 3.0 + np.arange(n_frames) / 100.0
    points = rng.uniform(-60.0, 60.0, (n_frames, n_markers, 3))
    points[rng.random((n_frames, n_markers)) > keep] = np.nan
    _, meta, names, read_times, read_points = read_trc_strictly(
        trc_text(times, [f"T{i} x" for i in range(n_markers)], points))
    assert names == [f"T{i} x" for i in range(n_markers)]  # spaces survive: only tabs separate
    np.testing.assert_array_equal(np.isnan(read_points), np.isnan(points))
    np.testing.assert_allclose(read_points, _opensim(points), atol=5e-5)


def test_the_axes_mapping_is_a_rotation_taking_up_to_up():
    from tracker.formats.trc import OPENSIM_AXES

    assert np.linalg.det(OPENSIM_AXES) == pytest.approx(1.0)
    np.testing.assert_allclose(OPENSIM_AXES @ OPENSIM_AXES.T, np.eye(3))
    assert (OPENSIM_AXES @ [0.0, 0.0, 1.0]).tolist() == [0.0, 1.0, 0.0]  # structure up → OpenSim Y


def test_names_opensim_could_not_read_are_refused(tmp_path):
    with pytest.raises(InputError, match="rename"):
        write_points_trc(tmp_path / "p.trc", np.arange(2) / 100, ["A\tB"], np.zeros((2, 1, 3)))
    assert not (tmp_path / "p.trc").exists()


def test_trial_folder_writes_the_trc_beside_the_c3d(tmp_path):
    times = np.arange(5) / 100.0
    points = np.random.default_rng(1).uniform(0, 30, (5, 2, 3))
    trajectories = Points3D(times=times, names=("A", "B"), points=points, residual=np.full((5, 2), 0.1),
                            n_cameras=np.full((5, 2), 2), filtered=points, cutoff_hz=None)
    trial = TrialFolder(tmp_path)
    trial.save_points3d(trajectories, unit="cm")
    assert trial.exists("points3d_c3d") and trial.exists("points3d_trc")
    _, _, names, read_times, read_points = read_trc_strictly((tmp_path / "points3d.trc").read_text())
    assert names == ["A", "B"]
    np.testing.assert_allclose(read_points, _opensim(points), atol=5e-5)
    np.testing.assert_allclose(read_times, times, atol=5e-7)
