"""Tests of tracker.identify: static constellation and bead identification.

Image points come from known cameras ``P = K [R | t]`` built here, so the
right answer is known exactly; noise, hidden beads and spurious points are
seeded. One test runs the real chain on a small render.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.dlt import DLTCamera, project
from solver.errors import CalibrationError, InputError
from solver.structure import THESIS_STRUCTURE, Structure
from tests.conftest import (
    assert_identified,
    camera_matrix,
    dlt_from_matrix,
    observe,
    structure_camera,
    symmetric_structure,
)
from tracker.identify.static import count_static_frames, static_constellation
from tracker.identify.identify import identify_control_points

# ---------------------------------------------------------------------------
# static constellation
# ---------------------------------------------------------------------------


def calibration_frames(rng, n_frames=8, n_static=12, noise=0.2):
    """Static points seen with noise, some frames missing one, plus a mover."""
    static = rng.uniform(50, 600, (n_static, 2))
    frames = []
    for k in range(n_frames):
        seen = np.ones(n_static, dtype=bool)
        if k % 3 == 1:
            seen[rng.integers(n_static)] = False
        points = static[seen] + rng.normal(0.0, noise, (seen.sum(), 2))
        mover = np.array([[100.0 + 15.0 * k, 300.0]])
        frames.append(rng.permutation(np.concatenate([points, mover])))
    return static, frames


def test_static_constellation_averages_static_points_and_drops_movers():
    rng = np.random.default_rng(1)
    static, frames = calibration_frames(rng, noise=0.2)
    found = static_constellation(frames, tolerance_px=1.5)
    assert len(found.uv) == len(static)
    order = np.lexsort((static[:, 0], static[:, 1]))
    # the mean of ~8 frames: error ~ 0.2 / sqrt(8) per axis
    np.testing.assert_allclose(found.uv, static[order], atol=0.25)
    assert np.all((found.spread > 0.1) & (found.spread < 0.5))
    assert found.count.sum() == sum(len(f) - 1 for f in frames)


def test_static_constellation_takes_one_detection_per_frame():
    frames = [np.array([[10.0, 10.0], [10.4, 10.0], [200.0, 50.0]]) for _ in range(6)]
    found = static_constellation(frames, tolerance_px=1.0)
    np.testing.assert_array_equal(found.count, [6, 6])
    np.testing.assert_allclose(found.uv, [[10.0, 10.0], [200.0, 50.0]])
    np.testing.assert_allclose(found.spread, 0.0)


def test_static_constellation_rejects_bad_frames():
    with pytest.raises(InputError, match="frame 1"):
        static_constellation([np.zeros((3, 2)), np.zeros((3, 3))])
    with pytest.raises(InputError, match="NaN"):
        static_constellation([np.array([[np.nan, 1.0]])])
    assert len(static_constellation([np.empty((0, 2))] * 5).uv) == 0


@settings(max_examples=25, deadline=None)
@given(shift=st.tuples(st.floats(-500, 500), st.floats(-500, 500)), seed=st.integers(0, 2**16))
def test_static_constellation_moves_with_the_image(shift, seed):
    rng = np.random.default_rng(seed)
    _, frames = calibration_frames(rng)
    base = static_constellation(frames, tolerance_px=1.5)
    moved = static_constellation([f + np.array(shift) for f in frames], tolerance_px=1.5)
    np.testing.assert_allclose(moved.uv, base.uv + np.array(shift), atol=1e-6)
    np.testing.assert_allclose(moved.spread, base.spread, atol=1e-6)


def test_count_static_frames_finds_the_end_of_the_calibration_sequence():
    rng = np.random.default_rng(2)
    _, frames = calibration_frames(rng, n_frames=9)
    motion = [rng.uniform(0, 640, (6, 2)) for _ in range(5)]
    assert count_static_frames(frames + motion, tolerance_px=1.5) == 9
    # fewer static frames than min_frames: no calibration sequence
    assert count_static_frames(frames[:4] + motion, tolerance_px=1.5) == 0
    assert count_static_frames(frames[:6] + motion, tolerance_px=1.5, min_frames=6) == 6


# ---------------------------------------------------------------------------
# identification: random realistic cameras
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("seed", "hidden", "extra"),
    [(10, 0, 0), (11, 2, 0), (12, 0, 2), (13, 2, 2)],
    ids=["all-12", "2-hidden", "2-extra", "2-hidden-2-extra"],
)
def test_identifies_the_thesis_structure_from_random_cameras(seed, hidden, extra):
    rng = np.random.default_rng(seed)
    for _ in range(2):
        camera = structure_camera(rng, THESIS_STRUCTURE.points)
        points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=0.3,
                                      hidden=hidden, extra=extra)
        found = identify_control_points(points, THESIS_STRUCTURE)
        assert_identified(found, truth, seen, tolerance=1.5)
        assert found.rms < 0.6
        assert found.runner_up_rms >= 3.0 * found.rms
        # the camera is the DLT of the matched points: residuals per bead
        assert np.isfinite(found.residuals[seen]).all() and np.isnan(found.residuals[~seen]).all()
        np.testing.assert_allclose(found.camera.rms, found.rms)
        assert found.candidates[0].n_matched == seen.sum()


def test_exact_data_gives_the_true_camera():
    rng = np.random.default_rng(20)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=0.0, extra=1)
    found = identify_control_points(points, THESIS_STRUCTURE)
    assert_identified(found, truth, seen, tolerance=1e-6)
    assert found.rms < 1e-6
    np.testing.assert_allclose(found.camera.coefficients, camera.coefficients, rtol=1e-6,
                               atol=1e-9)
    # the image index points back into the caller's array
    np.testing.assert_allclose(points[found.image_index], truth)
    # the order of the image points does not matter
    again = identify_control_points(points[::-1], THESIS_STRUCTURE)
    np.testing.assert_allclose(again.uv, found.uv)


def test_identifies_an_arbitrary_structure():
    rng = np.random.default_rng(30)
    structure = Structure(names=tuple(f"P{i}" for i in range(9)),
                          points=rng.uniform(-30, 30, (9, 3)))
    for _ in range(2):
        camera = structure_camera(rng, structure.points)
        points, truth, seen = observe(rng, camera, structure, noise=0.3, hidden=1, extra=2)
        found = identify_control_points(points, structure)
        assert found.names == structure.names
        assert_identified(found, truth, seen, tolerance=1.5)


# ---------------------------------------------------------------------------
# identification: the four-fold ambiguity
# ---------------------------------------------------------------------------

#: Straight down the structure's symmetry axis, 250 cm above its middle.
_AXIS_CENTRE = (17.5, 17.5, 235.0)
_AXIS_TARGET = (17.5, 17.5, -15.0)


def axis_camera(f_px=2500.0, roll_deg=17.0, tilt_cm=(0.0, 0.0)) -> DLTCamera:
    """Looking down the structure's symmetry axis, its centre moved by ``tilt_cm`` (x, y)."""
    centre = np.add(_AXIS_CENTRE, [tilt_cm[0], tilt_cm[1], 0.0])
    return dlt_from_matrix(camera_matrix(centre, _AXIS_TARGET, f_px, (640.0, 512.0),
                                         up=(0.0, 1.0, 0.0), roll_deg=roll_deg))


#: Views down the axis: principal distance px, pixel noise px. The structure's
#: departure from four-fold symmetry is worth ~0.33 cm RMS: ~3.3 px at 10 px/cm
#: (f = 2500 px), ~1.1 px at 3.2 px/cm (800 px); at 800 px with 1.5 px noise the
#: best assignment is sometimes a rotation (that view's draw gives one), which
#: only the margin over the runner-up refuses.
_AXIS_VIEWS = ((2500.0, 0.0), (2500.0, 1.0), (1500.0, 0.5), (800.0, 1.5), (800.0, 0.3))

#: A search smaller than the default: it meets fewer rivals, the harder case for
#: the decision rule, and keeps five views near a second.
_SMALL_SEARCH = dict(n_subsets=12, keep_per_subset=20, max_candidates=60)


def test_down_the_symmetry_axis_never_accepts_a_wrong_assignment():
    # Whatever the draw (roll, a tilt of up to 3 cm in 250, the noise), an
    # accepted identification names right every bead it names (at high noise
    # a high-leverage bead may be left out of the calibration, never
    # misnamed); otherwise it is refused with the candidates and a row to
    # paste. Exact data on a large image must be settled with all 12 (else a
    # rule that refuses everything would pass).
    accepted = []
    for seed, (f_px, noise) in enumerate(_AXIS_VIEWS):
        rng = np.random.default_rng(400 + seed)
        camera = axis_camera(f_px, roll_deg=rng.uniform(-180.0, 180.0),
                             tilt_cm=rng.uniform(-3.0, 3.0, 2))
        points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=noise)
        try:
            found = identify_control_points(points, THESIS_STRUCTURE, camera_name="cam2",
                                            **_SMALL_SEARCH)
        except CalibrationError as error:
            message = str(error)
            assert message.startswith("cam2: control points ambiguous")
            assert "next" in message and "corrections file" in message
            assert "->" in message  # names how the candidates differ
            assert "'cam2,0,CP" in message  # a row the user can paste
            continue
        named = found.matched
        assert found.matched.sum() >= 7
        np.testing.assert_allclose(found.uv[named], truth[named], atol=4 * noise + 1e-6)
        assert np.isnan(found.uv[~named]).all()
        accepted.append((f_px, noise, int(named.sum())))
    assert (2500.0, 0.0, 12) in accepted


def test_perfectly_symmetric_structure_is_refused_with_the_candidates():
    structure = symmetric_structure()
    rng = np.random.default_rng(41)
    points, _, _ = observe(rng, axis_camera(), structure, noise=0.1)
    with pytest.raises(CalibrationError, match="ambiguous") as caught:
        identify_control_points(points, structure, camera_name="cam1", frame=3)
    message = str(caught.value)
    assert "CP1" in message and "'cam1,3,CP" in message
    assert "\n" not in message


def test_fixed_points_settle_the_ambiguity():
    structure = symmetric_structure()
    rng = np.random.default_rng(42)
    points, truth, seen = observe(rng, axis_camera(), structure, noise=0.1)
    found = identify_control_points(points, structure, fixed={"CP1": tuple(truth[0] + 0.05)})
    assert_identified(found, truth, seen, tolerance=0.5)
    assert found.manual[0] and not found.manual[1:].any()
    np.testing.assert_allclose(found.uv[0], truth[0] + 0.05)
    assert found.image_index[0] == -1


def test_fixed_points_place_missed_beads_and_hide_others():
    rng = np.random.default_rng(43)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=0.2, hidden=2)
    missed = int(np.flatnonzero(~seen)[0])
    hide = int(np.flatnonzero(seen)[0])
    far = np.linalg.norm(points - truth[hide], axis=1) > 1.0
    fixed = {f"CP{missed + 1}": tuple(truth[missed]), f"CP{hide + 1}": (np.nan, np.nan)}
    found = identify_control_points(points[far], THESIS_STRUCTURE, fixed=fixed)
    expected = seen.copy()
    expected[missed], expected[hide] = True, False
    assert_identified(found, truth, expected, tolerance=1.0)
    assert found.manual[missed]


def test_differences_are_described_as_cycles():
    from tracker.identify.decide import _describe_differences

    names = ("A", "B", "C", "D", "E")
    winner = np.array([0, 1, 2, 3, -1])
    assert _describe_differences(names, winner, np.array([1, 0, 2, 3, -1])) == "A<->B"
    assert _describe_differences(names, winner, np.array([1, 2, 0, 3, -1])) == "A->C->B->A"
    assert _describe_differences(names, winner, np.array([0, 1, 2, -1, 4])) == (
        "D's point unused, E on a spare point")


def test_growth_offers_a_bead_the_fit_left_out():
    import tracker.identify.refine as cp

    rng = np.random.default_rng(60)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    truth = project(camera, THESIS_STRUCTURE.points)
    xyz_n = (THESIS_STRUCTURE.points - THESIS_STRUCTURE.points.mean(axis=0)) / 20.0
    xyz_h = np.column_stack([xyz_n, np.ones(12)])
    uv_n = (truth - truth.mean(axis=0)) / 100.0
    partial = np.arange(12)
    partial[4] = -1  # CP5 left unmatched
    variants = cp._grow(xyz_h, uv_n, partial[None], np.zeros(1), np.ones((12, 12), bool),
                        reach_n=0.5, top=1)
    np.testing.assert_array_equal(variants, [np.arange(12)])


# ---------------------------------------------------------------------------
# identification: bad input
# ---------------------------------------------------------------------------


def test_bad_input_is_refused_with_a_reason():
    rng = np.random.default_rng(50)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    points, _, _ = observe(rng, camera, THESIS_STRUCTURE)
    with pytest.raises(CalibrationError, match="only 5 bead candidates"):
        identify_control_points(points[:5], THESIS_STRUCTURE, camera_name="cam1")
    with pytest.raises(InputError, match="'CP13' is not in the structure"):
        identify_control_points(points, THESIS_STRUCTURE, fixed={"CP13": (1.0, 2.0)})
    with pytest.raises(InputError, match="half-empty"):
        identify_control_points(points, THESIS_STRUCTURE, fixed={"CP1": (1.0, np.nan)})
    with pytest.raises(InputError, match=r"shape \(N, 2\)"):
        identify_control_points(points[:, :1], THESIS_STRUCTURE)
    with pytest.raises(InputError, match="NaN"):
        identify_control_points(np.vstack([points, [np.nan, 1.0]]), THESIS_STRUCTURE)
    line = np.column_stack([np.linspace(0, 100, 8), np.linspace(0, 50, 8)])
    with pytest.raises(CalibrationError, match="collinear"):
        identify_control_points(line, THESIS_STRUCTURE)
    with pytest.raises(CalibrationError, match="were found") as refused:
        identify_control_points(rng.uniform(0, 500, (10, 2)), THESIS_STRUCTURE)
    assert "corrections file" in str(refused.value)
    assert "identify_control_points" not in str(refused.value)


def test_too_few_beads_for_a_check_is_refused_not_guessed():
    # 6 visible beads: one redundant equation, below the default min_matched = 7
    rng = np.random.default_rng(51)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    points, _, _ = observe(rng, camera, THESIS_STRUCTURE, noise=0.3, hidden=6)
    with pytest.raises(CalibrationError, match="only 6 of the structure's 12 beads"):
        identify_control_points(points, THESIS_STRUCTURE)


def test_a_six_point_structure_can_be_identified():
    rng = np.random.default_rng(53)
    structure = Structure(names=tuple("ABCDEF"), points=rng.uniform(-30, 30, (6, 3)))
    camera = structure_camera(rng, structure.points)
    points, truth, seen = observe(rng, camera, structure, noise=0.0, extra=1)
    found = identify_control_points(points, structure)
    assert_identified(found, truth, seen, tolerance=1e-6)


def test_mirror_image_is_not_a_camera():
    # a mirrored image (u -> -u) fits a DLT of the mirrored structure exactly,
    # but only as a left-handed camera; the search must not offer it.
    rng = np.random.default_rng(52)
    camera = structure_camera(rng, THESIS_STRUCTURE.points)
    points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=0.0)
    mirrored = points * np.array([-1.0, 1.0])
    with pytest.raises(CalibrationError):
        identify_control_points(mirrored, THESIS_STRUCTURE)


# ---------------------------------------------------------------------------
# the real chain on a small render
# ---------------------------------------------------------------------------


def test_small_render_control_points_are_found_and_named():
    from tracker.blobs.detect import detect_blobs
    from tracker.render import render_camera, standard_trial

    scene = standard_trial("small", seed=5)
    camera = scene.cameras[0]
    mask = np.zeros((camera.height, camera.width), np.uint8)
    cv2.fillPoly(mask, [np.round(camera.panel_corners).astype(np.int32)], 1)
    frames = []
    for frame in render_camera(scene, 0):
        frames.append(detect_blobs(frame.image, mask=mask.astype(bool)).uv)
        if len(frames) == camera.calibration_frames + 3:
            break
    n_static = count_static_frames(frames, tolerance_px=1.0)
    assert n_static == camera.calibration_frames
    constellation = static_constellation(frames[:n_static], tolerance_px=1.0)
    found = identify_control_points(constellation.uv, scene.structure)
    truth = camera.model.project(scene.structure.points)
    assert found.matched.all()
    np.testing.assert_allclose(found.uv, truth, atol=0.3)
    assert found.rms < 0.3 and found.runner_up_rms > 3 * found.rms
