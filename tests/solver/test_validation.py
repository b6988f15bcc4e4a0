"""Validation (thesis section VI): radius of error, leave-out control points,
vector-magnitude test."""

from math import comb

import numpy as np
import pytest

from solver import (THESIS_STRUCTURE, CalibrationError, InputError, leave_out_combinations,
                    leave_out_validation, project, radius_of_error, vector_magnitude_test)

CONTROL = THESIS_STRUCTURE.points


def views_of(cameras, points):
    return np.stack([project(camera, points) for camera in cameras])


def test_radius_of_error_known_answers():
    computed = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0], [np.nan, 0.0, 0.0]])
    known = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(radius_of_error(computed, known), [5.0, 0.0, np.nan])
    with pytest.raises(InputError, match="shape"):
        radius_of_error(computed, known[:2])


def test_leave_out_exact_data_is_exact(make_rig):
    cameras = make_rig(np.random.default_rng(0), 2)
    views = views_of(cameras, CONTROL)
    result = leave_out_validation(views, CONTROL, known=[0, 1, 2, 3, 4, 5, 6, 7])
    assert result.known.sum() == 8 and not result.known[8:].any()
    assert len(result.cameras) == 2
    assert result.radius.max() < 1e-6
    assert result.known_max < 1e-6 and result.unknown_max < 1e-6
    np.testing.assert_allclose(result.points, CONTROL, atol=1e-6)


def test_mask_and_index_set_agree(make_rig):
    rng = np.random.default_rng(1)
    cameras = make_rig(rng, 3)
    views = views_of(cameras, CONTROL) + rng.normal(0, 0.5, size=(3, 12, 2))
    mask = np.zeros(12, dtype=bool)
    mask[[0, 2, 4, 6, 8, 10]] = True
    by_mask = leave_out_validation(views, CONTROL, mask)
    by_set = leave_out_validation(views, CONTROL, {10, 8, 6, 4, 2, 0})
    np.testing.assert_array_equal(by_mask.radius, by_set.radius)
    np.testing.assert_array_equal(by_mask.known, mask)


def test_radius_is_distance_to_known_coordinates(make_rig):
    rng = np.random.default_rng(2)
    cameras = make_rig(rng, 2)
    views = views_of(cameras, CONTROL) + rng.normal(0, 0.5, size=(2, 12, 2))
    result = leave_out_validation(views, CONTROL, np.arange(8))
    np.testing.assert_allclose(result.radius, np.linalg.norm(result.points - CONTROL, axis=1))
    assert result.unknown_mean == pytest.approx(result.radius[8:].mean())
    assert result.known_max == pytest.approx(result.radius[:8].max())


def test_bunched_knowns_extrapolate_worse(make_rig):
    """Figure 13: knowns bunched at one end give the largest unknown error."""
    rng = np.random.default_rng(3)
    cameras = make_rig(rng, 2)
    views = views_of(cameras, CONTROL) + rng.normal(0, 0.5, size=(2, 12, 2))
    top_and_middle = leave_out_validation(views, CONTROL, np.arange(8))   # CP1-CP8 known
    assert top_and_middle.unknown_mean > 2 * top_and_middle.known_mean


def test_unseen_points_are_nan_not_garbage(make_rig):
    rng = np.random.default_rng(4)
    cameras = make_rig(rng, 2)
    views = views_of(cameras, CONTROL)
    views[0, 11] = np.nan
    result = leave_out_validation(views, CONTROL, np.arange(10))
    assert np.isnan(result.radius[11]) and np.isnan(result.points[11]).all()
    assert result.unknown_max < 1e-6


def test_all_combinations_with_ten_knowns(make_rig):
    rng = np.random.default_rng(5)
    cameras = make_rig(rng, 2)
    views = views_of(cameras, CONTROL)
    summary = leave_out_combinations(views, CONTROL, 10)
    assert summary.combinations.shape == (comb(12, 10), 10)
    assert len({tuple(row) for row in summary.combinations}) == comb(12, 10)
    assert summary.failed == 0
    figures = summary.summary()
    assert figures["combinations"] == 66 and figures["n_known"] == 10
    assert figures["unknown_max_max"] < 1e-6 and figures["known_max_max"] < 1e-6


def test_sampled_combinations_are_seeded_and_distinct(make_rig):
    rng = np.random.default_rng(6)
    cameras = make_rig(rng, 2)
    views = views_of(cameras, CONTROL) + rng.normal(0, 0.3, size=(2, 12, 2))
    first = leave_out_combinations(views, CONTROL, 6, max_combinations=40, seed=7)
    again = leave_out_combinations(views, CONTROL, 6, max_combinations=40, seed=7)
    np.testing.assert_array_equal(first.combinations, again.combinations)
    np.testing.assert_array_equal(first.unknown_max, again.unknown_max)
    assert len({tuple(row) for row in first.combinations}) == 40
    worst = first.worst
    row = int(np.nanargmax(first.unknown_max))
    np.testing.assert_array_equal(worst, first.combinations[row])
    single = leave_out_validation(views, CONTROL, worst)
    assert single.unknown_max == pytest.approx(first.unknown_max[row])


def test_leave_out_errors(make_rig):
    cameras = make_rig(np.random.default_rng(8), 2)
    views = views_of(cameras, CONTROL)
    with pytest.raises(CalibrationError, match="5 known points"):
        leave_out_validation(views, CONTROL, np.arange(5))
    with pytest.raises(InputError, match="shape"):
        leave_out_validation(views, CONTROL, np.ones(11, dtype=bool))
    with pytest.raises(InputError, match="0..11"):
        leave_out_validation(views, CONTROL, [0, 1, 2, 3, 4, 12])
    with pytest.raises(InputError, match="at least 2 cameras"):
        leave_out_validation(views[:1], CONTROL, np.arange(8))
    with pytest.raises(InputError, match="n_known"):
        leave_out_combinations(views, CONTROL, 5)
    flat_views = views.copy()
    flat_views[1, :8] = np.nan                # camera 2 sees only CP9-CP12
    with pytest.raises(CalibrationError, match="camera 2"):
        leave_out_validation(flat_views, CONTROL, np.arange(12))


def test_vector_magnitudes_known_answers():
    rng = np.random.default_rng(9)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = CONTROL @ rotation.T + [67.26, 49.44, -0.78]
    exact = vector_magnitude_test(moved, CONTROL, origin_index=5)
    assert exact.max_error < 1e-12
    assert np.isnan(exact.error[5])
    np.testing.assert_allclose(exact.known_magnitude, np.linalg.norm(CONTROL, axis=1))
    stretched = vector_magnitude_test(1.01 * moved, CONTROL, origin_index=5)
    np.testing.assert_allclose(np.delete(stretched.error, 5),
                               0.01 * np.delete(np.linalg.norm(CONTROL, axis=1), 5))
    assert stretched.mean_radius_of_error == pytest.approx(
        0.01 * np.delete(np.linalg.norm(CONTROL, axis=1), 5).mean())


def test_vector_magnitude_errors():
    with pytest.raises(InputError, match="origin_index"):
        vector_magnitude_test(CONTROL, CONTROL, 12)
    missing = CONTROL.copy()
    missing[5] = np.nan
    with pytest.raises(InputError, match="finite"):
        vector_magnitude_test(missing, CONTROL, 5)
    with pytest.raises(InputError, match="known_magnitude"):
        vector_magnitude_test(CONTROL, CONTROL, 5, known_magnitude=np.ones(3))
    some_missing = CONTROL.copy()
    some_missing[0] = np.nan
    result = vector_magnitude_test(some_missing, CONTROL, 5)
    assert np.isnan(result.error[0]) and np.isfinite(result.mean_radius_of_error)
