"""The standard error of the 3D points against known truth: 2 sigma covers about 95 %."""

import numpy as np
import pytest

from benchmarks.bench_uncertainty import synthetic_trial
from solver import DLTCamera, InputError, intersect, project, propagate_pixel_noise
from tracker.stages.reconstruct import intersect_with_uncertainty


@pytest.mark.parametrize("n_cameras", [2, 4])
def test_two_sigma_covers_90_to_98_percent(n_cameras):
    """Calibrated from noisy control points, noisy detections: pooled over 8 random trials."""
    rng = np.random.default_rng(100 + n_cameras)
    trials = [synthetic_trial(rng, n_cameras, n_points=400) for _ in range(8)]
    coverage = sum(t[0] for t in trials) / sum(t[1] for t in trials)
    assert 0.90 <= coverage <= 0.98
    assert np.mean([t[2] for t in trials]) == pytest.approx(1.0, abs=0.1)  # pixel noise found


def test_sigma_follows_the_noise_and_is_nan_without_a_point():
    rng = np.random.default_rng(7)
    cameras = []
    for azimuth in np.radians([0.0, 90.0]):
        c = np.array([300 * np.cos(azimuth), 300 * np.sin(azimuth), 50.0])
        forward = -c / np.linalg.norm(c)
        right = np.cross(forward, [0, 0, 1.0]); right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])
        k = np.array([[1000.0, 0, 640], [0, 1000, 512], [0, 0, 1]])
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ c))
    points = rng.uniform(-20, 20, (2000, 3))
    clean = np.stack([project(c, points) for c in cameras])
    sigmas = []
    for noise in (0.1, 0.4):
        image = clean + rng.normal(0, noise, clean.shape)
        image[1, :10] = np.nan
        result, found, sigma = intersect_with_uncertainty(cameras, image)
        assert found == pytest.approx([noise, noise], rel=0.1)   # no calibration residuals: detection only
        assert np.isnan(sigma[:10]).all() and np.isfinite(sigma[10:]).all()
        sigmas.append(np.median(sigma[10:], axis=0))
    np.testing.assert_allclose(sigmas[1] / sigmas[0], 4.0, rtol=0.15)


def test_per_camera_noise_in_the_propagation(make_rig):
    """Noise in one camera only: the covariance is that camera's share, and scalars still work."""
    rng = np.random.default_rng(2)
    cameras = make_rig(rng, 3)
    points = rng.uniform(-20, 20, (20000, 3))
    clean = np.stack([project(c, points) for c in cameras])
    noisy = clean.copy()
    noisy[1] += rng.normal(0, 0.5, noisy[1].shape)
    error = intersect(cameras, noisy).points - points
    covariance = propagate_pixel_noise(cameras, clean, points, [0.0, 0.5, 0.0])
    measured = np.mean(np.sum(error**2, axis=1))
    assert measured == pytest.approx(np.mean(np.trace(covariance, axis1=1, axis2=2)), rel=0.05)
    np.testing.assert_allclose(propagate_pixel_noise(cameras, clean[:, :5], points[:5], [0.3] * 3),
                               propagate_pixel_noise(cameras, clean[:, :5], points[:5], 0.3))
    with pytest.raises(InputError, match="sigma_px"):
        propagate_pixel_noise(cameras, clean[:, :5], points[:5], [0.3, 0.3])
