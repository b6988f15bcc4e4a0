"""Outlier rays and pixel noise (solver/rays.py) against synthetic scenes with known noise."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import look_at_rotation
from solver import (DLTCamera, InputError, calibrate_dlt, calibration_noise, detection_noise,
                    intersect, outlier_rays, project)
from solver.rays import drop_outliers, noise_array

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def observe(cameras, points):
    return np.stack([project(camera, points) for camera in cameras])


def ring_rig(rng, n_cameras, focal=1000.0):
    """``n_cameras`` alike cameras 300 cm from the volume, 60 deg apart in azimuth."""
    cameras = []
    for index in range(n_cameras):
        azimuth = np.radians(60.0 * index + rng.uniform(-10, 10))
        centre = 300.0 * np.array([np.cos(azimuth), np.sin(azimuth), rng.uniform(0.1, 0.4)])
        rotation = look_at_rotation(centre, rng.uniform(-5, 5, 3), rng.uniform(-0.1, 0.1))
        k = np.array([[focal, 0, 640], [0, focal, 400], [0, 0, 1.0]])
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ centre))
    return cameras


def noisy_scene(make_rig, seed, n_cameras, count, sigma):
    """Random rig, points in the volume, their pixels with ``sigma`` px noise; and the rng."""
    rng = np.random.default_rng(seed)
    cameras = make_rig(rng, n_cameras)
    points = rng.uniform(-30, 30, size=(count, 3))
    image = observe(cameras, points) + rng.normal(0, sigma, size=(n_cameras, count, 2))
    return rng, cameras, image


def trial_with_wrong_blob(rng, cameras, sigma, frames=200, targets=5, bad_camera=2,
                          bad_frames=slice(50, 70)):
    """Targets moving in the volume; in ``bad_frames`` camera ``bad_camera`` sees target 1
    where target 2 is (a wrong blob). Returns truth (T, P, 3), image points (C, T*P, 2)
    and the mask (T*P,) of the wrong rays."""
    start = rng.uniform(-20, 20, size=(1, targets, 3))
    path = np.cumsum(rng.normal(0, 0.5, size=(frames, targets, 3)), axis=0)
    truth = start + path
    flat = truth.reshape(-1, 3)
    image = observe(cameras, flat) + rng.normal(0, sigma, size=(len(cameras), flat.shape[0], 2))
    wrong = np.zeros((frames, targets), dtype=bool)
    wrong[bad_frames, 1] = True
    wrong = wrong.reshape(-1)
    other = np.roll(truth, -1, axis=1).reshape(-1, 3)          # target 2 where target 1 is
    image[bad_camera, wrong] = project(cameras[bad_camera], other[wrong]) + rng.normal(
        0, sigma, size=(int(wrong.sum()), 2))
    return truth, image, wrong


def test_wrong_blob_ray_is_dropped_and_clean_rays_kept():
    rng = np.random.default_rng(13)
    cameras = ring_rig(rng, 4)
    sigma = 0.3
    truth, image, wrong = trial_with_wrong_blob(rng, cameras, sigma)
    result = intersect(cameras, image, noise_px=sigma)
    assert result.dropped[2, wrong].mean() >= 0.95
    clean_drops = result.dropped[:, ~wrong].any(axis=0)
    assert clean_drops.mean() <= 0.01
    error = np.linalg.norm(result.points - truth.reshape(-1, 3), axis=1)
    rms_wrong = np.sqrt(np.mean(error[wrong] ** 2))
    rms_clean = np.sqrt(np.mean(error[~wrong] ** 2))
    assert rms_wrong <= 1.5 * rms_clean
    assert (result.n_cameras[wrong & result.dropped[2]] == 3).all()
    # Without the test the wrong blob pulls the points far off.
    plain = intersect(cameras, image)
    plain_error = np.linalg.norm(plain.points - truth.reshape(-1, 3), axis=1)
    assert np.sqrt(np.mean(plain_error[wrong] ** 2)) > 5 * rms_clean


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=SEEDS, n_cameras=st.integers(3, 5))
def test_after_a_drop_the_point_is_the_other_cameras_intersection(make_rig, seed, n_cameras):
    rng, cameras, image = noisy_scene(make_rig, seed, n_cameras, 300, 0.2)
    bad = rng.random(300) < 0.2
    image[0, bad] += rng.choice([-1, 1], size=(int(bad.sum()), 2)) * rng.uniform(15, 60, (int(bad.sum()), 2))
    result = intersect(cameras, image, noise_px=0.2)
    assert (result.n_cameras >= 2).all()
    assert (result.n_cameras + result.dropped.sum(axis=0) == n_cameras).all()
    for c in range(n_cameras):
        rows = np.flatnonzero(result.dropped[c])
        if rows.size == 0:
            continue
        others = [k for k in range(n_cameras) if k != c]
        kept = np.where(result.dropped[:, rows, None], np.nan, image[:, rows])
        alone = intersect([cameras[k] for k in others], kept[others])
        np.testing.assert_allclose(result.points[rows], alone.points, rtol=1e-9, atol=1e-9)
    # Three cameras cannot always tell which ray is wrong (an offset along an
    # epipolar line leaves two pairs consistent); four or more can.
    assert result.dropped[0, bad].mean() >= (0.95 if n_cameras > 3 else 0.85)


@settings(max_examples=10, deadline=None, derandomize=True)
@given(seed=SEEDS, n_cameras=st.integers(3, 5))
def test_screen_drops_the_same_rays_as_testing_every_point(make_rig, seed, n_cameras):
    rng, cameras, image = noisy_scene(make_rig, seed, n_cameras, 2000, 0.5)
    bad = rng.random(2000) < 0.05
    image[1, bad] += rng.normal(0, 4.0, size=(int(bad.sum()), 2))
    image[2, rng.random(2000) < 0.1] = np.nan
    coefficients = np.stack([c.coefficients for c in cameras])
    seen = np.isfinite(image).all(axis=2)
    variance = np.full(n_cameras, 0.25)
    options = dict(significance=1e-3, min_px=0.0, block_size=512)
    screened = intersect(cameras, image, noise_px=0.5, significance=1e-3, min_outlier_px=0.0).dropped
    every = drop_outliers(coefficients, image, seen, np.full(2000, np.inf), variance, **options)
    assert (screened == every).all()
    assert screened[1, bad].any()


def test_false_drops_follow_the_significance():
    """On pure noise, drops happen at about the chosen rate and never beyond C times it."""
    rng = np.random.default_rng(5)
    cameras = ring_rig(rng, 4)
    points = rng.uniform(-30, 30, size=(40000, 3))
    image = observe(cameras, points) + rng.normal(0, 0.5, size=(4, 40000, 2))
    for significance in (1e-2, 1e-3):
        dropped = outlier_rays(cameras, image, 0.5, significance=significance, min_px=0.0)
        rate = dropped.any(axis=0).mean()
        assert significance < rate < 4 * significance


def test_two_cameras_and_no_noise_leave_intersect_unchanged(make_rig):
    rng = np.random.default_rng(3)
    cameras = make_rig(rng, 3)
    points = rng.uniform(-30, 30, size=(500, 3))
    image = observe(cameras, points) + rng.normal(0, 0.3, size=(3, 500, 2))
    image[0, :50] += 40.0
    two = intersect(cameras[:2], image[:2], noise_px=0.3)
    plain_two = intersect(cameras[:2], image[:2])
    assert not two.dropped.any() and two.dropped.shape == (2, 500)
    for name in ("points", "residual", "n_cameras", "conditioning"):
        assert np.array_equal(getattr(two, name), getattr(plain_two, name), equal_nan=True)
    image[2, :100] = np.nan                     # only two cameras there: nothing to test
    three = intersect(cameras, image, noise_px=0.3)
    assert not three.dropped[:, :100].any()
    assert three.dropped[0, 100:].sum() == 0    # the 40 px offset is in the two-camera part
    plain = intersect(cameras, image)
    assert not plain.dropped.any()


def test_bad_noise_is_an_input_error(make_rig):
    cameras = make_rig(np.random.default_rng(1), 3)
    image = np.zeros((3, 4, 2))
    for noise in (0.0, -1.0, np.nan, [0.5, 0.5]):
        with pytest.raises(InputError, match="noise_px"):
            intersect(cameras, image, noise_px=noise)
    with pytest.raises(InputError, match="significance"):
        intersect(cameras, image, noise_px=0.5, significance=1.5)
    assert noise_array(0.5, 3, "x").tolist() == [0.5, 0.5, 0.5]


@pytest.mark.parametrize("n_cameras", [2, 3, 4])
def test_detection_noise_recovers_the_pixel_noise(make_rig, n_cameras):
    rng = np.random.default_rng(40 + n_cameras)
    cameras = make_rig(rng, n_cameras)
    points = rng.uniform(-30, 30, size=(20000, 3))
    image = observe(cameras, points) + rng.normal(0, 0.4, size=(n_cameras, 20000, 2))
    image[0, :200] += 30.0                      # gross errors are left out
    estimate = detection_noise(cameras, image, intersect(cameras, image).points)
    assert estimate == pytest.approx(0.4, rel=0.1)


def test_calibration_noise_predicts_the_projection_error(make_camera):
    """Calibrated from control points with 0.5 px noise, the projection of points in the
    control volume is off by about calibration_noise (RMS over calibrations)."""
    rng = np.random.default_rng(8)
    truth = make_camera(rng, 0.3)
    control = rng.uniform(-30, 30, size=(12, 3))
    inside = rng.uniform(-25, 25, size=(200, 3))
    errors, predicted = [], []
    for _ in range(200):
        camera = calibrate_dlt(control, project(truth, control) + rng.normal(0, 0.5, (12, 2)))
        errors.append(((project(camera, inside) - project(truth, inside)) ** 2).mean())
        predicted.append(calibration_noise(camera) ** 2)
    assert np.sqrt(np.mean(errors)) == pytest.approx(np.sqrt(np.mean(predicted)), rel=0.3)
    assert calibration_noise(truth) == 0.0
