"""points3d.csv: a Points3D written and read back, its layout, and every rejection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tracker.artefacts import Points3D
from tracker.errors import ConfigError, InputError
from tracker.formats.points3d_csv import read_points3d_csv, write_points3d_csv

from .arrays import SETTINGS, assert_close

CAMERAS = ("cam1", "cam2", "cam 3")
names_strategy = st.lists(st.text("ABCDEFGHxyz_019", min_size=1, max_size=6), min_size=1, max_size=4, unique=True)


def _points(rng, names, t: int) -> Points3D:
    p = len(names)
    points = rng.uniform(-100, 100, (t, p, 3))
    points[rng.uniform(size=(t, p)) < 0.3] = np.nan
    seen = np.isfinite(points).all(axis=2)
    dropped = seen[..., None] & (rng.uniform(size=(t, p, len(CAMERAS))) < 0.2)
    return Points3D(
        times=10.0 + np.arange(t) / 100.0, names=tuple(names), points=points,
        residual=np.where(seen, rng.uniform(0, 2, (t, p)), np.nan), n_cameras=np.where(seen, rng.integers(2, 4, (t, p)), 0),
        filtered=np.where(seen[..., None], points + 0.01, np.nan), cutoff_hz=np.full(p, 6.0), dropped=dropped,
        sigma=np.where(seen[..., None], rng.uniform(0, 0.1, (t, p, 3)), np.nan), noise_px=np.full(3, 0.2),
        cameras=CAMERAS,
    )


@SETTINGS
@given(names=names_strategy, t=st.integers(1, 12), seed=st.integers(0, 2**31))
def test_round_trip(tmp_path, names, t, seed):
    points = _points(np.random.default_rng(seed), names, t)
    write_points3d_csv(tmp_path / "points3d.csv", points)
    back = read_points3d_csv(tmp_path / "points3d.csv", cameras=CAMERAS)
    assert back.names == points.names and back.cameras == CAMERAS
    assert_close(back.times, points.times, 5e-7)
    for name in ("points", "filtered", "residual", "sigma"):
        assert_close(getattr(back, name), getattr(points, name), 5e-5)
    assert np.array_equal(back.n_cameras, points.n_cameras)
    assert np.array_equal(back.dropped, points.dropped)
    assert back.cutoff_hz is None and back.noise_px is None  # not in the file


def test_without_the_cameras_only_those_named_come_back(tmp_path):
    points = _points(np.random.default_rng(1), ["A"], 3)
    dropped = np.zeros((3, 1, 3), bool)
    dropped[1, 0, 2] = True
    write_points3d_csv(tmp_path / "p.csv", Points3D(**{**points.__dict__, "dropped": dropped}))
    back = read_points3d_csv(tmp_path / "p.csv")
    assert back.cameras == ("cam 3",) and back.dropped[:, 0, 0].tolist() == [False, True, False]


def test_layout(tmp_path):
    nan3 = [np.nan] * 3
    points = Points3D(
        times=np.array([0.5]), names=("A", "B"), points=np.array([[[1, 2, 3], nan3]]),
        residual=np.array([[0.25, np.nan]]), n_cameras=np.array([[2, 0]]), filtered=np.full((1, 2, 3), np.nan),
        cutoff_hz=None, dropped=np.array([[[False, False, True], [False] * 3]]),
        sigma=np.array([[[0.01, 0.02, 0.125], nan3]]), cameras=("cam1", "cam2", "cam3"),
    )
    write_points3d_csv(tmp_path / "p.csv", points)
    assert (tmp_path / "p.csv").read_text().splitlines() == [
        "time,target,x,y,z,residual,n_cameras,x_filtered,y_filtered,z_filtered,"
        "sigma_x,sigma_y,sigma_z,dropped",
        "0.500000,A,1.0000,2.0000,3.0000,0.2500,2,,,,0.0100,0.0200,0.1250,cam3",
        "0.500000,B,,,,,0,,,,,,,",
    ]


def test_the_spec_columns_alone(tmp_path):
    (tmp_path / "p.csv").write_text("time,target,x,y,z,residual,n_cameras\n0.2,B,1,2,3,0.1,2\n0.1,A,4,5,6,0.2,3\n")
    back = read_points3d_csv(tmp_path / "p.csv")
    assert back.times.tolist() == [0.1, 0.2] and back.names == ("B", "A")
    assert back.n_cameras.tolist() == [[0, 3], [2, 0]]  # a pair absent from the file: no point
    assert np.isnan(back.points[0, 0]).all() and back.points[0, 1].tolist() == [4, 5, 6]
    assert np.isnan(back.filtered).all() and back.sigma is None and back.dropped is None and back.cameras is None


@pytest.mark.parametrize("rows, message", [
    ("0.1,A,1,2,3,0.1,2,\n0.1,A,1,2,3,0.1,2,\n", r"p.csv:3: time 0.1 and target A appear twice"),
    (",A,1,2,3,0.1,2,\n", r"p.csv:2: empty time"),
    ("0.1,A,1,2,3,0.1,two,\n", r"p.csv:2: column n_cameras holds 'two', not an integer"),
    ("0.1,A,1,2,3,0.1,2,cam9\n", r"p.csv:2: dropped names camera 'cam9', not one of cam1, cam2"),
])
def test_rejections_name_the_line(tmp_path, rows, message):
    (tmp_path / "p.csv").write_text("time,target,x,y,z,residual,n_cameras,dropped\n" + rows)
    with pytest.raises(ConfigError, match=message):
        read_points3d_csv(tmp_path / "p.csv", cameras=("cam1", "cam2"))


def test_inconsistent_values_are_refused(tmp_path):
    points = _points(np.random.default_rng(2), ["A", "B"], 4)
    with pytest.raises(InputError, match=r"residual has shape \(4, 1\), expected \(4, 2\)"):
        write_points3d_csv(tmp_path / "p.csv", Points3D(**{**points.__dict__, "residual": np.zeros((4, 1))}))
    with pytest.raises(InputError, match="unique"):
        write_points3d_csv(tmp_path / "p.csv", Points3D(**{**points.__dict__, "names": ("A", "A")}))
    with pytest.raises(InputError, match="needs the cameras' names"):
        write_points3d_csv(tmp_path / "p.csv", Points3D(**{**points.__dict__, "cameras": None}))
    assert not (tmp_path / "p.csv").exists()


def test_empty_round_trip(tmp_path):
    empty = Points3D(np.empty(0), (), np.empty((0, 0, 3)), np.empty((0, 0)), np.empty((0, 0), int),
                     np.empty((0, 0, 3)), None)
    write_points3d_csv(tmp_path / "p.csv", empty)
    back = read_points3d_csv(tmp_path / "p.csv")
    assert back.points.shape == (0, 0, 3) and back.names == ()
