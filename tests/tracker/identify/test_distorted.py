"""The identification of a distorted camera from the structure alone (tracker/identify/distorted.py).

Image points come from known cameras with a wide lens (the benchmark's
``wide_lens_camera``, or the action camera of its trial), so the
right names are known exactly; noise, hidden beads and spurious points are
seeded.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import THESIS_STRUCTURE
from solver.dlt import calibrate_dlt, project
from solver.errors import CalibrationError
from benchmarks.bench_lens import random_pose, wide_lens_camera
from tests.conftest import assert_identified, observe, structure_camera
from tracker.identify.identify import identify_control_points
from tracker.identify import distorted
from tracker.render import standard_trial
from tracker.render.action import with_action_camera

#: A search smaller than the default (as in test_controlpoints.py): fewer
#: rivals met, the harder case for the decision, and a test in about a second.
_SMALL_SEARCH = dict(n_subsets=12, keep_per_subset=20, max_candidates=60)


def test_the_action_camera_is_named_from_the_structure_alone():
    # The benchmark's cam3 (f 640 px, k1 -0.25, k2 0.08): the linear DLT leaves ~2 px on
    # the right names, as much as on a rotation of them; through a fitted lens they stand out.
    scene = with_action_camera(standard_trial("full", seed=0, motion_seconds=0.1), -0.25, 0.08)
    truth = scene.cameras[2].model.project(scene.structure.points)
    assert calibrate_dlt(scene.structure.points, truth).rms > 1.0
    points = truth + np.random.default_rng(1).normal(0.0, 0.1, truth.shape)
    found = identify_control_points(points[::-1], scene.structure, camera_name="cam3",
                                    **_SMALL_SEARCH)
    np.testing.assert_array_equal(found.image_index, np.arange(12)[::-1])
    np.testing.assert_array_equal(found.uv, points)
    assert found.rms < 0.15 and found.runner_up_rms > 10 * found.rms
    assert found.camera.distortion is not None and found.camera.distortion.k1 < -0.15
    # the camera projects onto the observed pixels
    np.testing.assert_allclose(project(found.camera, scene.structure.points), points, atol=0.4)


@pytest.mark.parametrize("seed", [8, 10, 31])
def test_a_distorted_camera_is_named_right_or_refused(seed):
    # Random wide-lens poses with noise, hidden beads and spurious points (these seeds:
    # 11 and 10 beads named through a fitted lens, one camera refused;
    # ``python -m benchmarks.bench_lens --only poses`` counts 40 such poses): every
    # bead it names is the right one, or it refuses in one line saying which rows
    # to add. The default search: with a smaller one the linear search can miss the
    # right names altogether and accept 8 wrong ones, which no lens puts right.
    rng = np.random.default_rng(seed)
    camera = wide_lens_camera(rng, THESIS_STRUCTURE.points)
    noise = rng.uniform(0.03, 0.3)
    points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=noise,
                                  hidden=int(rng.integers(0, 3)), extra=int(rng.integers(0, 3)))
    try:
        found = identify_control_points(points, THESIS_STRUCTURE, camera_name="cam3")
    except CalibrationError as error:
        message = str(error)
        assert message.startswith("cam3: ") and "corrections file" in message
        assert "\n" not in message
        return
    named = found.matched
    assert named.sum() >= 7 and not (named & ~seen).any()
    np.testing.assert_allclose(found.uv[named], truth[named], atol=4 * noise)


def test_an_undistorted_camera_never_looks_for_a_lens(monkeypatch):
    # Every bead named at the noise floor: the linear verdict stands, nothing refitted.
    def forbidden(*args, **kwargs):
        raise AssertionError("the lens search ran")

    monkeypatch.setattr(distorted, "_refitted", forbidden)
    rng = np.random.default_rng(60)
    for _ in range(2):
        camera = structure_camera(rng, THESIS_STRUCTURE.points)
        points, truth, seen = observe(rng, camera, THESIS_STRUCTURE, noise=0.05, extra=2)
        found = identify_control_points(points, THESIS_STRUCTURE, **_SMALL_SEARCH)
        assert_identified(found, truth, seen, tolerance=0.3)
        assert found.camera.distortion is None



def test_a_fit_run_to_the_solvers_limit_ends_the_decision(monkeypatch):
    # bench_lens's random pose 21: lens fits of wrongly named beads run to least_squares'
    # own evaluation limit. Fitted to the end once they are settled, so the decision ends
    # (named right or refused) instead of fitting them again for ever.
    image, truth, seen, noise = random_pose(21)
    real_fit, calls = distorted.lens_residuals, []

    def counted(*args, **kwargs):
        calls.append(kwargs.get("max_evaluations"))
        assert len(calls) < 300, "the lens fits go on for ever"  # 64 fits settle it
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(distorted, "lens_residuals", counted)
    try:
        found = identify_control_points(image, THESIS_STRUCTURE, camera_name="cam3")
    except CalibrationError as error:
        assert "\n" not in str(error)
    else:
        named = found.matched
        assert not (named & ~seen).any() and np.all(np.abs(found.uv[named] - truth[named]) < 4 * noise)
    assert None in calls  # the close candidates were fitted to the end
