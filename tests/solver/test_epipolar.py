"""Epipolar lines of two DLT cameras against exact projections of known points."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver import DLTCamera, InputError, distance_to_line, epipolar_line, fundamental_matrix, project

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=SEEDS)
def test_every_point_of_the_ray_lies_on_the_line(make_rig, seed):
    rng = np.random.default_rng(seed)
    first, second = make_rig(rng, 2)
    points = rng.uniform(-30, 30, size=(20, 3))
    line = epipolar_line(first, project(first, points), second)
    assert np.allclose(np.hypot(line[:, 0], line[:, 1]), 1.0)
    assert np.abs(distance_to_line(line, project(second, points))).max() < 1e-6
    # the whole ray of one pixel maps to one line: points along it stay on it
    centre = first.centre
    along = centre + np.outer(rng.uniform(0.2, 3.0, 10), points[0] - centre)
    assert np.abs(distance_to_line(line[0], project(second, along))).max() < 1e-6


def test_a_point_off_the_ray_is_off_the_line_by_its_pixel_distance(make_rig):
    rng = np.random.default_rng(7)
    first, second = make_rig(rng, 2)
    point = np.array([1.0, 2.0, 3.0])
    line = epipolar_line(first, project(first, point), second)
    image = project(second, point)
    normal = line[:2]
    assert distance_to_line(line, image + 4.0 * normal) == pytest.approx(4.0, abs=1e-6)


def test_fundamental_matrix_satisfies_the_epipolar_constraint(make_rig):
    rng = np.random.default_rng(3)
    first, second = make_rig(rng, 2)
    f = fundamental_matrix(first, second)
    points = rng.uniform(-20, 20, size=(15, 3))
    x1 = np.column_stack([project(first, points), np.ones(15)])
    x2 = np.column_stack([project(second, points), np.ones(15)])
    assert np.linalg.matrix_rank(f, tol=1e-9) == 2
    assert np.abs(np.einsum("ni,ij,nj->n", x2, f, x1)).max() < 1e-9 * np.abs(f).sum() * np.abs(x1).max() ** 2


def test_nan_pixel_gives_nan_line(make_rig):
    first, second = make_rig(np.random.default_rng(1), 2)
    line = epipolar_line(first, [[np.nan, 3.0], [10.0, 20.0]], second)
    assert np.isnan(line[0]).all() and np.isfinite(line[1]).all()


def test_cameras_with_one_centre_have_no_epipolar_geometry():
    k = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    a = DLTCamera.from_pinhole(k, np.eye(3), np.array([0.0, 0, 100]))
    turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    b = DLTCamera.from_pinhole(k, turn, turn @ np.array([0.0, 0, 100]))
    with pytest.raises(InputError, match="share their centre"):
        fundamental_matrix(a, b)


def test_bad_shape_is_rejected(make_rig):
    first, second = make_rig(np.random.default_rng(2), 2)
    with pytest.raises(InputError, match="shape"):
        epipolar_line(first, [1.0, 2.0, 3.0], second)
