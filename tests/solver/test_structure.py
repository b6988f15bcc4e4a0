"""The calibration-structure frame (Table 1 -> Table 3) and the Structure type."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver import (THESIS_STRUCTURE, GeometryError, InputError, Structure, structure_axes,
                    structure_frame)

XYZ = ["x_cm", "y_cm", "z_cm"]
ORIGIN, X_AXIS, PLANE = 5, 4, 7          # the thesis's #6, #5, #8


def columns(table, names=XYZ):
    return np.column_stack([table[name] for name in names])


def test_table1_to_table3_within_printed_rounding(thesis_table):
    lab = columns(thesis_table("table1_lab_coordinates.csv"))
    printed = columns(thesis_table("table3_structure.csv"))
    computed = structure_frame(lab, ORIGIN, X_AXIS, PLANE)
    deviation = np.abs(computed - printed)
    assert deviation.max() < 0.015
    assert deviation.max() == pytest.approx(0.00653, abs=1e-5)
    # entries further than half a printed unit (0.005 cm) from the recomputation:
    # the thesis rounded its intermediates (it prints |r5/6| = 35.01 in the text,
    # 35.02 in Table 3); all are within 0.0066 cm
    beyond_half_unit = {(f"CP{i + 1}", "xyz"[j]) for i, j in np.argwhere(deviation > 0.005)}
    assert beyond_half_unit == {("CP1", "x"), ("CP2", "x"), ("CP5", "x"), ("CP8", "y"),
                                ("CP10", "y"), ("CP12", "x")}


def test_thesis_unit_vectors_as_printed(thesis_table):
    lab = columns(thesis_table("table1_lab_coordinates.csv"))
    unit_l, unit_m, unit_n = structure_axes(lab, ORIGIN, X_AXIS, PLANE)
    # printed l_x = 0.9814 is 34.36 / 35.01, the thesis dividing by the rounded
    # |r5/6|; unrounded it is 0.98133
    np.testing.assert_allclose(unit_l, [0.9813, -0.1922, -0.0068], atol=6e-5)
    assert 34.36 / 35.01 == pytest.approx(0.9814, abs=5e-5)
    np.testing.assert_allclose(unit_n, [0.0042, -0.0140, 0.9999], atol=6e-5)
    np.testing.assert_allclose(unit_m, [0.1923, 0.9813, 0.0129], atol=6e-5)
    vectors = columns(thesis_table("table2_vectors_from_cp6.csv"))
    cross = np.cross(vectors[X_AXIS], vectors[PLANE])
    np.testing.assert_allclose(cross, [5.19, -17.19, 1224.46], atol=0.006)
    assert np.linalg.norm(cross) == pytest.approx(1224.59, abs=0.006)
    assert np.linalg.norm(vectors[X_AXIS]) == pytest.approx(35.01, abs=0.005)


def test_thesis_structure_is_table3(thesis_table):
    table = thesis_table("table3_structure.csv")
    np.testing.assert_array_equal(THESIS_STRUCTURE.points, columns(table))
    assert THESIS_STRUCTURE.names == tuple(table["point"])
    assert THESIS_STRUCTURE.unit == "cm"
    assert THESIS_STRUCTURE.index("CP6") == 5


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_frame_is_invariant_to_lab_pose(seed):
    rng = np.random.default_rng(seed)
    structure = THESIS_STRUCTURE.points + rng.normal(0, 2.0, size=(12, 3))
    rotation = random_rotation(rng)
    lab = structure @ rotation.T + rng.uniform(-500, 500, size=3)
    once = structure_frame(lab, ORIGIN, X_AXIS, PLANE)
    twice = structure_frame(once, ORIGIN, X_AXIS, PLANE)
    np.testing.assert_allclose(twice, once, atol=1e-9)
    direct = structure_frame(structure, ORIGIN, X_AXIS, PLANE)
    np.testing.assert_allclose(once, direct, atol=1e-9)
    # the defining points land where the definition puts them
    np.testing.assert_allclose(once[ORIGIN], 0.0, atol=1e-9)
    np.testing.assert_allclose(once[X_AXIS, 1:], 0.0, atol=1e-9)
    assert once[X_AXIS, 0] > 0
    assert abs(once[PLANE, 2]) < 1e-9 and once[PLANE, 1] > 0
    # rigid: all distances kept
    distances = np.linalg.norm(lab[:, None] - lab[None], axis=2)
    np.testing.assert_allclose(np.linalg.norm(once[:, None] - once[None], axis=2), distances,
                               atol=1e-9)


def test_axes_are_right_handed_orthonormal():
    axes = structure_axes(np.random.default_rng(1).normal(size=(5, 3)), 0, 1, 2)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)


def test_nan_rows_stay_nan():
    lab = THESIS_STRUCTURE.points.copy()
    lab[0] = np.nan
    out = structure_frame(lab, ORIGIN, X_AXIS, PLANE)
    assert np.isnan(out[0]).all() and np.isfinite(out[1:]).all()


def test_degenerate_frames():
    points = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 0]])
    with pytest.raises(GeometryError, match="collinear"):
        structure_frame(points, 0, 1, 2)
    with pytest.raises(GeometryError, match="coincides"):
        structure_frame(points, 0, 3, 1)
    with pytest.raises(InputError, match="0-based"):
        structure_frame(points, 0, 1, 4)
    with pytest.raises(InputError, match="different"):
        structure_frame(points, 0, 1, 1)
    with pytest.raises(InputError, match="shape"):
        structure_frame(points[:, :2], 0, 1, 2)
    nan_origin = points.copy()
    nan_origin[0] = np.nan
    with pytest.raises(InputError, match="finite"):
        structure_frame(nan_origin, 0, 1, 2)


def test_structure_validation():
    good = THESIS_STRUCTURE.points
    names = THESIS_STRUCTURE.names
    with pytest.raises(InputError, match="names for"):
        Structure(names[:-1], good)
    with pytest.raises(InputError, match="duplicate"):
        Structure(("CP1",) * 12, good)
    with pytest.raises(InputError, match="at least 6"):
        Structure(names[:5], good[:5])
    flat = good.copy()
    flat[:, 2] = 0.0
    with pytest.raises(InputError, match="coplanar"):
        Structure(names, flat)
    bad = good.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="finite"):
        Structure(names, bad)
    with pytest.raises(InputError, match="no control point"):
        THESIS_STRUCTURE.index("CP13")
    with pytest.raises(ValueError):
        THESIS_STRUCTURE.points[0, 0] = 1.0
