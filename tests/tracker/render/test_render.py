"""Tests of the synthetic renderer: spots, cameras, motion, scenes, trials and their truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from solver.dlt import DLTCamera, calibrate_dlt, project
from solver.jca import ankle_angles
from tracker.errors import InputError
from tracker.render import (
    CameraSetup,
    CoefficientCamera,
    Occlusion,
    PinholeCamera,
    RigidBody,
    Scene,
    Target,
    Trajectory,
    draw_spots,
    load_truth,
    look_at,
    render_camera,
    render_trial,
    standard_trial,
    target_positions,
)
from tracker.render.standard import STANDARD_PERIOD_S
from tracker.video import read_all_frames


def centroid(image: np.ndarray, centre, half: int = 12) -> np.ndarray:
    """Intensity-weighted centroid (u, v) of a window of ``image`` around ``centre``."""
    u0, v0 = np.rint(centre).astype(int)
    window = image[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1].astype(float)
    vv, uu = np.mgrid[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1]
    return np.array([(window * uu).sum(), (window * vv).sum()]) / window.sum()


# --- spots -----------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    u=st.floats(40, 56), v=st.floats(40, 56), diameter=st.floats(3.0, 14.0), profile=st.sampled_from(["disc", "gaussian"])
)
def test_still_spot_centroid_is_its_centre(u, v, diameter, profile):
    image = np.zeros((96, 96), np.float32)
    draw_spots(image, np.array([[u, v]]), diameter, 100.0, profile=profile)
    np.testing.assert_allclose(centroid(image, (u, v), half=36), [u, v], atol=5e-3)


def test_spot_fwhm_and_peak():
    image = np.zeros((64, 64), np.float32)
    draw_spots(image, np.array([[32.0, 32.0]]), 12.0, 200.0, supersample=8)
    assert image[32, 32] == pytest.approx(200.0, rel=1e-3)
    # Half maximum at the radius: pixel centres 6 px away.
    assert image[32, 38] == pytest.approx(100.0, rel=0.03)
    assert image[32, 26] == pytest.approx(100.0, rel=0.03)


@settings(max_examples=25, deadline=None)
@given(start=st.tuples(st.floats(26, 36), st.floats(26, 36)), step=st.tuples(st.floats(-1, 1), st.floats(-1, 1)), samples=st.integers(2, 12))
def test_blurred_spot_centroid_is_mean_of_samples_and_flux_is_kept(start, step, samples):
    path = np.asarray(start) + np.arange(samples)[:, None] * np.asarray(step)
    blurred = np.zeros((64, 64), np.float32)
    still = np.zeros((64, 64), np.float32)
    draw_spots(blurred, path[None], 5.0, 100.0)
    draw_spots(still, path[:1], 5.0, 100.0)
    np.testing.assert_allclose(centroid(blurred, path.mean(axis=0), half=20), path.mean(axis=0), atol=2e-3)
    assert blurred.sum() == pytest.approx(still.sum(), rel=1e-4)


def test_spots_clip_at_edges_skip_nan_and_add():
    image = np.zeros((20, 30), np.float32)
    draw_spots(image, np.array([[-0.3, 10.0], [np.nan, 5.0], [100.0, 100.0]]), 6.0, 50.0)
    assert image[:, :4].max() > 20 and image[:, 10:].max() == 0
    twice = np.zeros((20, 30), np.float32)
    draw_spots(twice, np.array([[15.0, 10.0], [15.0, 10.0]]), 4.0, 10.0)
    once = np.zeros((20, 30), np.float32)
    draw_spots(once, np.array([[15.0, 10.0]]), 4.0, 20.0)
    np.testing.assert_allclose(twice, once, atol=1e-4)


def test_spot_errors():
    image = np.zeros((10, 10), np.float32)
    with pytest.raises(InputError):
        draw_spots(image, np.zeros((2, 3)), 4.0, 1.0)
    with pytest.raises(InputError):
        draw_spots(image, np.zeros((2, 2)), [4.0], 1.0)
    with pytest.raises(InputError):
        draw_spots(image, np.zeros((1, 2)), 0.0, 1.0)
    with pytest.raises(InputError):
        draw_spots(np.zeros((10, 10), np.uint8), np.zeros((1, 2)), 4.0, 1.0)
    with pytest.raises(InputError):
        draw_spots(image, np.zeros((1, 2)), 4.0, 1.0, profile="square")


# --- cameras ----------------------------------------------------------------------------


def _pinhole(**extra) -> PinholeCamera:
    centre = np.array([250.0, 120.0, 60.0])
    target = np.array([17.0, 17.0, -15.0])
    return PinholeCamera(1500.0, (330.0, 250.0), look_at(centre, target, roll_deg=4.0), centre, skew=0.5, aspect=1.01, **extra)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 45), st.floats(-10, 45), st.floats(-50, 20)), min_size=1, max_size=20))
def test_pinhole_projection_is_the_dlt_of_its_coefficients(points):
    camera = _pinhole()
    xyz = np.asarray(points)
    dlt = DLTCamera.from_coefficients(camera.coefficients())
    np.testing.assert_allclose(camera.project(xyz), project(dlt, xyz), atol=1e-8)
    coefficient_camera = CoefficientCamera(camera.coefficients())
    np.testing.assert_allclose(coefficient_camera.project(xyz), camera.project(xyz), atol=1e-8)
    np.testing.assert_allclose(coefficient_camera.depth(xyz), camera.depth(xyz), rtol=1e-9)


def test_look_at_and_principal_distance_from_coefficients():
    camera = _pinhole()
    np.testing.assert_allclose(camera.project(np.array([17.0, 17.0, -15.0])), camera.principal_point, atol=1e-9)
    recovered = CoefficientCamera(camera.coefficients()).principal_distance_px
    assert recovered == pytest.approx(1500.0 * np.sqrt(1.01), rel=1e-9)
    behind = camera.centre + (camera.centre - np.array([17.0, 17.0, -15.0]))
    assert np.all(np.isnan(camera.project(behind)))


def test_distortion_moves_points_radially_but_not_the_coefficients():
    plain, distorted = _pinhole(), _pinhole(k1=-0.2, k2=0.05)
    np.testing.assert_array_equal(plain.coefficients(), distorted.coefficients())
    point = np.array([30.0, 0.0, 10.0])
    offset_plain = plain.project(point) - plain.principal_point
    offset_distorted = distorted.project(point) - distorted.principal_point
    assert np.linalg.norm(offset_distorted) < np.linalg.norm(offset_plain)  # barrel: k1 < 0


def test_camera_validation():
    with pytest.raises(InputError):
        PinholeCamera(1000.0, (0.0, 0.0), np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(InputError):
        look_at(np.zeros(3), np.zeros(3))


# --- motion ----------------------------------------------------------------------------


def test_trajectory_hits_keyframes_and_bodies_stay_rigid():
    scene = standard_trial("small")
    foot = scene.bodies[0].trajectory
    rotations, translations = foot.pose(foot.times)
    np.testing.assert_allclose(translations, foot.translations, atol=1e-12)
    np.testing.assert_allclose(rotations, Rotation.from_rotvec(foot.rotvecs).as_matrix(), atol=1e-12)
    times = np.linspace(foot.times[0], foot.times[-1], 97)
    positions = target_positions(scene.bodies, scene.targets, times)
    distances = np.linalg.norm(positions[:, :, None] - positions[:, None, :], axis=-1)
    same_body = np.array([[a.body == b.body for b in scene.targets] for a in scene.targets])
    np.testing.assert_allclose(distances[:, same_body], np.broadcast_to(distances[0, same_body], distances[:, same_body].shape), atol=1e-9)


def test_standard_targets_give_the_designed_ankle_angles():
    """Target placement agrees with solver.jca: at keyframes the JCA angles are the designed ones."""
    scene = standard_trial("small")
    times = scene.bodies[0].trajectory.times[5:40:3]
    positions = target_positions(scene.bodies, scene.targets, times)
    angles = ankle_angles(positions[:, :3], positions[:, 3:], scene.jca)
    phase = 2 * np.pi * (times - 4.05) / STANDARD_PERIOD_S
    np.testing.assert_allclose(angles.dorsi_plantar, 15 * np.sin(phase + 0.5), atol=1e-6)
    np.testing.assert_allclose(angles.inversion_eversion, 8 * np.sin(2 * phase), atol=1e-6)
    np.testing.assert_allclose(angles.medial_lateral, 6 * np.sin(phase + 2), atol=1e-6)


@pytest.mark.parametrize("size", ["small", "full", "960x720"])
def test_standard_geometry(size):
    """Targets in view, cameras 60-90 degrees apart, two targets pass within 10 px in camera 1."""
    scene = standard_trial(size)
    axes = [cam.model.rotation[2] for cam in scene.cameras]
    assert 60 <= np.degrees(np.arccos(axes[0] @ axes[1])) <= 90
    for cam in scene.cameras:
        distance = np.linalg.norm(cam.model.centre - np.array([17.5, 17.5, -15.0]))
        assert 250 <= distance <= 300
        cp = cam.model.project(scene.structure.points)
        assert np.all((cp >= 0) & (cp < [cam.width, cam.height]))
    cam = scene.cameras[0]
    uv = cam.model.project(target_positions(scene.bodies, scene.targets, cam.nominal_times()[cam.calibration_frames :]))
    pairs = np.linalg.norm(uv[:, :, None] - uv[:, None, :], axis=-1)[:, *np.triu_indices(6, 1)]
    assert pairs.min() <= 10.0
    assert pairs.min() >= 7.0  # close, but the spots (about 5 px) do not merge


# --- scenes and rendering ---------------------------------------------------------------


def _flat_scene(**camera_changes) -> Scene:
    """One 160x128 camera, flat background, no noise: exact pixel truth."""
    centre = np.array([17.5 + 260.0, 17.5 + 60.0, 20.0])
    model = PinholeCamera(380.0, (79.5, 63.5), look_at(centre, (17.5, 17.5, -15.0)), centre)
    setup = dict(
        name="cam1", model=model, width=160, height=128, rate_hz=50.0, calibration_start_s=1.0, motion_start_s=2.0,
        motion_frames=10, panel_corners=np.array([[2.0, 20.0], [22.0, 20.0], [22.0, 64.0], [2.0, 64.0]]),
        noise_sigma=0.0, background_texture=0.0, background_ramp=0.0, background_level=20.0, calibration_frames=5,
    )
    setup.update(camera_changes)
    trajectory = Trajectory(np.array([2.0, 2.2]), np.array([[10.0, 15.0, -20.0], [25.0, 20.0, -10.0]]), np.zeros((2, 3)))
    return Scene(
        cameras=(CameraSetup(**setup),),
        bodies=(RigidBody("box", trajectory),),
        targets=(Target("P", "box", (0.0, 0.0, 0.0), 4.0, 150.0), Target("Q", "box", (0.0, 10.0, 5.0), 4.0, 150.0)),
        bead_diameter_cm=4.0,
    )


def test_rendered_frames_carry_their_truth():
    scene = _flat_scene(shutter_fraction=1.0)  # long exposure: about 2 px of blur
    frames = list(render_camera(scene, 0))
    camera = scene.cameras[0]
    np.testing.assert_allclose([f.time for f in frames], camera.nominal_times())
    cal = frames[0].image.astype(float) - 20.0
    beads = camera.model.project(scene.structure.points)
    separation = np.linalg.norm(beads[:, None] - beads[None], axis=-1) + np.eye(len(beads)) * 1e9
    isolated = beads[separation.min(axis=1) >= 14.0]
    assert len(isolated) >= 6
    for uv in isolated:
        np.testing.assert_allclose(centroid(cal, uv, half=6), uv, atol=0.05)
    moving = [f for f in frames if not f.calibration]
    assert all(f.visible.all() for f in moving)
    for frame in moving:
        for uv in frame.target_uv:
            np.testing.assert_allclose(centroid(frame.image.astype(float) - 20.0, uv, half=9), uv, atol=0.05)
    # Motion blur: the spot is elongated along its image motion.
    frame = moving[4]
    ends = camera.model.project(target_positions(scene.bodies, scene.targets[:1], [frame.time - 0.01, frame.time + 0.01]))[:, 0]
    motion = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
    u0, v0 = np.rint(frame.target_uv[0]).astype(int)
    window = frame.image[v0 - 8 : v0 + 9, u0 - 8 : u0 + 9].astype(float) - 20.0
    vv, uu = np.mgrid[-8:9, -8:9]
    offsets = np.stack([uu + u0 - frame.target_uv[0, 0], vv + v0 - frame.target_uv[0, 1]], axis=-1)
    along = (window * (offsets @ motion) ** 2).sum() / window.sum()
    across = (window * (offsets @ np.array([-motion[1], motion[0]])) ** 2).sum() / window.sum()
    assert along > across + 0.2


def test_render_is_deterministic_and_seed_matters():
    scene = _flat_scene(noise_sigma=2.0, background_texture=6.0)
    first = [f.image for f in render_camera(scene, 0)]
    again = [f.image for f in render_camera(scene, 0)]
    other = [f.image for f in render_camera(scene.with_options(seed=1), 0)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not np.array_equal(first[3], other[3])


def test_a_camera_given_by_coefficients_renders_like_its_pinhole():
    scene = _flat_scene(noise_sigma=2.0)
    pinhole = scene.cameras[0].model
    as_dlt = scene.with_options(cameras=(replace(scene.cameras[0], model=CoefficientCamera(pinhole.coefficients())),))
    for a, b in zip(render_camera(scene, 0), render_camera(as_dlt, 0)):
        assert np.abs(a.image.astype(int) - b.image).max() <= 1
        np.testing.assert_allclose(a.target_uv, b.target_uv, atol=1e-8)


def test_occlusion_hides_the_target_and_flags_it():
    scene = _flat_scene(occlusions=(Occlusion("Q", 2.03, 2.09),))
    frames = [f for f in render_camera(scene, 0) if not f.calibration]
    hidden = [f for f in frames if 2.03 <= f.time <= 2.09]
    assert len(hidden) == 3
    for frame in hidden:
        assert frame.visible.tolist() == [True, False]
        u, v = np.rint(frame.target_uv[1]).astype(int)
        assert frame.image[v - 1 : v + 2, u - 1 : u + 2].max() <= 21  # only the flat background


def test_drops_and_duplicates():
    scene = _flat_scene(dropped_frames=(7,), duplicated_frames=(9,))
    frames = list(render_camera(scene, 0))
    nominal = [f.nominal_index for f in frames]
    assert nominal == [0, 1, 2, 3, 4, 5, 6, 8, 9, 9, 10, 11, 12, 13, 14]
    assert np.array_equal(frames[8].image, frames[9].image)


def test_scene_validation():
    with pytest.raises(InputError):
        _flat_scene(calibration_frames=4)
    with pytest.raises(InputError):
        _flat_scene(motion_start_s=1.05)
    with pytest.raises(InputError):
        _flat_scene(occlusions=(Occlusion("Z", 0.0, 1.0),))
    with pytest.raises(InputError):
        standard_trial("huge")


def test_render_trial_writes_videos_and_truth(tmp_path):
    scene = standard_trial("small", motion_seconds=0.15)
    truth = render_trial(scene, tmp_path)
    loaded = load_truth(tmp_path)
    assert [p.name for p in loaded.video_paths] == ["cam1.mkv", "cam2.mkv"]
    for cam, again, setup in zip(truth.cameras, loaded.cameras, scene.cameras):
        frames = read_all_frames(tmp_path / cam.video)
        assert frames.shape == (cam.n_frames, 256, 320)
        assert cam.calibration.sum() == 8 and cam.calibration[:8].all()
        np.testing.assert_array_equal(again.frame_times, cam.frame_times)
        np.testing.assert_array_equal(again.target_uv, cam.target_uv)
        np.testing.assert_array_equal(again.visible, cam.visible)
        assert cam.rate_hz == setup.rate_hz and cam.exposure_s == pytest.approx(0.25 / setup.rate_hz)
        # The true coefficients are exact: a DLT on the true control points returns them.
        fitted = calibrate_dlt(scene.structure.points, cam.control_points_uv)
        np.testing.assert_allclose(fitted.coefficients, cam.coefficients, rtol=1e-6, atol=1e-9)
        assert fitted.rms < 1e-6
    hidden = ~truth.cameras[1].visible[~truth.cameras[1].calibration]
    assert hidden[:, 4].any() and not np.delete(hidden, 4, axis=1).any()  # only E, only in cam2
    assert truth.cameras[0].visible[~truth.cameras[0].calibration].all()
    times = np.linspace(4.0, 4.3, 11)
    np.testing.assert_array_equal(loaded.target_positions(times), truth.target_positions(times))
    assert loaded.jca == truth.jca and loaded.target_names == ("A", "B", "C", "D", "E", "F")


def test_calibration_videos_are_separate_files(tmp_path):
    scene = standard_trial("small", motion_seconds=0.05, rates_hz=(100.0,), calibration_videos=True)
    truth = render_trial(scene, tmp_path)
    assert [p.name for p in truth.calibration_video_paths] == ["cam1_cal.mkv"]
    cal, main = truth.calibration_cameras[0], truth.cameras[0]
    assert cal.calibration.all() and cal.n_frames == 8 and not main.calibration.any()
    assert read_all_frames(tmp_path / "cam1_cal.mkv").shape[0] == 8
    assert load_truth(tmp_path).calibration_cameras[0].n_frames == 8


def test_load_truth_errors(tmp_path):
    with pytest.raises(InputError):
        load_truth(tmp_path)
