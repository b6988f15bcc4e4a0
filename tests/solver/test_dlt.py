"""DLT calibration (eq. (2)) and projection (eq. (1)) against exact ground truth."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver import THESIS_STRUCTURE, CalibrationError, DLTCamera, InputError, calibrate_dlt, project

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def control_points(rng, count):
    """``count`` random points in a 60-unit box (non-coplanar with certainty)."""
    return rng.uniform(-30.0, 30.0, size=(count, 3))


def thesis_equation_2(object_points, image_points):
    """The thesis's own 11-parameter least squares of eq. (2), unnormalised."""
    x, y, z = object_points.T
    u, v = image_points.T
    zero, one = np.zeros_like(x), np.ones_like(x)
    rows_u = np.column_stack([x, y, z, one, -u * x, -u * y, -u * z, zero, zero, zero, zero])
    rows_v = np.column_stack([zero, zero, zero, zero, -v * x, -v * y, -v * z, x, y, z, one])
    design = np.vstack([rows_u, rows_v])
    return np.linalg.lstsq(design, np.concatenate([u, v]), rcond=None)[0]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=SEEDS, count=st.integers(min_value=6, max_value=40))
def test_exact_data_recovers_camera(make_camera, seed, count):
    rng = np.random.default_rng(seed)
    truth = make_camera(rng, rng.uniform(0, 2 * np.pi))
    xyz = control_points(rng, count)
    uv = project(truth, xyz)
    camera = calibrate_dlt(xyz, uv)
    assert np.nanmax(camera.residuals) < 1e-6
    assert camera.rms < 1e-6
    fresh = control_points(rng, 100) * 1.5
    assert np.abs(project(camera, fresh) - project(truth, fresh)).max() < 1e-6
    np.testing.assert_allclose(camera.coefficients, truth.coefficients,
                               rtol=1e-6, atol=1e-9 * np.abs(truth.coefficients).max())


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=SEEDS)
def test_same_answer_as_thesis_equation_2_on_exact_data(make_camera, seed):
    rng = np.random.default_rng(seed)
    truth = make_camera(rng, rng.uniform(0, 2 * np.pi))
    xyz = control_points(rng, 12)
    uv = project(truth, xyz)
    ours = calibrate_dlt(xyz, uv).coefficients
    thesis = thesis_equation_2(xyz, uv)
    np.testing.assert_allclose(ours, thesis, rtol=1e-5, atol=1e-8 * np.abs(thesis).max())


def test_coefficient_order_is_thesis_order():
    # U = (Ax+By+Cz+D)/(Ex+Fy+Gz+1), V = (Hx+Jy+Kz+L)/(...) with known values
    coefficients = np.array([10.0, 1.0, 2.0, 300.0, 0.001, 0.002, 0.003,
                             -1.0, 12.0, 0.5, 200.0])
    camera = DLTCamera.from_coefficients(coefficients)
    point = np.array([1.0, 2.0, 3.0])
    denominator = 0.001 + 0.004 + 0.009 + 1.0
    expected = np.array([(10 + 2 + 6 + 300) / denominator, (-1 + 24 + 1.5 + 200) / denominator])
    np.testing.assert_allclose(project(camera, point), expected, rtol=1e-14)
    np.testing.assert_array_equal(camera.matrix[2], [0.001, 0.002, 0.003, 1.0])
    xyz = control_points(np.random.default_rng(3), 10)
    recovered = calibrate_dlt(xyz, project(camera, xyz))
    np.testing.assert_allclose(recovered.coefficients, coefficients, rtol=1e-9, atol=1e-12)


def test_thesis_structure_calibrates_exactly(make_camera):
    rng = np.random.default_rng(11)
    truth = make_camera(rng, 0.7)
    uv = project(truth, THESIS_STRUCTURE.points)
    camera = calibrate_dlt(THESIS_STRUCTURE.points, uv)
    assert camera.rms < 1e-8
    np.testing.assert_allclose(camera.centre, truth.centre, rtol=1e-8)


def test_nan_rows_are_ignored_and_reported_nan(make_camera):
    rng = np.random.default_rng(5)
    truth = make_camera(rng, 1.0)
    xyz = control_points(rng, 12)
    uv = project(truth, xyz) + rng.normal(0, 0.3, size=(12, 2))
    clean = calibrate_dlt(xyz[3:], uv[3:])
    uv_missing = uv.copy()
    uv_missing[0] = np.nan
    uv_missing[1, 0] = np.nan
    xyz_missing = xyz.copy()
    xyz_missing[2, 2] = np.nan
    camera = calibrate_dlt(xyz_missing, uv_missing)
    assert np.isnan(camera.residuals[:3]).all()
    np.testing.assert_allclose(camera.coefficients, clean.coefficients, rtol=1e-12)
    np.testing.assert_allclose(camera.residuals[3:], clean.residuals, rtol=1e-10)


def test_residuals_are_pixel_distances(make_camera):
    rng = np.random.default_rng(8)
    truth = make_camera(rng, 2.0)
    xyz = control_points(rng, 20)
    uv = project(truth, xyz) + rng.normal(0, 0.5, size=(20, 2))
    camera = calibrate_dlt(xyz, uv)
    np.testing.assert_allclose(camera.residuals,
                               np.linalg.norm(project(camera, xyz) - uv, axis=1))
    # 20 points, 11 parameters: the fit absorbs part of the 0.5 px noise
    assert 0.2 < camera.rms < 0.8


def test_project_shapes_and_nan():
    coefficients = np.arange(1.0, 12.0) * 1e-3 + [1, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0]
    camera = DLTCamera.from_coefficients(coefficients)
    points = np.zeros((4, 5, 3))
    points[1, 2] = np.nan
    out = project(camera, points)
    assert out.shape == (4, 5, 2)
    assert np.isnan(out[1, 2]).all()
    assert np.isfinite(np.delete(out.reshape(-1, 2), 7, axis=0)).all()
    assert project(camera, np.zeros(3)).shape == (2,)


def test_project_in_principal_plane_is_nan():
    camera = DLTCamera.from_coefficients([1, 0, 0, 0, 0, 0, 1.0, 0, 1, 0, 0])
    assert np.isnan(project(camera, [0.0, 0.0, -1.0])).all()


@pytest.mark.parametrize("count", [0, 3, 5])
def test_too_few_points(count):
    xyz = control_points(np.random.default_rng(1), count)
    with pytest.raises(CalibrationError, match="usable control points"):
        calibrate_dlt(xyz, xyz[:, :2])


def test_too_few_after_nan():
    rng = np.random.default_rng(2)
    xyz = control_points(rng, 8)
    uv = rng.uniform(0, 500, size=(8, 2))
    uv[:3] = np.nan
    with pytest.raises(CalibrationError, match="only 5 usable"):
        calibrate_dlt(xyz, uv)


def test_coplanar_points(make_camera):
    rng = np.random.default_rng(4)
    xyz = control_points(rng, 12)
    xyz[:, 2] = 0.3 * xyz[:, 0] - 0.2 * xyz[:, 1] + 5.0
    uv = project(make_camera(rng, 0.0), xyz)
    with pytest.raises(CalibrationError, match="coplanar"):
        calibrate_dlt(xyz, uv)


def test_collinear_points(make_camera):
    rng = np.random.default_rng(6)
    xyz = np.outer(rng.uniform(-10, 10, 8), [1.0, 2.0, -0.5])
    uv = project(make_camera(rng, 0.0), xyz)
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_dlt(xyz, uv)


def test_collinear_image_points():
    xyz = control_points(np.random.default_rng(7), 8)
    uv = np.column_stack([np.arange(8.0), 2 * np.arange(8.0)])
    with pytest.raises(CalibrationError, match="image points are collinear"):
        calibrate_dlt(xyz, uv)


def test_near_singular_system():
    # six points, two of them identical: 10 independent equations for 11 unknowns
    rng = np.random.default_rng(9)
    xyz = control_points(rng, 6)
    xyz[5] = xyz[4]
    uv = rng.uniform(0, 500, size=(6, 2))
    uv[5] = uv[4]
    with pytest.raises(CalibrationError, match="near-singular"):
        calibrate_dlt(xyz, uv)


def test_origin_in_principal_plane_cannot_be_scaled():
    with pytest.raises(CalibrationError, match="principal plane"):
        DLTCamera.from_matrix([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]])


@pytest.mark.parametrize("xyz_shape, uv_shape", [((6, 2), (6, 2)), ((6, 3), (5, 2)),
                                                  ((6, 3), (6, 3)), ((18,), (6, 2))])
def test_bad_shapes(xyz_shape, uv_shape):
    with pytest.raises(InputError):
        calibrate_dlt(np.ones(xyz_shape), np.ones(uv_shape))


def test_infinite_input_rejected():
    xyz = control_points(np.random.default_rng(1), 8)
    uv = xyz[:, :2].copy()
    uv[0, 0] = np.inf
    with pytest.raises(InputError, match="infinite"):
        calibrate_dlt(xyz, uv)


def test_camera_is_immutable_and_checked():
    camera = DLTCamera.from_coefficients(np.ones(11))
    with pytest.raises(ValueError):
        camera.coefficients[0] = 2.0
    with pytest.raises(InputError, match="shape"):
        DLTCamera.from_coefficients(np.ones(10))
    with pytest.raises(InputError, match="NaN"):
        DLTCamera.from_coefficients([np.nan] + [1.0] * 10)
    with pytest.raises(InputError, match="DLTCamera"):
        project(np.ones(11), np.zeros(3))
    assert np.isnan(camera.rms)


def test_from_pinhole_matches_matrix():
    k = np.array([[800.0, 1.0, 320.0], [0, 780.0, 240.0], [0, 0, 1]])
    rotation = np.eye(3)
    translation = np.array([0.0, 0.0, 200.0])
    camera = DLTCamera.from_pinhole(k, rotation, translation)
    np.testing.assert_allclose(project(camera, [0.0, 0.0, 0.0]), [320.0, 240.0])
    np.testing.assert_allclose(project(camera, [20.0, 10.0, 0.0]),
                               [320 + (800 * 20 + 10) / 200, 240 + 780 * 10 / 200])
    np.testing.assert_allclose(camera.centre, [0.0, 0.0, -200.0])


def test_conditioning_reports_weak_calibrations(make_camera):
    rng = np.random.default_rng(15)
    truth = make_camera(rng, 0.3)
    spread = rng.uniform(-30, 30, size=(12, 3))
    nearly_flat = spread * [1.0, 1.0, 0.01]          # 0.6 units thick, 60 wide
    good = calibrate_dlt(spread, project(truth, spread))
    weak = calibrate_dlt(nearly_flat, project(truth, nearly_flat))
    assert 0 < weak.conditioning < good.conditioning / 10
    assert np.isnan(DLTCamera.from_coefficients(truth.coefficients).conditioning)
