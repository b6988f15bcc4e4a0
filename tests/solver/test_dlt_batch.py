"""Batched DLT (solver.dlt_batch) against calibrate_dlt and an explicit refit."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from solver import DLTCamera, calibrate_dlt, project
from solver.dlt_batch import fit_dlt_batch, project_batch, right_handed
from tests.conftest import random_camera

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def hartley(points):
    """Centroid and scale taking ``points`` (N, D) to mean distance sqrt(D)."""
    centroid = points.mean(axis=0)
    return centroid, np.sqrt(points.shape[1]) / np.linalg.norm(points - centroid, axis=1).mean()


def batch_of_views(rng, n_items, n_points):
    """Object points (M, 3) and, per item, a random camera's exact view (C, M, 2)."""
    xyz = rng.uniform(-30.0, 30.0, size=(n_points, 3))
    cameras = [random_camera(rng, rng.uniform(0, 2 * np.pi)) for _ in range(n_items)]
    return xyz, cameras, np.stack([project(camera, xyz) for camera in cameras])


def normalised(xyz, uv):
    """Homogeneous normalised object points, normalised image points, and the transforms."""
    c3, s3 = hartley(xyz)
    c2, s2 = hartley(uv.reshape(-1, 2))
    xyz_h = np.column_stack([(xyz - c3) * s3, np.ones(len(xyz))])
    return xyz_h, (uv - c2) * s2, (c3, s3), (c2, s2)


def to_pixels(p_n, object_transform, image_transform):
    """A normalised (3, 4) projection matrix as a DLTCamera in the original units."""
    (c3, s3), (c2, s2) = object_transform, image_transform
    t3 = np.eye(4)
    t3[:3, :3] *= s3
    t3[:3, 3] = -s3 * c3
    t2 = np.eye(3)
    t2[:2, :2] *= s2
    t2[:2, 2] = -s2 * c2
    p = np.linalg.solve(t2, p_n @ t3)
    p = p / p[2, 3]
    return DLTCamera.from_coefficients(np.concatenate([p[0], p[2, :3], p[1]]))


def random_use(rng, n_items, n_points, fewest=6):
    """(C, M) bool with at least ``fewest`` points used per item."""
    use = rng.random((n_items, n_points)) < 0.8
    for row in use:
        row[rng.choice(n_points, fewest, replace=False)] = True
    return use


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=SEEDS, n_items=st.integers(1, 6), n_points=st.integers(7, 16))
def test_each_item_of_a_batch_is_the_camera_calibrate_dlt_finds(seed, n_items, n_points):
    rng = np.random.default_rng(seed)
    xyz, _, uv = batch_of_views(rng, n_items, n_points)
    use = random_use(rng, n_items, n_points)
    xyz_h, uv_n, t3, t2 = normalised(xyz, uv)
    p, conditioned, _ = fit_dlt_batch(xyz_h, uv_n, use)
    assert conditioned.all()
    fresh = rng.uniform(-45.0, 45.0, size=(50, 3))
    for item in range(n_items):
        seen = np.where(use[item][:, None], uv[item], np.nan)
        single = calibrate_dlt(xyz, seen)
        batched = to_pixels(p[item], t3, t2)
        # 1e-4 px: the normal equations square the condition number of a
        # 6-point fit; a wrong camera is off by pixels
        np.testing.assert_allclose(project(batched, fresh), project(single, fresh), atol=1e-4)
        np.testing.assert_allclose(project(batched, xyz)[use[item]], uv[item][use[item]],
                                   atol=1e-4)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=SEEDS, n_points=st.integers(8, 14), noise=st.floats(0.1, 3.0))
def test_deleted_residual_is_the_residual_of_the_refit_without_the_point(seed, n_points, noise):
    rng = np.random.default_rng(seed)
    xyz, _, uv = batch_of_views(rng, 1, n_points)
    uv = uv + rng.normal(0.0, noise, uv.shape)
    use = random_use(rng, 1, n_points, fewest=8)
    xyz_h, uv_n, _, _ = normalised(xyz, uv)
    _, _, deleted2 = fit_dlt_batch(xyz_h, uv_n, use)
    for j in np.flatnonzero(use[0]):
        # the same 11-parameter least squares, solved directly without point j
        others = use[0].copy()
        others[j] = False
        x, (u, v) = xyz_h[others], uv_n[0, others].T
        zero = np.zeros((len(x), 4))
        design = np.vstack([np.hstack([x, zero, -u[:, None] * x[:, :3]]),
                            np.hstack([zero, x, -v[:, None] * x[:, :3]])])
        solution = np.linalg.lstsq(design, np.concatenate([u, v]), rcond=None)[0]
        p = np.append(solution, 1.0).reshape(3, 4)
        # the residual of point j's two equations: its reprojection error
        # times its depth p[2] . X_j
        expected = np.sum((uv_n[0, j] * (p[2] @ xyz_h[j]) - p[:2] @ xyz_h[j]) ** 2)
        np.testing.assert_allclose(deleted2[0, j], expected, rtol=1e-5, atol=1e-12)
    assert np.isnan(deleted2[0, ~use[0]]).all()


def test_too_few_or_coplanar_points_are_flagged_not_raised():
    rng = np.random.default_rng(3)
    xyz, _, uv = batch_of_views(rng, 4, 10)
    xyz[:7, 2] = 0.0  # the first 7 points on one plane
    xyz_h, uv_n, _, _ = normalised(xyz, uv)
    use = np.zeros((4, 10), dtype=bool)
    use[0, :5] = True  # 5 points
    use[1, :7] = True  # coplanar
    use[2, 3:9] = True  # exactly 6, off the plane: a fit with nothing to spare
    use[3] = True
    _, conditioned, deleted2 = fit_dlt_batch(xyz_h, uv_n, use)
    np.testing.assert_array_equal(conditioned, [False, False, True, True])
    assert np.isnan(deleted2[:3]).all()
    assert np.isfinite(deleted2[3]).all()


def test_a_mirror_image_fits_only_a_left_handed_camera():
    rng = np.random.default_rng(8)
    xyz, _, uv = batch_of_views(rng, 1, 12)
    mirrored = uv * np.array([-1.0, 1.0])
    xyz_h, uv_n, _, _ = normalised(xyz, np.concatenate([uv, mirrored]))
    use = np.ones((2, 12), dtype=bool)
    p, conditioned, _ = fit_dlt_batch(xyz_h, uv_n, use)
    projected, depth = project_batch(p, xyz_h)
    assert conditioned.all()
    np.testing.assert_allclose(projected, uv_n, atol=1e-9)  # both fit exactly
    np.testing.assert_array_equal(right_handed(p, depth, use), [True, False])
