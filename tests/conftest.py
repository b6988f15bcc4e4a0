"""Shared test helpers: random pinhole cameras looking at a control volume, and
the calibration structure's beads seen through a known camera."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from solver import DLTCamera
from solver.dlt import project
from solver.structure import THESIS_STRUCTURE, Structure


def look_at_rotation(centre, target, roll):
    """Rotation (3, 3) of a camera at ``centre`` looking at ``target``, rolled."""
    forward = np.asarray(target, float) - np.asarray(centre, float)
    forward /= np.linalg.norm(forward)
    helper = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else np.array([1.0, 0, 0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    cos, sin = np.cos(roll), np.sin(roll)
    return np.stack([cos * right + sin * down, -sin * right + cos * down, forward])


def random_camera(rng, azimuth, volume_centre=(0.0, 0.0, 0.0)):
    """A random pinhole camera ~150-600 units away, looking at the volume.

    Principal distance 400-3000 px, aspect 0.8-1.25, skew up to 3 % of fx,
    principal point anywhere in a 1000 x 800 px image, elevation -30..60 deg.
    """
    fx = rng.uniform(400.0, 3000.0)
    fy = fx * rng.uniform(0.8, 1.25)
    skew = fx * rng.uniform(-0.03, 0.03)
    k = np.array([[fx, skew, rng.uniform(0, 1000)], [0, fy, rng.uniform(0, 800)],
                  [0, 0, 1.0]])
    elevation = np.radians(rng.uniform(-30, 60))
    distance = rng.uniform(150.0, 600.0)
    centre = np.asarray(volume_centre) + distance * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
         np.sin(elevation)])
    target = np.asarray(volume_centre) + rng.uniform(-10, 10, size=3)
    rotation = look_at_rotation(centre, target, rng.uniform(-np.pi, np.pi))
    return DLTCamera.from_pinhole(k, rotation, -rotation @ centre)


def random_rig(rng, n_cameras, volume_centre=(0.0, 0.0, 0.0)):
    """``n_cameras`` random cameras spread in azimuth (at least ~40 deg apart)."""
    base = rng.uniform(0, 2 * np.pi)
    step = 2 * np.pi / max(n_cameras, 3)
    return [random_camera(rng, base + i * step + rng.uniform(-0.3, 0.3) * step,
                          volume_centre) for i in range(n_cameras)]


@pytest.fixture(scope="session")
def make_rig():
    """Factory ``make_rig(rng, n_cameras)`` -> list of DLTCamera."""
    return random_rig


@pytest.fixture(scope="session")
def make_camera():
    """Factory ``make_camera(rng, azimuth)`` -> DLTCamera."""
    return random_camera


THESIS_FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "thesis"


def read_table(name):
    """A fixtures/thesis CSV as a numpy structured array (empty cells -> NaN)."""
    return np.genfromtxt(THESIS_FIXTURES / name, delimiter=",", names=True, dtype=None,
                         encoding="utf-8", autostrip=True)


@pytest.fixture(scope="session")
def thesis_table():
    """Reader ``thesis_table("table1_lab_coordinates.csv")`` -> structured array."""
    return read_table


# --- a small processed trial for cine3d review (tests/tracker/test_review_*.py) ---
@pytest.fixture(scope="session")
def processed_for_review(tmp_path_factory):
    """A small MJPG render processed once per test session (read-only: edit a :func:`review_copy`): ``(out folder, truth)``.

    The output folder holds ``corrections.csv`` (the targets named once) and
    ``jca.toml`` beside the outputs, as ``cine3d demo`` leaves them.
    """
    from tracker.corrections import read_corrections
    from tracker.formats.jca_toml import read_jca_toml
    from tracker.render import render_trial, standard_trial
    from tracker.pipeline.demo import write_demo_inputs
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    videos = tmp_path_factory.mktemp("review-videos")
    truth = render_trial(standard_trial("small", seed=3, codec="MJPG"), videos)
    out = tmp_path_factory.mktemp("review-out")
    corrections, jca = write_demo_inputs(out, truth)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out, corrections=read_corrections(corrections),
                             jca=read_jca_toml(jca), show_progress=False)
    run_process(options, TrialFolder(out))
    return out, truth


@pytest.fixture
def review_copy(processed_for_review, tmp_path):
    """A copy of the processed folder (same videos) that a test may edit and re-run.

    Its manifest names the copy's own corrections file, as if the run had
    been made there.
    """
    out, truth = processed_for_review
    copy = tmp_path / "trial"
    shutil.copytree(out, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["corrections"] = str(copy / "corrections.csv")
    (copy / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return copy, truth


# ---------------------------------------------------------------------------
# bead scenes: the calibration structure seen by a known camera
# ---------------------------------------------------------------------------




def camera_matrix(centre, target, f_px, principal_point, *, up=(0.0, 0.0, 1.0), roll_deg=0.0,
                  aspect=1.0) -> np.ndarray:
    """``P = K [R | -R c]`` of a right-handed camera (x right, y down, z forward)."""
    centre = np.asarray(centre, dtype=float)
    z = np.asarray(target, dtype=float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    roll = np.radians(roll_deg)
    x, y = np.cos(roll) * x + np.sin(roll) * y, -np.sin(roll) * x + np.cos(roll) * y
    rotation = np.stack([x, y, z])
    k = np.array([[f_px, 0.0, principal_point[0]],
                  [0.0, aspect * f_px, principal_point[1]],
                  [0.0, 0.0, 1.0]])
    p = k @ np.column_stack([rotation, -rotation @ centre])
    return p / p[2, 3]


def dlt_from_matrix(p: np.ndarray) -> DLTCamera:
    """The 11 coefficients A..L from ``P`` scaled to ``P[2, 3] = 1``."""
    p = p / p[2, 3]
    return DLTCamera.from_coefficients(np.concatenate([p[0], p[2, :3], p[1]]))


def structure_camera(rng: np.random.Generator, points: np.ndarray) -> DLTCamera:
    """A realistic camera: 200-320 cm away (strong perspective), 1280 x 1024 px."""
    target = points.mean(axis=0) + rng.uniform(-5, 5, 3)
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.radians(rng.uniform(-20, 50))
    distance = rng.uniform(200, 320)
    centre = target + distance * np.array([np.cos(elevation) * np.cos(azimuth),
                                           np.cos(elevation) * np.sin(azimuth),
                                           np.sin(elevation)])
    f_px = rng.uniform(0.4, 0.8) * 1024 * distance / np.ptp(points, axis=0).max()
    principal_point = np.array([640.0, 512.0]) + rng.uniform(-20, 20, 2)
    p = camera_matrix(centre, target, f_px, principal_point,
                      roll_deg=rng.uniform(-10, 10), aspect=rng.uniform(0.98, 1.02))
    return dlt_from_matrix(p)


def observe(rng, camera, structure, *, noise=0.3, hidden=0, extra=0):
    """Noisy, shuffled image points; returns (points, truth (M, 2), seen (M,))."""
    truth = project(camera, structure.points)
    seen = np.ones(len(truth), dtype=bool)
    seen[rng.choice(len(truth), hidden, replace=False)] = False
    points = [truth[seen] + rng.normal(0.0, noise, (seen.sum(), 2))]
    low, high = truth.min(axis=0) - 40, truth.max(axis=0) + 40
    spurious = []
    while len(spurious) < extra:
        candidate = rng.uniform(low, high)
        if np.min(np.linalg.norm(truth - candidate, axis=1)) > 10:
            spurious.append(candidate)
    points = np.concatenate(points + [np.reshape(spurious, (-1, 2))])
    return points[rng.permutation(len(points))], truth, seen


def assert_identified(found, truth, seen, tolerance):
    """Every visible bead under its own name, nothing invented."""
    np.testing.assert_array_equal(found.matched, seen)
    np.testing.assert_allclose(found.uv[seen], truth[seen], atol=tolerance)
    assert np.isnan(found.uv[~seen]).all()


def symmetric_structure() -> Structure:
    """The thesis structure made exactly four-fold symmetric about its axis."""
    centre = np.array([17.5, 17.5])
    top = [(17.5, 0.0), (35.0, 17.5), (0.0, 17.5), (17.5, 35.0)]
    middle = [(35.0, 0.0), (0.0, 0.0), (35.0, 35.0), (0.0, 35.0)]
    bottom = [(17.5, 3.5), (31.5, 17.5), (3.5, 17.5), (17.5, 31.5)]
    assert np.allclose(np.mean(top, axis=0), centre)
    points = [(x, y, z) for layer, z in ((top, 17.0), (middle, 0.0), (bottom, -46.5))
              for x, y in layer]
    return Structure(names=THESIS_STRUCTURE.names, points=np.array(points))
