"""Identification through a known lens: an action camera's control points named on ideal pixels."""

import numpy as np
from solver import THESIS_STRUCTURE, project
from solver.board_lens import BoardLens
from solver.dlt import DLTCamera
from tracker.lens.identify import identify_through_lens

LENS = BoardLens("pinhole", (320, 256), 160.0, 160.0, 161.5, 126.0, (-0.25, 0.08, 0.0, 0.0, 0.0))


def _observed(seed=0):
    """The structure 75 cm from an action camera (f = 160 px at 320 px wide), observed px, and spurious points."""
    points = THESIS_STRUCTURE.points - THESIS_STRUCTURE.points.mean(axis=0)
    pose = np.column_stack([np.eye(3), [12.0, 5.0, 75.0]])
    camera = DLTCamera.from_coefficients(DLTCamera.from_matrix(LENS.camera_matrix @ pose).coefficients,
                                         distortion=LENS)
    rng = np.random.default_rng(seed)
    beads = project(camera, points) + rng.normal(0, 0.05, (12, 2))
    spurious = rng.uniform([20, 20], [300, 236], (3, 2))
    order = rng.permutation(15)
    return np.concatenate([beads, spurious])[order], order, beads


def test_through_the_lens_names_every_bead_in_observed_pixels():
    candidates, order, beads = _observed()
    found = identify_through_lens(candidates, THESIS_STRUCTURE, lens=LENS)
    assert found.matched.all() and found.rms < 0.2
    np.testing.assert_allclose(found.uv, beads, atol=1e-6)
    where = np.argsort(order)  # candidate row of each original row
    np.testing.assert_array_equal(found.image_index, where[:12])
    np.testing.assert_allclose(project(found.camera, THESIS_STRUCTURE.points), beads, atol=0.3)  # the lens carried


def test_placed_points_are_kept_as_given():
    candidates, _, beads = _observed()
    fixed = {"CP1": tuple(beads[0] + 0.01), "CP2": (np.nan, np.nan)}
    found = identify_through_lens(candidates, THESIS_STRUCTURE, lens=LENS, fixed=fixed)
    assert tuple(found.uv[0]) == fixed["CP1"] and found.manual[0]
    assert np.isnan(found.uv[1]).all()
