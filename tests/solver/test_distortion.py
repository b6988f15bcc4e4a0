"""Lens distortion (solver/lens.py, solver/distortion.py) against synthetic distorted cameras."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import look_at_rotation
from solver import (THESIS_STRUCTURE, CalibrationError, DLTCamera, InputError, LensDistortion,
                    calibrate_distorted, calibrate_dlt, fit_lens, intersect, project)

CONTROL = THESIS_STRUCTURE.points
AIM = CONTROL.mean(axis=0)


def camera(azimuth_deg, lens=None, f=2300.0, distance=270.0):
    """A standard-render-like camera (f 2300 px, 270 cm away, 1280 x 1024) with ``lens``."""
    azimuth = np.radians(azimuth_deg)
    centre = AIM + distance * np.array([np.cos(azimuth), np.sin(azimuth), 0.2])
    rotation = look_at_rotation(centre, AIM, 0.05)
    k = np.array([[f, 0, 643.0], [0, f, 509.0], [0, 0, 1.0]])
    ideal = DLTCamera.from_pinhole(k, rotation, -rotation @ centre)
    return DLTCamera.from_coefficients(ideal.coefficients, distortion=lens)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(k1=st.floats(-0.3, 0.1), k2=st.floats(-0.05, 0.1), p1=st.floats(-0.005, 0.005),
       p2=st.floats(-0.005, 0.005))
def test_undistort_inverts_distort(k1, k2, p1, p2):
    lens = LensDistortion((640.0, 512.0), 900.0, k1, k2, p1, p2)
    grid = np.stack(np.meshgrid(np.linspace(0, 1279, 17), np.linspace(0, 1023, 13)), -1).reshape(-1, 2)
    back = lens.undistort(lens.distort(grid))
    settled = np.isfinite(back).all(axis=1)
    assert settled.mean() > 0.9
    np.testing.assert_allclose(back[settled], grid[settled], atol=1e-6)


def test_zero_terms_are_the_identity_and_nan_stays_nan():
    lens = LensDistortion((640.0, 512.0), 900.0)
    uv = np.array([[10.0, 20.0], [np.nan, 3.0]])
    out = lens.distort(uv)
    np.testing.assert_allclose(out[0], [10.0, 20.0], atol=1e-9)
    assert np.isnan(out[1]).all()
    assert np.isnan(lens.undistort(uv)[1]).all()
    with pytest.raises(InputError, match="scale"):
        LensDistortion((0.0, 0.0), 0.0)


def test_known_k1_k2_are_recovered_from_exact_control_points():
    lens = LensDistortion((643.0, 509.0), 2300.0, k1=-0.2, k2=0.08)
    true = camera(30.0, lens)
    fitted = calibrate_distorted(CONTROL, project(true, CONTROL), ("k1", "k2"))
    assert fitted.distortion.k1 == pytest.approx(-0.2, abs=1e-6)
    assert fitted.distortion.k2 == pytest.approx(0.08, abs=1e-4)
    inside = np.random.default_rng(1).uniform(CONTROL.min(axis=0), CONTROL.max(axis=0), (200, 3))
    assert np.abs(project(fitted, inside) - project(true, inside)).max() < 1e-3
    assert fitted.rms < 1e-4


def test_fit_lens_chooses_k1_for_a_barrel_lens_and_the_dlt_without_one():
    rng = np.random.default_rng(5)
    noisy = lambda cam: project(cam, CONTROL) + rng.normal(0, 0.02, (12, 2))  # noqa: E731
    barrel = fit_lens(CONTROL, noisy(camera(20.0, LensDistortion((643.0, 509.0), 2300.0, k1=-0.2))))
    assert barrel.terms[:1] == ("k1",)
    assert barrel.camera.distortion.k1 == pytest.approx(-0.2, abs=0.03)
    assert barrel.rms_after_px < 0.5 * barrel.rms_before_px
    assert barrel.leave_out_px["DLT+k1"] < 0.5 * barrel.leave_out_px["DLT"]

    plain_uv = noisy(camera(100.0))
    plain = fit_lens(CONTROL, plain_uv)
    assert plain.terms == () and plain.camera.distortion is None
    assert np.array_equal(plain.camera.coefficients, calibrate_dlt(CONTROL, plain_uv).coefficients)


def test_too_few_points_fall_back_with_a_note():
    rng = np.random.default_rng(6)
    uv = project(camera(60.0, LensDistortion((643.0, 509.0), 2300.0, k1=-0.2)), CONTROL)
    uv[:5] = np.nan                                    # 7 points: 14 equations
    fit = fit_lens(CONTROL, uv + rng.normal(0, 0.02, uv.shape))
    assert len(fit.terms) < 4
    assert any("not used" in note for note in fit.notes)
    assert np.isnan(fit.leave_out_px.get("DLT+k1,k2,p1,p2", np.nan))
    with pytest.raises(CalibrationError, match="too few"):
        calibrate_distorted(CONTROL, uv, ("k1", "k2", "p1", "p2"))
    with pytest.raises(InputError, match="unknown term"):
        calibrate_distorted(CONTROL, uv, ("k3",))


def test_intersection_uses_the_same_lens_as_project():
    lenses = [LensDistortion((643.0, 509.0), 2300.0, k1=-0.2, k2=0.05, p1=1e-3),
              None, LensDistortion((643.0, 509.0), 2300.0, k1=-0.1)]
    cameras = [camera(a, lens) for a, lens in zip((0.0, 70.0, 140.0), lenses)]
    points = np.random.default_rng(2).uniform(-10, 40, (300, 3))
    image = np.stack([project(c, points) for c in cameras])
    result = intersect(cameras, image)
    np.testing.assert_allclose(result.points, points, atol=1e-6)
    assert result.residual.max() < 1e-6
    # Without the lens the same pixels miss: the model matters.
    bare = [DLTCamera.from_coefficients(c.coefficients) for c in cameras]
    assert intersect(bare, image).residual.max() > 0.1


def test_lens_residuals_reach_the_lens_and_never_exceed_the_linear_dlt():
    from solver.distortion import lens_residuals

    lens = LensDistortion((643.0, 509.0), 2300.0, k1=-0.25, k2=0.08)
    uv = project(camera(40.0, lens), CONTROL)
    linear = calibrate_dlt(CONTROL, uv).residuals
    assert np.sqrt(np.mean(linear**2)) > 0.05  # the lens is visible to the linear DLT
    right, settled = lens_residuals(CONTROL, uv)
    assert settled and right.max() < 1e-6  # and the terms take it away
    # a wrong assignment: residuals smaller than the linear DLT's, far from zero, and a
    # fit stopped early bounds the settled one from above
    swapped = uv[[1, 0, *range(2, 12)]]
    wrong, settled = lens_residuals(CONTROL, swapped)
    stopped, halted = lens_residuals(CONTROL, swapped, max_evaluations=3)
    assert settled and not halted
    assert np.sum(wrong**2) <= np.sum(stopped**2) <= np.sum(calibrate_dlt(CONTROL, swapped).residuals**2) + 1e-9
    assert np.sqrt(np.mean(wrong**2)) > 1.0
    # too few equations for the terms: the linear DLT's, unseen points NaN
    few = uv.copy()
    few[6:] = np.nan
    np.testing.assert_array_equal(lens_residuals(CONTROL, few)[0], calibrate_dlt(CONTROL, few).residuals)
