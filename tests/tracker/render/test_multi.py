"""Tests of the N-camera trial: the standard trial's cameras, plus views around the subject."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.errors import InputError
from tracker.render import MAX_CAMERAS, MIN_CAMERAS, multi_camera_trial, standard_trial, target_positions


def _same_camera(a, b) -> bool:
    return (a.name == b.name and a.rate_hz == b.rate_hz and a.motion_frames == b.motion_frames
            and a.calibration_start_s == b.calibration_start_s and a.motion_start_s == b.motion_start_s
            and np.array_equal(a.model.coefficients(), b.model.coefficients())
            and np.array_equal(a.panel_corners, b.panel_corners) and np.array_equal(a.distractors, b.distractors)
            and a.occlusions == b.occlusions)


@pytest.mark.parametrize("size", ["small", "full"])
def test_two_cameras_are_the_standard_trial_and_more_keep_them(size):
    standard = standard_trial(size, seed=3)
    for count in range(MIN_CAMERAS, MAX_CAMERAS + 1):
        scene = multi_camera_trial(count, size, seed=3)
        assert len(scene.cameras) == count
        assert all(_same_camera(a, b) for a, b in zip(scene.cameras[:2], standard.cameras))
        assert scene.targets == standard.targets and scene.seed == 3


@pytest.mark.parametrize("size", ["small", "full"])
def test_six_cameras_differ_and_keep_every_target_apart_in_their_images(size):
    scene = multi_camera_trial(MAX_CAMERAS, size)
    cameras = scene.cameras
    assert [c.name for c in cameras] == [f"cam{i}" for i in range(1, 7)]
    assert len({c.rate_hz for c in cameras}) == 6 and min(c.rate_hz for c in cameras) == cameras[0].rate_hz
    assert len({round(c.motion_start_s * c.rate_hz % 1.0, 3) for c in cameras}) == 6  # phases differ
    centres = np.array([c.model.centre for c in cameras])
    assert np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(6, 1)].min() > 80.0
    first = cameras[0]
    times = np.linspace(first.motion_start_s, first.motion_start_s + (first.motion_frames - 1) / first.rate_hz, 60)
    positions = target_positions(scene.bodies, scene.targets, times)
    for camera in cameras[2:]:
        end = camera.motion_start_s + (camera.motion_frames - 1) / camera.rate_hz
        assert abs(camera.motion_start_s - first.motion_start_s) < 0.03 and abs(end - times[-1]) < 0.03
        uv = camera.model.project(positions)  # (T, 6, 2)
        assert np.all((uv > 5) & (uv < [camera.width - 5, camera.height - 5])), camera.name
        gaps = np.linalg.norm(uv[:, :, None] - uv[:, None], axis=-1)[:, *np.triu_indices(6, 1)]
        assert gaps.min() > (9.0 if size == "small" else 25.0), camera.name


def test_lens_terms_reach_every_camera():
    scene = multi_camera_trial(4, "small", distortion=(-0.1, 0.02))
    assert all((c.model.k1, c.model.k2) == (-0.1, 0.02) for c in scene.cameras)


@pytest.mark.parametrize("count", [0, 1, 7, 2.0, True, "3"])
def test_camera_counts_outside_two_to_six_are_refused_in_one_line(count):
    with pytest.raises(InputError, match="from 2 to 6") as error:
        multi_camera_trial(count)
    assert "\n" not in str(error.value)


def test_a_decoy_draws_the_target_elsewhere_and_the_truth_says_unseen():
    from dataclasses import replace

    from tracker.render import Decoy, render_camera

    scene = multi_camera_trial(2, "small", motion_seconds=0.05, noise_sigma=0.0)
    camera = scene.cameras[1]
    start = camera.motion_start_s + 1.5 / camera.rate_hz
    decoy = Decoy("B", start, start + 2.0 / camera.rate_hz, (7.0, -4.0))  # motion frames 2 and 3
    plain = list(render_camera(scene, 1))
    moved = list(render_camera(replace(scene, cameras=(scene.cameras[0], replace(camera, decoys=(decoy,)))), 1))
    b = scene.target_names.index("B")
    shown = [i for i, f in enumerate(plain) if not f.calibration and decoy.start_s <= f.time <= decoy.end_s]
    assert len(shown) == 2
    for i, (a, m) in enumerate(zip(plain, moved)):
        np.testing.assert_array_equal(a.target_uv, m.target_uv)  # the truth keeps the target's place
        assert m.visible[b] == (a.visible[b] and i not in shown)
        if i not in shown:
            np.testing.assert_array_equal(a.image, m.image)
            continue
        u, v = np.rint(a.target_uv[b]).astype(int)
        du, dv = np.rint(a.target_uv[b] + (7.0, -4.0)).astype(int)
        assert int(a.image[v, u]) > int(m.image[v, u]) + 40  # the spot left the target ...
        assert int(m.image[dv, du]) > int(a.image[dv, du]) + 40  # ... for the wrong place
