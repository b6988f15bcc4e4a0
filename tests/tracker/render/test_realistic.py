"""Tests of the realistic preset: its truth is exact, its effects are what they claim, the standard trial is untouched."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from tracker.errors import InputError
from tracker.render import realistic_trial, render_camera, standard_trial
from tracker.render.encode import LabVideoWriter
from tracker.render.lab import LabCamera, flicker_level, static_images
from tracker.render.motion import body_poses, target_positions
from tracker.render.raycast import pixel_rays
from tracker.render.subject import PomPom, render_dynamic, target_visibility
from tracker.video import read_all_frames


@pytest.fixture(scope="module")
def lab():
    return realistic_trial(seed=3, size="small", motion_seconds=0.9)


@pytest.fixture(scope="module")
def occluded_camera(lab):
    index = [c.name for c in lab.scene.cameras].index(lab.occluded["camera"])
    return LabCamera(lab, index)


def blob_centroid(image: np.ndarray, uv, half: int = 4) -> np.ndarray:
    """Centroid (u, v) of the light above the window's border level around ``uv``."""
    u0, v0 = np.rint(uv).astype(int)
    window = image[v0 - half: v0 + half + 1, u0 - half: u0 + half + 1].astype(float)
    border = np.concatenate([window[0], window[-1], window[:, 0], window[:, -1]])
    weight = np.clip(window - np.percentile(border, 75), 0, None)
    vv, uu = np.mgrid[v0 - half: v0 + half + 1, u0 - half: u0 + half + 1]
    return np.array([(weight * uu).sum(), (weight * vv).sum()]) / weight.sum()


def _visibility_over(lab, index, times):
    camera = lab.scene.cameras[index]
    bodies = lab.scene.bodies + lab.extra_bodies
    radii = np.array([t.diameter_cm / 2 for t in lab.scene.targets])
    all_poses = body_poses(bodies, times)
    all_centres = target_positions(lab.scene.bodies, lab.scene.targets, times)
    out = []
    for k in range(len(times)):
        poses = {name: (r[k], p[k]) for name, (r, p) in all_poses.items()}
        out.append(target_visibility(lab.solids, poses, camera.model, all_centres[k], radii))
    return np.array(out)


def test_standard_trial_renders_byte_for_byte_as_before():
    # Hashes of the frames and truth rows of main's renderer before the realistic preset existed.
    expected = ("262e481534d3441a3c4f85fcb281734176352573ad0ea4b3fd45da3c09930d1a",
                "9d53897678971cde8e1d843acaa23b9402a54de27c576ebf78f7d8ec72bac41d")
    for index in (0, 1):
        digest = hashlib.sha256()
        for frame in render_camera(standard_trial("small", motion_seconds=0.05), index):
            digest.update(frame.image.tobytes())
            digest.update(frame.target_uv.tobytes())
        assert digest.hexdigest() == expected[index]


def test_a_still_pom_pom_is_seen_where_its_centre_projects():
    scene = standard_trial("full")
    model = scene.cameras[0].model
    v, u = np.mgrid[0:1024, 0:1280].astype(np.float32)
    rays = pixel_rays(model, u, v)
    rng = np.random.default_rng(5)
    light = {"direction": np.array([0.5, -0.3, 0.81], np.float32) / 1.0, "key": 200.0, "ambient": 115.0}
    light["direction"] /= np.linalg.norm(light["direction"])
    errors = []
    for _ in range(8):
        centre = np.array([17.5, 17.5, -15.0]) + rng.uniform(-8, 8, 3)
        image = np.zeros((1024, 1280), np.float32)
        render_dynamic(image, model, rays, (), lambda j: {}, centre[None, None, :], np.array([0.3]), [PomPom.random(rng)], light, 1)
        truth = model.project(centre)
        u0, v0 = np.rint(truth).astype(int)
        window = image[v0 - 8: v0 + 9, u0 - 8: u0 + 9]
        vv, uu = np.mgrid[v0 - 8: v0 + 9, u0 - 8: u0 + 9]
        errors.append(np.array([(window * uu).sum(), (window * vv).sum()]) / window.sum() - truth)
    # One-sided light moves the brightness centroid a little toward the light; the fuzz has no first harmonic.
    assert np.abs(np.array(errors)).max() < 0.15


def test_beads_are_bright_blobs_at_their_truth(lab):
    calibration, _, _ = static_images(lab, 0)
    model = lab.scene.cameras[0].model
    uv = model.project(lab.scene.structure.points)
    for k, point in enumerate(uv):
        others = np.delete(uv, k, axis=0)
        if np.min(np.linalg.norm(others - point, axis=1)) < 10 or not (10 < point[0] < 310 and 10 < point[1] < 246):
            continue
        assert np.linalg.norm(blob_centroid(calibration, point) - point) < 0.5


def test_visible_targets_are_bright_blobs_at_their_truth(occluded_camera):
    camera = occluded_camera
    start = camera.camera.calibration_frames
    checked = 0
    for nominal in range(start, start + 60, 12):
        frame = camera.frame(nominal)
        for p in np.flatnonzero(frame.visible):
            others = np.delete(frame.target_uv, p, axis=0)
            if np.min(np.linalg.norm(others - frame.target_uv[p], axis=1)) < 9:
                continue
            error = np.linalg.norm(blob_centroid(frame.image, frame.target_uv[p]) - frame.target_uv[p])
            assert error < 0.6, (nominal, p, error)
            checked += 1
    assert checked >= 10


def test_the_other_leg_hides_its_target_for_about_the_time_asked(lab):
    index = [c.name for c in lab.scene.cameras].index(lab.occluded["camera"])
    target = lab.scene.target_names.index(lab.occluded["target"])
    step = 0.01
    times = lab.occluded["time_s"] + np.arange(-0.4, 0.4, step)
    visible = _visibility_over(lab, index, times)[:, target]
    middle = len(times) // 2
    assert not visible[middle]
    seen = np.flatnonzero(visible)
    start, end = seen[seen < middle].max() + 1, seen[seen > middle].min()  # the hidden run around the aim
    assert 0.2 < (end - start) * step < 0.45


def test_a_hidden_target_leaves_no_blob_and_its_truth_says_so(lab, occluded_camera):
    camera = occluded_camera
    target = lab.scene.target_names.index(lab.occluded["target"])
    nominal = camera.camera.calibration_frames + int(np.argmin(np.abs(
        camera.times[camera.camera.calibration_frames:] - lab.occluded["time_s"])))
    frame = camera.frame(nominal)
    assert not frame.visible[target]
    u, v = np.rint(frame.target_uv[target]).astype(int)
    # The other leg's skin is all there is where the pom-pom would be.
    assert frame.image[v - 1: v + 2, u - 1: u + 2].max() < 185


def _inside(solid, points: np.ndarray) -> np.ndarray:
    q = (points - np.asarray(solid.centre)) / np.asarray(solid.semi_axes)
    if solid.kind == "ellipsoid":
        return (q**2).sum(axis=1) < 1
    return ((q[:, :2] ** 2).sum(axis=1) < 1) & (points[:, 2] >= solid.z_range[0]) & (points[:, 2] <= solid.z_range[1])


def test_targets_sit_tangent_on_the_skin_or_shoe(lab):
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(4000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for target in lab.scene.targets:
        local = np.asarray(target.local, float)
        r = target.diameter_cm / 2
        solids = [s for s in lab.solids if s.body == target.body]
        touching = [np.any(_inside(s, local + scale * r * directions)) for s in solids for scale in (0.97, 1.1)]
        touching = np.array(touching).reshape(len(solids), 2)
        assert not touching[:, 0].any(), target.name  # nothing cuts the pom-pom
        assert touching[:, 1].any(), target.name  # but it rests on its skin or shoe


def test_flicker_swings_every_six_frames_at_119_88_and_barely_at_100():
    lab = realistic_trial(seed=1)
    optics = lab.optics[0]
    for rate, period in ((119.88, 119.88 / (2 * optics.mains_hz - 119.88)), (100.0, None)):
        t = 4.0 + np.arange(240) / rate
        level = flicker_level(optics, t - 0.25 / rate, t + 0.25 / rate)
        spectrum = np.abs(np.fft.rfft(level - level.mean()))
        if period is None:
            assert np.ptp(level[:12]) < 0.01
        else:
            assert np.ptp(level) > 0.05
            peak = np.argmax(spectrum[1:]) + 1
            assert abs(240 / peak - abs(period)) < 0.3


def test_rendered_room_follows_the_flicker(occluded_camera):
    camera = occluded_camera
    frames = [camera.frame(k) for k in (0, 1, 2, 3)]
    exposure = camera.camera.exposure_s
    level = flicker_level(camera.optics, camera.times[:4] - exposure / 2, camera.times[:4] + exposure / 2)
    region = (slice(0, 60), slice(100, 220))
    means = np.array([f.image[region].mean() for f in frames])
    np.testing.assert_allclose(means / means[0], level / level[0], atol=0.01)


def test_seeds_reproduce_and_differ():
    from tracker.render.room import render_room

    def look(lab):
        camera = lab.scene.cameras[0]
        room, _ = render_room(lab.room, camera.model, 160, 128, supersample=1)
        return camera.model.coefficients(), lab.clutter, lab.optics, room

    a, b, c = (look(realistic_trial(seed=s)) for s in (7, 7, 8))
    for x, y in zip(a, b):
        assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
    assert not np.allclose(a[0], c[0]) and a[2] != c[2]
    assert np.abs(a[3] - c[3]).mean() > 5


def test_mjpeg_is_written_at_the_quality_asked(tmp_path):
    import cv2

    rng = np.random.default_rng(0)
    frames = [cv2.GaussianBlur(rng.integers(0, 255, (64, 80)).astype(np.uint8), (0, 0), 2) for _ in range(3)]
    with LabVideoWriter(tmp_path / "v.mkv", 80, 64, 100.0, "MJPG", quality=65) as writer:
        for frame in frames:
            writer.write(frame)
    decoded = read_all_frames(tmp_path / "v.mkv")
    for got, frame in zip(decoded, frames):
        expected = cv2.imdecode(cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 65])[1], cv2.IMREAD_GRAYSCALE)
        assert np.array_equal(got, expected)


def test_bad_arguments_are_one_line_errors():
    with pytest.raises(InputError, match="size"):
        realistic_trial(size="huge")
    with pytest.raises(InputError, match="frame rates"):
        realistic_trial(rates_hz=(100, 100, 100))


def test_h264_is_written_at_the_crf_asked(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import cv2

    rng = np.random.default_rng(1)
    frames = [cv2.GaussianBlur(rng.integers(0, 255, (64, 80)).astype(np.uint8), (0, 0), 3) for _ in range(4)]
    sizes = {}
    for crf in (18, 34):
        path = tmp_path / f"v{crf}.mkv"
        with LabVideoWriter(path, 80, 64, 100.0, "H264", quality=crf) as writer:
            for frame in frames:
                writer.write(frame)
        decoded = read_all_frames(path)
        assert len(decoded) == 4
        error = np.abs(decoded.astype(float) - np.array(frames, dtype=float)).mean()
        assert error < (3 if crf == 18 else 10)
        sizes[crf] = path.stat().st_size
    assert sizes[34] < sizes[18]


def test_a_shoe_on_the_floor_shades_the_floor_under_it_and_nowhere_far(lab):
    from tracker.render.room import floor_points
    from tracker.render.subject import floor_shadows

    camera = lab.scene.cameras[0]
    floor_xy = floor_points(lab.room, camera.model, camera.width, camera.height)
    seen = np.argwhere(np.isfinite(floor_xy[..., 0]))
    row, col = seen[len(seen) // 2]
    x, y = floor_xy[row, col]
    shoe = [s for s in lab.solids if s.body == "foot" and s.semi_axes[0] > 8][0]
    # Stand the foot so that its shoe's sole touches the floor above the pixel's floor point.
    translation = np.array([x, y, lab.floor_z + shoe.semi_axes[2]]) - np.asarray(shoe.centre)
    image = np.full((camera.height, camera.width), 100.0, np.float32)
    floor_shadows(image, floor_xy, camera.model, [s for s in lab.solids if s.body in ("foot", "shank")], {"foot": (np.eye(3), translation), "shank": (np.eye(3), translation + 500)}, lab.floor_z)
    assert image[row, col] == pytest.approx(100 * (1 - 0.6), abs=1.0)
    far = np.linalg.norm(floor_xy - [x, y], axis=2) > 60
    assert np.all(image[far] == 100.0)


def test_the_demo_scores_the_render_s_targets_and_lists_the_others():
    from types import SimpleNamespace

    from solver.structure import THESIS_STRUCTURE
    from tracker.pipeline.demo import compare_with_truth

    times = np.linspace(4.0, 4.2, 21)
    inside = np.array([[17.5, 17.5, -15.0], [10.0, 10.0, -20.0]])
    camera = SimpleNamespace(frame_times=times, calibration=np.zeros(21, bool), visible=np.ones((21, 2), bool))
    truth = SimpleNamespace(target_names=("A", "B"), cameras=(camera, camera),
                            target_positions=lambda t: np.broadcast_to(inside, (len(t), 2, 3)))
    measured = np.stack([inside[1] + [0.3, 0.0, 0.4], inside[0], [90.0, 90.0, 90.0]])  # B 0.5 cm off, A exact, a spurious T7
    points = SimpleNamespace(names=("B", "A", "T7"), times=times, points=np.broadcast_to(measured, (21, 3, 3)).copy())
    comparison = compare_with_truth(SimpleNamespace(points=points, angles=None), truth, THESIS_STRUCTURE)
    assert comparison.unknown == ("T7",)
    assert comparison.per_target == pytest.approx({"B": 0.5, "A": 0.0})
    assert comparison.coverage == 1.0
