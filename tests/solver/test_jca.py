"""Tests of solver.jca: body frames, the floating axis and the ankle angles (thesis section V)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from solver.errors import GeometryError, InputError
from solver.jca import (
    JCAParams,
    ankle_angles,
    body_frame,
    foot_frame_from_angles,
    joint_angles_from_frames,
)

# Thesis Table 10 ("TYPICAL JCA OUTPUT DATA", p. 77), typed from the scan:
# observation -> (foot rows X, Y, Z; tibia rows X, Y, Z; printed e1; printed
# dorsi-plantar, inversion-eversion, medial-lateral in degrees). Observation 2's
# e1 reads "-0.9533  -0.25??  0.0898": the last two digits of its second
# component are illegible; -0.2500 is used (see docs/solver-time-jca.md).
TABLE_10 = {
    2: (
        [[-0.9820, -0.1887, 0.0091], [0.1801, -0.9498, -0.2560], [0.0570, -0.2497, 0.9666]],
        [[-0.9591, -0.2492, -0.1345], [0.2522, -0.9677, -0.0054], [-0.1288, -0.0391, 0.9909]],
        [-0.9533, -0.2500, 0.0898],
        (12.8816, 14.6368, -2.4149),
    ),
    3: (
        [[-0.9838, -0.1465, 0.1028], [0.1385, -0.9870, -0.0815], [0.1131, -0.0660, 0.9914]],
        [[-0.8609, -0.5085, -0.0141], [0.5086, -0.8610, 0.0029], [-0.0136, -0.0047, 0.9999]],
        [-0.8569, -0.5059, 0.0990],
        (6.4890, 6.7604, -21.8881),
    ),
}


@pytest.mark.parametrize("observation", [2, 3])
def test_table_10_inversion_eversion_from_printed_unit_vectors(observation):
    foot, tibia, _, printed = TABLE_10[observation]
    angles = joint_angles_from_frames(np.array(foot), np.array(tibia), "left")
    # measured: 14.524 (obs 2, printed 14.6368) and 6.732 (obs 3, printed 6.7604)
    assert abs(angles.inversion_eversion - printed[1]) < 0.2


def test_table_10_observation_3_angles_from_printed_floating_axis():
    foot, tibia, e1, printed = TABLE_10[3]
    angles = joint_angles_from_frames(np.array(foot), np.array(tibia), "left", floating_axis=np.array(e1))
    # printed vectors are rounded to 1e-4 per component: a dot product of two of
    # them is uncertain by up to 3e-4, i.e. 0.02 degrees at these angles
    assert abs(angles.dorsi_plantar - printed[0]) < 0.02
    assert abs(angles.medial_lateral - printed[2]) < 0.02


def test_table_10_observation_2_angles_from_printed_floating_axis():
    foot, tibia, e1, printed = TABLE_10[2]
    angles = joint_angles_from_frames(np.array(foot), np.array(tibia), "left", floating_axis=np.array(e1))
    # e1's illegible digits (-0.2500 ... -0.2599) move gamma by 0.5 degrees and
    # alpha by 0.02; with -0.2500: alpha 12.93 (printed 12.88), gamma -2.49 (-2.41)
    assert abs(angles.dorsi_plantar - printed[0]) < 0.1
    assert abs(angles.medial_lateral - printed[2]) < 0.1


def test_table_10_printed_e1_is_inconsistent_with_printed_foot_z():
    """Why alpha and gamma cannot be recomputed from the printed body vectors alone."""
    foot, tibia, e1, printed = TABLE_10[3]
    e1, e2, e3 = np.array(e1), np.array(tibia[1]), np.array(foot[2])
    assert abs(np.linalg.norm(e1) - 1) < 1e-4 and abs(e1 @ e2) < 1e-4  # unit, normal to e2
    assert e1 @ e3 == pytest.approx(0.0346, abs=1e-4)  # but 2 degrees off normal to e3
    recomputed = joint_angles_from_frames(np.array(foot), np.array(tibia), "left")
    assert recomputed.dorsi_plantar == pytest.approx(4.49, abs=0.01)  # printed 6.4890


def _random_frames(seed, count, side):
    """Random shank frames for `side` (right-limb frames are mirrored, left-handed)."""
    shank = Rotation.random(count, random_state=seed).as_matrix().transpose(0, 2, 1)
    if side == "right":
        shank = shank * np.array([-1.0, 1.0, 1.0])
    return shank


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    side=st.sampled_from(["left", "right"]),
    alpha=st.floats(-2.9, 2.9),
    beta=st.floats(-1.45, 1.45),
    gamma=st.floats(-2.9, 2.9),
)
def test_property_known_rotations_give_the_angles_back(seed, side, alpha, beta, gamma):
    shank = _random_frames(seed, 4, side)
    foot = foot_frame_from_angles(shank, alpha, beta, gamma, side)
    angles = joint_angles_from_frames(foot, shank, side)
    np.testing.assert_allclose(np.radians(angles.dorsi_plantar), alpha, atol=1e-9)
    np.testing.assert_allclose(np.radians(angles.inversion_eversion), beta, atol=1e-9)
    np.testing.assert_allclose(np.radians(angles.medial_lateral), gamma, atol=1e-9)
    assert (angles.reason == "").all()


def _targets(frame, origin, lengths, offset):
    """Three targets P0, P1, P2 of a body whose frame (rows x, y, z) is given."""
    along, forward, up = lengths
    p0 = origin
    p1 = origin + along * frame[2]
    p2 = origin + forward * frame[0] + offset * frame[1] + up * frame[2]
    return np.stack((p0, p1, p2))


@pytest.mark.parametrize("side", ["left", "right"])
def test_body_frame_recovers_the_frame_the_targets_were_placed_in(side):
    shank = _random_frames(7, 5, side)
    rng = np.random.default_rng(8)
    points = np.stack([
        _targets(f, rng.normal(0, 50, 3), (rng.uniform(3, 9), rng.uniform(4, 12), rng.uniform(-2, 2)), 3.665)
        for f in shank
    ])
    frames = body_frame(points, 3.665, side)
    np.testing.assert_allclose(frames, shank, atol=1e-12)
    handedness = np.linalg.det(frames)
    np.testing.assert_allclose(handedness, 1.0 if side == "left" else -1.0, atol=1e-12)


def _lab_scene(foot_rotation, side):
    """A standing subject in a lab with X anterior, Y to the subject's left, Z up.

    The shank is upright and neutral; the foot is turned by `foot_rotation`
    (a scipy Rotation about lab axes through the heel). Returns foot and shank
    targets (3, 3) each and the params.
    """
    lateral = 1.0 if side == "left" else -1.0
    params = JCAParams(foot_width=7.33, shank_width=5.62, side=side)
    heel = np.array([0.0, 0.0, 0.0])
    foot = np.array([heel, heel + [0, 0, 5.0], heel + [9.0, lateral * params.foot_d, 1.0]])
    foot = foot_rotation.apply(foot)
    shank = np.array([[0.0, 0, 10], [0.0, 0, 30], [4.0, lateral * params.shank_d, 15]])
    return foot, shank, params


@pytest.mark.parametrize("side", ["left", "right"])
def test_neutral_stance_gives_zero_angles(side):
    foot, shank, params = _lab_scene(Rotation.identity(), side)
    angles = ankle_angles(foot[None], shank[None], params)
    np.testing.assert_allclose([angles.dorsi_plantar, angles.inversion_eversion, angles.medial_lateral], 0, atol=1e-12)


@pytest.mark.parametrize(
    ("side", "axis", "degrees", "expected"),
    [
        # toes up (rotation taking +X toward +Z) is dorsiflexion on both sides
        ("left", "y", -10.0, (10.0, 0.0, 0.0)),
        ("right", "y", -10.0, (10.0, 0.0, 0.0)),
        # sole turned to face medially: left foot tilts its normal toward +Y, right toward -Y
        ("left", "x", -10.0, (0.0, 10.0, 0.0)),
        ("right", "x", 10.0, (0.0, 10.0, 0.0)),
        # toes turned laterally: left foot toward +Y, right toward -Y
        ("left", "z", 10.0, (0.0, 0.0, 10.0)),
        ("right", "z", -10.0, (0.0, 0.0, 10.0)),
    ],
)
def test_anatomical_signs_in_a_lab(side, axis, degrees, expected):
    foot, shank, params = _lab_scene(Rotation.from_euler(axis, degrees, degrees=True), side)
    angles = ankle_angles(foot[None], shank[None], params)
    got = [angles.dorsi_plantar[0], angles.inversion_eversion[0], angles.medial_lateral[0]]
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_right_limb_is_the_mirror_image_of_the_left():
    rng = np.random.default_rng(21)
    rotations = Rotation.from_euler("yxz", rng.uniform(-0.4, 0.4, (6, 3)))
    left = [_lab_scene(r, "left") for r in rotations]
    foot = np.stack([scene[0] for scene in left])
    shank = np.stack([scene[1] for scene in left])
    params = left[0][2]
    sagittal_mirror = np.array([1.0, -1.0, 1.0])
    arbitrary = Rotation.from_euler("zyx", [30, -20, 10], degrees=True).as_matrix()
    left_angles = ankle_angles(foot, shank, params)
    right_angles = ankle_angles(
        (foot * sagittal_mirror) @ arbitrary.T, (shank * sagittal_mirror) @ arbitrary.T,
        JCAParams(params.foot_width, params.shank_width, side="right"),
    )
    for name in ("dorsi_plantar", "inversion_eversion", "medial_lateral"):
        np.testing.assert_allclose(getattr(right_angles, name), getattr(left_angles, name), atol=1e-9)


def test_missing_and_degenerate_samples_are_nan_with_reasons():
    foot, shank, params = _lab_scene(Rotation.identity(), "left")
    feet = np.stack([foot] * 5)
    shanks = np.stack([shank] * 5)
    feet[1, 2] = np.nan
    feet[2, 1] = feet[2, 0]  # A and B coincide
    shanks[3, 2] = shanks[3, 0] + 2 * (shanks[3, 1] - shanks[3, 0])  # F on the line DE
    feet[4, 2] = [0.5, 0.3, 1.0]  # C too close to the line for the 3.665 cm offset
    angles = ankle_angles(feet, shanks, params)
    assert list(angles.reason) == [
        "",
        "missing target",
        "foot: P0 and P1 coincide",
        "shank: P0, P1, P2 collinear",
        "foot: offset exceeds projected length",
    ]
    assert np.isfinite(angles.dorsi_plantar[0])
    for values in (angles.dorsi_plantar, angles.inversion_eversion, angles.medial_lateral):
        assert np.isnan(values[1:]).all()


def test_parallel_joint_axes_give_nan():
    shank = np.eye(3)
    foot = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # foot z along the shank's lateral axis
    angles = joint_angles_from_frames(foot, shank)
    assert np.isnan(angles.dorsi_plantar) and angles.reason == "e2 parallel to e3"


def test_all_degenerate_input_raises_geometry_error():
    foot, shank, params = _lab_scene(Rotation.identity(), "left")
    foot[1] = foot[0]
    with pytest.raises(GeometryError, match="coincide"):
        ankle_angles(np.stack([foot] * 3), np.stack([shank] * 3), params)


def test_all_missing_input_is_nan_not_an_error():
    nan = np.full((4, 3, 3), np.nan)
    angles = ankle_angles(nan, nan, JCAParams(7.33, 5.62))
    assert np.isnan(angles.medial_lateral).all() and (angles.reason == "missing target").all()


def test_default_offsets_are_half_the_widths_and_params_are_checked():
    params = JCAParams(foot_width=7.33, shank_width=5.62)
    assert (params.foot_d, params.shank_d) == (7.33 / 2, 5.62 / 2)
    assert JCAParams(7.33, 5.62, foot_offset=-1.0).foot_d == -1.0
    with pytest.raises(InputError, match="foot_width"):
        JCAParams(foot_width=0.0, shank_width=5.0)
    with pytest.raises(InputError, match="side"):
        JCAParams(7.33, 5.62, side="both")
    with pytest.raises(InputError, match="shape"):
        ankle_angles(np.zeros((2, 3)), np.zeros((2, 3)), params)
    with pytest.raises(InputError, match="time-match"):
        ankle_angles(np.zeros((2, 3, 3)), np.zeros((3, 3, 3)), params)
