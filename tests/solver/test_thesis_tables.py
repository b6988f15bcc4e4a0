"""The thesis's tables, typed into fixtures/thesis/, checked against each other and
reproduced by the solver (Tables 4-6 -> Tables 7 and 8).

Printed values are rounded to 2 decimals (0.005 cm half-unit); COPY3D.01 output
(Tables 4-6) to 4 decimals, which adds at most 1e-4 cm per coordinate difference.
A handful of Table 7/8 entries are the recomputed value *truncated* rather than
rounded (differences between 0.005 and 0.01 cm, always toward zero); the tests
name them exactly, so a typo anywhere else fails.
"""

import numpy as np
import pytest

from solver import THESIS_STRUCTURE, vector_magnitude_test

XYZ = ["x_cm", "y_cm", "z_cm"]
CP6 = 5
HALF_UNIT = 0.005
INPUT_ROUNDING = 1e-4                       # two 4-decimal numbers subtracted
ROUNDED_VECTOR = HALF_UNIT + HALF_UNIT * np.sqrt(3)   # |m - |v|| for rounded m and v
POSITION_FILES = {"fore": "table4_fore_obs2.csv", "aft": "table5_aft_obs2.csv",
                  "high": "table6_high_obs2.csv"}


def columns(table, names=XYZ):
    return np.column_stack([table[name] for name in names])


def printed_how(printed, value, slack):
    """'round', 'trunc' (toward zero, 2 decimals) or 'bad', elementwise."""
    printed = np.asarray(printed, float)
    value = np.asarray(value, float)
    rounded = np.abs(printed - value) <= HALF_UNIT + slack
    shortfall = np.abs(value) - np.abs(printed)
    truncated = ((np.sign(printed) == np.sign(value)) | (printed == 0)) & \
        (shortfall >= -slack) & (shortfall < 0.01 + slack)
    return np.where(rounded, "round", np.where(truncated, "trunc", "bad"))


def observed(thesis_table, position):
    return columns(thesis_table(POSITION_FILES[position]))


def rows_of(table, position):
    return table[table["position"] == position]


# ---------------------------------------------------------------- cross-checks


def test_table2_is_table1_minus_cp6(thesis_table):
    lab = columns(thesis_table("table1_lab_coordinates.csv"))
    vectors = columns(thesis_table("table2_vectors_from_cp6.csv"))
    np.testing.assert_allclose(vectors, lab - lab[CP6], atol=1e-9)


def test_table3_magnitudes_match_vectors(thesis_table):
    table = thesis_table("table3_structure.csv")
    magnitude = np.linalg.norm(columns(table), axis=1)
    assert np.abs(magnitude - table["magnitude_cm"]).max() < ROUNDED_VECTOR


def test_local_origins_are_cp6_of_each_position(thesis_table):
    origins = thesis_table("local_origins.csv")
    for row in origins:
        cp6 = observed(thesis_table, row["position"])[CP6]
        printed = np.array([row[name] for name in XYZ])
        known = np.isfinite(cp6)          # Aft CP6 x is illegible in Table 5
        assert np.abs(printed[known] - cp6[known]).max() <= HALF_UNIT + 1e-9
        assert np.linalg.norm(printed) == pytest.approx(row["magnitude_cm"], abs=0.05)


def test_table7_magnitudes_match_its_vectors(thesis_table):
    table = thesis_table("table7_vectors.csv")
    magnitude = np.linalg.norm(columns(table), axis=1)
    assert np.abs(magnitude - table["magnitude_cm"]).max() < ROUNDED_VECTOR


def test_table8_columns_come_from_tables_7_and_3(thesis_table):
    table7 = thesis_table("table7_vectors.csv")
    table8 = thesis_table("table8_magnitudes.csv")
    known = dict(zip(THESIS_STRUCTURE.names, thesis_table("table3_structure.csv")["magnitude_cm"]))
    computed7 = {(r["position"], r["point"]): r["magnitude_cm"] for r in table7}
    for row in table8:
        assert row["computed_cm"] == computed7[(row["position"], row["point"])]
        assert row["known_cm"] == known[row["point"]]
        # the error is |computed - known| of the printed or of the unrounded values
        assert abs(abs(row["computed_cm"] - row["known_cm"]) - row["error_cm"]) <= 0.01 + 1e-9
    assert len(table8) == 33 and set(table8["position"]) == {"fore", "aft", "high"}


def test_table7_aft_consistent_with_table5_where_legible(thesis_table):
    """Table 5 Obs. 2 lost the x of CP5-CP8 in the scan; CP6 x taken from R6A (2 decimals)."""
    points = observed(thesis_table, "aft")
    points[CP6, 0] = thesis_table("local_origins.csv")["x_cm"][1]
    vectors = points - points[CP6]
    printed = columns(rows_of(thesis_table("table7_vectors.csv"), "aft"))
    legible = np.isfinite(vectors)
    slack = np.broadcast_to([HALF_UNIT + INPUT_ROUNDING, INPUT_ROUNDING, INPUT_ROUNDING],
                            vectors.shape)
    how = printed_how(printed[legible], vectors[legible], slack[legible])
    assert not (how == "bad").any()
    assert legible.sum() == 36 - 3          # x of CP5, CP7, CP8 illegible


# ---------------------------------------------------- Tables 4, 6 -> Tables 7, 8


@pytest.mark.parametrize("position, truncated", [
    ("fore", {("CP7", "z"), ("CP11", "y")}),
    ("high", {("CP2", "y"), ("CP10", "y")}),
])
def test_table7_vectors_from_observation_2(thesis_table, position, truncated):
    points = observed(thesis_table, position)
    vectors = points - points[CP6]
    printed = columns(rows_of(thesis_table("table7_vectors.csv"), position))
    how = printed_how(printed, vectors, INPUT_ROUNDING)
    assert not (how == "bad").any()
    found = {(f"CP{i + 1}", "xyz"[j]) for i, j in np.argwhere(how == "trunc")}
    assert found == truncated


@pytest.mark.parametrize("position, truncated, mean_radius", [
    ("fore", set(), 0.48),
    ("high", {"CP11"}, 0.39),
])
def test_table8_from_observation_2(thesis_table, position, truncated, mean_radius):
    result = vector_magnitude_test(observed(thesis_table, position), THESIS_STRUCTURE.points,
                                   origin_index=CP6)
    table8 = rows_of(thesis_table("table8_magnitudes.csv"), position)
    index = [THESIS_STRUCTURE.index(name) for name in table8["point"]]
    slack = INPUT_ROUNDING * np.sqrt(3)
    how = printed_how(table8["computed_cm"], result.computed_magnitude[index], slack)
    assert not (how == "bad").any()
    assert set(table8["point"][how == "trunc"]) == truncated
    # Table 8 "known" is Table 3's printed magnitude, from unrounded coordinates
    assert np.abs(result.known_magnitude[index] - table8["known_cm"]).max() < ROUNDED_VECTOR
    printed_known = thesis_table("table3_structure.csv")["magnitude_cm"]
    as_printed = vector_magnitude_test(observed(thesis_table, position),
                                       THESIS_STRUCTURE.points, CP6,
                                       known_magnitude=printed_known)
    np.testing.assert_array_equal(as_printed.known_magnitude[index], table8["known_cm"])
    assert round(as_printed.mean_radius_of_error, 2) == mean_radius
    # the error column: rounding of the unrounded error, or the difference of
    # the printed (possibly truncated) magnitudes
    from_printed = np.abs(table8["computed_cm"] - table8["known_cm"])
    rounded = np.abs(as_printed.error[index] - table8["error_cm"]) <= HALF_UNIT + slack
    assert (rounded | np.isclose(from_printed, table8["error_cm"])).all()
    assert round(result.mean_radius_of_error, 2) == mean_radius
    assert np.isnan(result.error[CP6])


def test_mean_radius_of_error_figures():
    """Fore 0.4770 and High 0.3943 from the data; High's printed errors average
    0.3955 (-> 0.40), so the thesis's 0.39 was computed from unrounded values."""
    errors_high = [0.55, 0.75, 0.55, 0.11, 0.07, 0.77, 0.04, 0.43, 0.13, 0.51, 0.44]
    assert np.mean(errors_high) == pytest.approx(0.3955, abs=1e-4)


# ------------------------------------------------------------------ Table 10


def test_table10_unit_vectors_are_unit_and_frames_orthonormal(thesis_table):
    table = thesis_table("table10_unit_vectors.csv")
    vectors = columns(table, ["x", "y", "z"])
    complete = np.isfinite(vectors).all(axis=1)
    # four printed decimals: each component within 5e-5, so |v| within ~1e-4 of 1
    assert np.abs(np.linalg.norm(vectors[complete], axis=1) - 1).max() < 2e-4
    for observation in (2, 3):
        for body in ("foot", "tibia"):
            rows = (table["observation"] == observation) & (table["body"] == body)
            frame = vectors[rows]
            assert list(table["vector"][rows]) == ["X", "Y", "Z"]
            # printed frames are orthogonal to 3.2e-4 (foot, obs. 3: X . Z)
            np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=4e-4)
            assert np.linalg.det(frame) == pytest.approx(1.0, abs=5e-4)
    e1_obs2 = vectors[(table["observation"] == 2) & (table["vector"] == "e1")][0]
    assert np.isnan(e1_obs2[1]) and np.isfinite(e1_obs2[[0, 2]]).all()


def test_table10_angles(thesis_table):
    angles = thesis_table("table10_angles.csv")
    assert list(angles["observation"]) == [2, 3]
    np.testing.assert_array_equal(angles["inversion_eversion_deg"], [14.6368, 6.7604])
