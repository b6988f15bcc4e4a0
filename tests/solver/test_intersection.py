"""Intersection (eq. (5)) against exact synthetic scenes, noise bounds, NaN and degeneracy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver import (DLTCamera, InputError, Intersection, calibrate_dlt, intersect, project,
                    propagate_pixel_noise)

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)
WEIGHTINGS = st.sampled_from(["equal", "reprojection"])


def observe(cameras, points):
    return np.stack([project(camera, points) for camera in cameras])


def calibrated_rig(make_rig, rng, n_cameras):
    """Cameras calibrated by :func:`calibrate_dlt` from exact control points."""
    truth = make_rig(rng, n_cameras)
    control = rng.uniform(-30, 30, size=(12, 3))
    return [calibrate_dlt(control, project(camera, control)) for camera in truth]


@settings(max_examples=50, deadline=None, derandomize=True)
@given(seed=SEEDS, n_cameras=st.integers(2, 5), weighting=WEIGHTINGS)
def test_exact_data_intersects_back(make_rig, seed, n_cameras, weighting):
    rng = np.random.default_rng(seed)
    cameras = calibrated_rig(make_rig, rng, n_cameras)
    points = rng.uniform(-45, 45, size=(200, 3))
    result = intersect(cameras, observe(cameras, points), weighting=weighting)
    scale = np.abs(points).max()
    assert np.abs(result.points - points).max() < 1e-6 * scale
    assert result.residual.max() < 1e-6
    assert (result.n_cameras == n_cameras).all()
    assert not result.ill_conditioned.any()


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=SEEDS, n_cameras=st.integers(2, 4), weighting=WEIGHTINGS)
def test_noise_within_first_order_bound(make_rig, seed, n_cameras, weighting):
    """|dX| <= 1.5 ||G||_2 |du|, G the first-order gain (propagate_pixel_noise)."""
    rng = np.random.default_rng(seed)
    cameras = make_rig(rng, n_cameras)
    points = rng.uniform(-30, 30, size=(300, 3))
    clean = observe(cameras, points)
    noise = rng.normal(0.0, 0.5, size=clean.shape)
    result = intersect(cameras, clean + noise, weighting=weighting)
    error = np.linalg.norm(result.points - points, axis=1)
    covariance = propagate_pixel_noise(cameras, clean, points, sigma_px=1.0,
                                       weighting=weighting)
    gain = np.sqrt(np.linalg.eigvalsh(covariance)[:, -1])
    noise_norm = np.linalg.norm(noise, axis=(0, 2))
    assert (error <= 1.5 * gain * noise_norm).all()


def test_noise_statistics_match_covariance(make_rig):
    """Mean squared error equals the trace of the first-order covariance."""
    rng = np.random.default_rng(21)
    cameras = make_rig(rng, 3)
    points = rng.uniform(-30, 30, size=(20000, 3))
    clean = observe(cameras, points)
    sigma = 0.5
    for weighting in ("equal", "reprojection"):
        result = intersect(cameras, clean + rng.normal(0, sigma, clean.shape),
                           weighting=weighting)
        covariance = propagate_pixel_noise(cameras, clean, points, sigma, weighting=weighting)
        squared = np.sum((result.points - points) ** 2, axis=1)
        ratio = squared.mean() / np.trace(covariance, axis1=1, axis2=2).mean()
        assert 0.95 < ratio < 1.05
        # reprojection residual of a 3-camera point: 6 measurements, 3 unknowns
        rms = np.sqrt(np.mean(result.residual**2))
        assert abs(rms - sigma * np.sqrt(3 / 3)) < 0.05


def test_reprojection_weighting_helps_when_depths_differ():
    """Near camera far from the origin: image-space weighting gives the smaller 3D error."""
    rng = np.random.default_rng(3)
    k = np.array([[1500.0, 0, 500], [0, 1500, 400], [0, 0, 1]])
    cameras = []
    for centre in ([0.0, -300.0, 0.0], [300.0, 0.0, 0.0], [-60.0, 60.0, 0.0]):
        forward = -np.asarray(centre) / np.linalg.norm(centre)
        right = np.cross(forward, [0, 0, 1.0])
        right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ centre))
    points = rng.uniform(-25, 25, size=(20000, 3))
    clean = observe(cameras, points)
    noisy = clean + rng.normal(0, 0.5, clean.shape)
    errors = {w: np.sqrt(np.mean(np.sum((intersect(cameras, noisy, weighting=w).points
                                         - points) ** 2, axis=1)))
              for w in ("equal", "reprojection")}
    assert errors["reprojection"] < errors["equal"]


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=SEEDS, n_cameras=st.integers(2, 4), missing=st.floats(0.0, 0.9))
def test_nan_in_gives_nan_out_never_garbage(make_rig, seed, n_cameras, missing):
    rng = np.random.default_rng(seed)
    cameras = make_rig(rng, n_cameras)
    points = rng.uniform(-30, 30, size=(150, 3))
    observed = observe(cameras, points)
    hidden = rng.random(observed.shape[:2]) < missing
    observed[hidden] = np.nan
    half = rng.random(observed.shape[:2]) < 0.1
    observed[half, 0] = np.nan          # a single NaN coordinate hides the point too
    result = intersect(cameras, observed)
    seen = np.isfinite(observed).all(axis=2).sum(axis=0)
    np.testing.assert_array_equal(result.n_cameras, seen)
    solved = seen >= 2
    assert np.isnan(result.points[~solved]).all()
    assert np.isnan(result.residual[~solved]).all()
    assert np.abs(result.points[solved] - points[solved]).max(initial=0) < 1e-7
    assert not result.ill_conditioned[~solved].any()


def test_identical_cameras_are_flagged_not_garbage(make_camera):
    rng = np.random.default_rng(4)
    camera = make_camera(rng, 0.0)
    other = make_camera(rng, 2.0)
    points = rng.uniform(-30, 30, size=(10, 3))
    observed = observe([camera, camera, other], points)
    observed[2, :5] = np.nan            # first five seen only by the two identical cameras
    result = intersect([camera, camera, other], observed)
    assert result.ill_conditioned[:5].all()
    assert np.isnan(result.points[:5]).all()
    assert np.isnan(result.residual[:5]).all()
    assert (result.n_cameras[:5] == 2).all()
    assert not result.ill_conditioned[5:].any()
    np.testing.assert_allclose(result.points[5:], points[5:], atol=1e-8)


def test_near_parallel_rays_flagged_by_conditioning(make_camera):
    """Two cameras 0.01 degree apart as seen from the point."""
    k = np.array([[1000.0, 0, 500], [0, 1000, 400], [0, 0, 1]])
    angle = np.radians(0.01)
    cameras = []
    for sign in (-1, 1):
        centre = 300.0 * np.array([np.sin(sign * angle / 2), -np.cos(angle / 2), 0.0])
        forward = -centre / np.linalg.norm(centre)
        right = np.cross(forward, [0, 0, 1.0])
        right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ centre))
    result = intersect(cameras, observe(cameras, np.zeros((1, 3))))
    assert 0.84 * np.sin(angle) ** 2 == pytest.approx(result.conditioning[0], rel=0.01)
    assert result.ill_conditioned[0] and np.isnan(result.points[0]).all()
    relaxed = intersect(cameras, observe(cameras, np.zeros((1, 3))), min_conditioning=0.0)
    assert not relaxed.ill_conditioned[0]


def test_block_size_does_not_change_results(make_rig):
    rng = np.random.default_rng(12)
    cameras = make_rig(rng, 3)
    observed = observe(cameras, rng.uniform(-30, 30, size=(1000, 3)))
    observed += rng.normal(0, 0.5, observed.shape)
    observed[0, ::3] = np.nan
    whole = intersect(cameras, observed, block_size=5000)
    pieces = intersect(cameras, observed, block_size=7)
    np.testing.assert_array_equal(whole.n_cameras, pieces.n_cameras)
    np.testing.assert_allclose(whole.points, pieces.points, rtol=1e-12)
    np.testing.assert_allclose(whole.residual, pieces.residual, rtol=1e-9)


def test_empty_input(make_rig):
    cameras = make_rig(np.random.default_rng(0), 2)
    result = intersect(cameras, np.empty((2, 0, 2)))
    assert result.points.shape == (0, 3) and result.n_cameras.shape == (0,)


def test_result_is_read_only(make_rig):
    rng = np.random.default_rng(1)
    cameras = make_rig(rng, 2)
    result = intersect(cameras, observe(cameras, np.zeros((3, 3))))
    assert isinstance(result, Intersection)
    with pytest.raises(ValueError):
        result.points[0, 0] = 1.0


@pytest.mark.parametrize("shape", [(2, 5), (2, 5, 3), (3, 5, 2), (2, 5, 2, 1)])
def test_bad_shapes(make_rig, shape):
    cameras = make_rig(np.random.default_rng(0), 2)
    with pytest.raises(InputError):
        intersect(cameras, np.zeros(shape))


def test_bad_arguments(make_rig):
    cameras = make_rig(np.random.default_rng(0), 2)
    with pytest.raises(InputError, match="at least 2 cameras"):
        intersect(cameras[:1], np.zeros((1, 4, 2)))
    with pytest.raises(InputError, match="inf"):
        intersect(cameras, np.full((2, 4, 2), np.inf))
    with pytest.raises(InputError, match="weighting"):
        intersect(cameras, np.zeros((2, 4, 2)), weighting="fancy")
    with pytest.raises(InputError, match="DLTCamera"):
        intersect([cameras[0], np.ones(11)], np.zeros((2, 4, 2)))
    with pytest.raises(InputError, match="block_size"):
        intersect(cameras, np.zeros((2, 4, 2)), block_size=0)


def test_propagation_nan_where_undefined(make_camera):
    rng = np.random.default_rng(14)
    camera, other = make_camera(rng, 0.0), make_camera(rng, 2.0)
    points = rng.uniform(-30, 30, size=(4, 3))
    observed = observe([camera, camera, other], points)
    observed[2, 0] = np.nan             # point 0: only the two identical cameras
    observed[:2, 1] = np.nan            # point 1: one camera
    points_in = points.copy()
    points_in[2] = np.nan               # point 2: no point
    covariance = propagate_pixel_noise([camera, camera, other], observed, points_in, 0.5)
    assert np.isnan(covariance[:3]).all()
    assert np.isfinite(covariance[3]).all()
    assert (np.linalg.eigvalsh(covariance[3]) > 0).all()
    with pytest.raises(InputError, match="sigma_px"):
        propagate_pixel_noise([camera, other], observed[1:], points, -1.0)
    with pytest.raises(InputError, match="points must have shape"):
        propagate_pixel_noise([camera, other], observed[1:], points[:2])
