"""The realistic preset: the standard trial's subject, structure and panel, filmed in a lab room.

``realistic_trial(seed, size)`` builds a :class:`RealisticScene` — the same
truth objects as :func:`~tracker.render.standard.standard_trial` (cameras,
bodies, the six targets A–F, the thesis structure, the timing-light panels)
plus everything that makes footage look like a lab's: a room of real
photographs (:mod:`tracker.render.room`), clutter spots, the structure's
rods and legs (:mod:`tracker.render.rig`), a bare shank and a dark shoe
under the pom-poms and a second leg passing in front of one camera
(:mod:`tracker.render.subject`), lens, light and sensor
(:mod:`tracker.render.lab`), MJPEG at quality 65 or H.264
(:mod:`tracker.render.encode`). ``render_realistic_trial(scene, folder)``
writes the videos and the same ``truth.npz`` / ``truth.json`` as the
standard trial, so :func:`~tracker.render.truth.load_truth` and the
benchmarks score it unchanged.

Everything drawn comes from the seed: views, motion speed, room materials,
posters, clutter, light direction, flicker phase, the occluding leg's path,
where the structure is parked.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from tracker.render.lab import Optics, clutter_rows, render_lab_camera
from tracker.render.encode import LabVideoWriter
from tracker.render.motion import RigidBody, Trajectory, target_positions
from tracker.render.rig import structure_segments
from tracker.render.room import Poster, Room
from tracker.render.scene import CameraSetup, Scene
from tracker.render.standard import _PANELS, _camera_model, _checked_options, _standard_motion, _targets, FOOT_WIDTH_CM, SHANK_WIDTH_CM
from tracker.render.subject import PomPom, occluder_solids, subject_solids
from tracker.render.trial import render_trial

from solver.jca import JCAParams
from solver.structure import THESIS_STRUCTURE

__all__ = ["RealisticScene", "realistic_trial", "render_realistic_trial", "OCCLUDER_BODY"]

log = logging.getLogger(__name__)

OCCLUDER_BODY = "other_leg"
FLOOR_Z = -62.0
_ROOM = (-300.0, 330.0, -220.0, 340.0, FLOOR_Z, 230.0)
_CENTRE = np.array([17.5, 17.5, -15.0])
_MOTION_S = {"small": 1.2, "full": 2.0}
_POSTERS = ("astronaut", "coffee", "rocket", "chelsea", "hubble_deep_field", "coins", "clock", "camera", "text", "page", "immunohistochemistry")
_OCCLUDER_GAP_CM = 18.0
_OCCLUDER_HEIGHT_CM = 12.0  # the target's line of sight crosses the other shank this far above its ankle
_OCCLUDER_HALF_WIDTH_CM = 3.0  # semi-axis of that shank across the line of sight


@dataclass(frozen=True, eq=False)
class RealisticScene:
    """A standard :class:`~tracker.render.scene.Scene` and how its lab looks.

    Attributes
    ----------
    scene : Scene
        Cameras, bodies, targets, structure (the truth objects).
    room : Room
    optics : tuple of Optics
        Per camera.
    solids : tuple of Solid
        Limbs and shoes (subject and the other leg).
    extra_bodies : tuple of RigidBody
        Bodies without targets (the other leg).
    pompoms : tuple of PomPom
        Per target.
    light : dict
        ``direction`` (3,) unit vector toward the key light, ``key`` and
        ``ambient`` grey levels on white.
    clutter : ndarray of shape (K, 5)
        Static bright spots in the room: x, y, z cm, diameter cm, peak grey levels.
    leds : ndarray of shape (L, 5)
        Indicator LEDs, blinking (on half of every ``blink_period_s``).
    parked : tuple (rotation (3, 3), translation (3,)) or None
        Where the structure stands during the motion (None: out of view).
    quality : int or None
        JPEG quality (MJPG) or CRF (H264).
    """

    scene: Scene
    room: Room
    optics: tuple
    solids: tuple
    extra_bodies: tuple
    pompoms: tuple
    light: dict
    clutter: np.ndarray
    leds: np.ndarray
    parked: tuple | None
    quality: int | None = None
    bead_level: float = 235.0
    blink_period_s: float = 1.0
    blink_phase: float = 0.0
    floor_z: float = FLOOR_Z
    occluded: dict = field(default_factory=dict)

    def structure_segments(self, pose) -> list:
        """Rods, frame and legs of the structure at its place (``pose`` None) or moved by ``(R, p)``."""
        points = self.scene.structure.points
        segments = structure_segments(points, self.floor_z)
        if pose is None:
            return segments
        rotation, translation = pose
        return [(rotation @ a + translation, rotation @ b + translation, d, r) for a, b, d, r in segments]

    def parked_points(self) -> np.ndarray:
        """Bead centres of the parked structure, (M, 3) cm."""
        rotation, translation = self.parked
        return self.scene.structure.points @ rotation.T + translation


def _views(rng: np.random.Generator, count: int) -> list[dict]:
    """Camera placements behind and to the lateral side of the subject, 40–55° apart."""
    first = 112.0 + rng.uniform(-6.0, 6.0)
    second = first + rng.uniform(40.0, 55.0)
    out = []
    for azimuth in (first, second)[:count]:
        out.append(dict(azimuth=azimuth, elevation=rng.uniform(8.0, 14.0), distance=rng.uniform(265.0, 290.0),
                        roll=rng.uniform(-3.0, 3.0), pp=tuple(rng.uniform(-0.006, 0.006, 2)), aspect=1.0 - rng.uniform(0, 0.003)))
    return out


def _room(rng: np.random.Generator, models: list) -> tuple[Room, np.ndarray]:
    """Materials, posters and their drawing pins on the walls the cameras face; lamps under the ceiling."""
    # Brick, or painted plaster (gravel seen large and faint), on the two walls the cameras face.
    plaster = ("gravel", 320.0, 0.58, 0.12)
    brick = ("brick", 110.0, 0.45, 0.65)
    first = rng.random() < 0.5
    materials = {
        "wall_y0": brick if first else plaster,
        "wall_x1": plaster if first else brick,
        "wall_x0": plaster,
        "wall_y1": plaster,
        "floor": (("gravel", "grass")[rng.integers(2)], 110.0, 0.32, 0.35),
        "ceiling": ("gravel", 400.0, 0.7, 0.05),
    }
    posters, pins = [], []
    images = rng.permutation(len(_POSTERS))
    for k, model in enumerate(models):
        axis = model.rotation[2]
        for j in range(3):
            along = rng.uniform(-140.0, 140.0)
            height = rng.uniform(-20.0, 70.0)
            name = _POSTERS[images[(3 * k + j) % len(_POSTERS)]]
            # Hang it on whichever wall the optical axis meets first.
            t_y = (_ROOM[2] - model.centre[1]) / axis[1] if axis[1] < 0 else np.inf
            t_x = (_ROOM[1] - model.centre[0]) / axis[0] if axis[0] > 0 else np.inf
            hit = model.centre + min(t_x, t_y) * axis
            plane = "wall_x1" if t_x < t_y else "wall_y0"
            s = (hit[1] if plane == "wall_x1" else hit[0]) + along
            poster = Poster(plane, (float(s), float(height)), float(rng.uniform(45.0, 85.0)), name, float(rng.uniform(0.8, 1.0)))
            posters.append(poster)
            w, h = poster.size_cm()
            for ds, dz in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                ps, pz = s + ds * (w / 2 - 2.0), height + dz * (h / 2 - 2.0)
                point = (_ROOM[1] - 0.4, ps, pz) if plane == "wall_x1" else (ps, _ROOM[2] + 0.4, pz)
                pins.append((*point, rng.uniform(0.9, 1.4), rng.uniform(25.0, 120.0)))
    lamps = np.array([[0.0, 60.0, 215.0, 1300.0], [180.0, -60.0, 215.0, 1300.0], [-120.0, 200.0, 215.0, 900.0]])
    return Room(_ROOM, materials, tuple(posters), lamps, ambient=45.0), np.array(pins, dtype=float)


def _wall_spots(rng: np.random.Generator, count: int, peak: tuple) -> np.ndarray:
    """Screws, sockets, glints: small spots on the two far walls, x y z cm, diameter cm, peak."""
    rows = []
    for _ in range(count):
        z = rng.uniform(FLOOR_Z + 5.0, 90.0)
        if rng.random() < 0.5:
            rows.append((_ROOM[1] - 0.4, rng.uniform(-150.0, 200.0), z))
        else:
            rows.append((rng.uniform(-100.0, 300.0), _ROOM[2] + 0.4, z))
    d = rng.uniform(0.8, 2.2, count)
    p = rng.uniform(*peak, count)
    return np.column_stack([np.array(rows).reshape(-1, 3), d, p])


def _occluder(rng, scene_bodies, targets, model, t0: float, duration: float, hidden_s: float):
    """The other leg: crosses one target's line of sight to one camera for about ``hidden_s``.

    Its ankle follows the target's motion scaled to its distance from the
    camera (so the target's line of sight crosses it at a fixed height) and
    slides across that line at ``width / hidden_s``.
    """
    target = int(rng.integers(len(targets)))
    t_occ = t0 + duration * rng.uniform(0.35, 0.65)
    times = np.arange(t0 - 0.05, t0 + duration + 0.05 + 1e-9, 0.01)
    path = target_positions(scene_bodies, targets, times)[:, target]
    at = target_positions(scene_bodies, targets, [t_occ])[0, target]
    toward = model.centre - at
    distance = float(np.linalg.norm(toward))
    toward /= distance
    k = (distance - _OCCLUDER_GAP_CM) / distance
    across = np.cross(toward, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    radius = targets[target].diameter_cm / 2.0
    speed = (2.0 * _OCCLUDER_HALF_WIDTH_CM + 2.0 * radius * k) / hidden_s
    anchor = at + _OCCLUDER_GAP_CM * toward - np.array([0.0, 0.0, _OCCLUDER_HEIGHT_CM])
    ankle = anchor + k * (path - at) + speed * (times - t_occ)[:, None] * across
    facing = np.array([toward[0], toward[1], 0.0]) / np.linalg.norm(toward[:2])
    rotation = np.column_stack([facing, np.cross([0.0, 0.0, 1.0], facing), [0.0, 0.0, 1.0]])
    rotvec = np.tile(Rotation.from_matrix(rotation).as_rotvec(), (len(times), 1))
    return RigidBody(OCCLUDER_BODY, Trajectory(times, ankle, rotvec)), targets[target].name, t_occ


def _camera_setups(rng, spec: dict, rates: tuple, models: list, views: list, timing: tuple, spots: np.ndarray) -> tuple[list, list]:
    """Per camera: its :class:`CameraSetup` (timing as the standard trial's, half-open shutter) and its :class:`Optics`."""
    cal_start, motion_t0, duration = timing
    scale = spec["width"] / 1280.0
    starts = ((0.0123, -0.0071), (0.0457, 0.0093))  # per camera offsets of calibration and motion starts, s
    cameras, optics = [], []
    for index, rate in enumerate(rates):
        corners = _PANELS[index] * scale
        corners = corners.mean(axis=0) + (corners - corners.mean(axis=0)) * spec["panel"]
        cameras.append(CameraSetup(
            name=f"cam{index + 1}", model=models[index], width=spec["width"], height=spec["height"], rate_hz=rate,
            calibration_start_s=cal_start + starts[index][0], motion_start_s=motion_t0 + starts[index][1],
            motion_frames=int(np.floor(duration * rate)) + 1, panel_corners=corners, shutter_fraction=0.5,
            noise_sigma=0.0,
            distractors=clutter_rows(models[index], spots, spec["width"], spec["height"]),
        ))
        optics.append(Optics(mains_hz=50.0 + rng.uniform(-0.03, 0.03), flicker_depth=rng.uniform(0.12, 0.25),
                             flicker_phase=rng.uniform(0, 2 * np.pi), focus_cm=views[index]["distance"],
                             aperture_cm=rng.uniform(0.35, 0.6), vignetting=rng.uniform(0.25, 0.4)))
    return cameras, optics


def realistic_trial(
    seed: int = 0,
    size: str = "small",
    *,
    motion_seconds: float | None = None,
    rates_hz=(100.0, 119.88),
    codec: str = "MJPG",
    quality: int | None = None,
    occlusion_s: float = 0.3,
    calibration_videos: bool = False,
) -> RealisticScene:
    """A two-camera trial in a lab room, everything drawn from ``seed``.

    Parameters
    ----------
    seed : int, optional
    size : {"small", "full"}, optional
        Image size, principal distance, target and bead sizes as
        :func:`~tracker.render.standard.standard_trial` (320 × 256 or 1280 × 1024).
    motion_seconds : float, optional
        Length of the motion, s (default 1.2 small, 2 full).
    rates_hz : tuple of float, optional
        Frame rate per camera (default 100 and 119.88 frames/s; 1 or 2 cameras).
    codec : str, optional
        "MJPG" (default, at JPEG quality ``quality``, 65), "H264" (CRF
        ``quality``, 26) or a lossless codec (FFV1).
    quality : int, optional
    occlusion_s : float, optional
        How long the other leg hides its target from its camera, about, s.
    calibration_videos : bool, optional

    Returns
    -------
    RealisticScene

    Notes
    -----
    The motion is the standard one, 1.3 × larger and at a period of 0.42–0.55 s
    (faster), with the shutter open half of every frame interval (longer
    blur). Timing: calibration and motion start as in the standard trial.
    """
    default_s = _MOTION_S.get(size, 1.0) if motion_seconds is None else motion_seconds
    spec, rates, duration = _checked_options("realistic_trial", size, rates_hz, default_s)
    rng = np.random.default_rng([seed, 8])
    cal_start, motion_t0 = (3.2, 4.05) if size == "small" else (6.2, 8.9)
    foot, shank = _standard_motion(motion_t0, duration, period_s=float(rng.uniform(0.42, 0.55)), scale=1.3)
    targets = _targets(spec["target_cm"])
    views = _views(rng, len(rates))
    models = [_camera_model(view, spec, None) for view in views]
    room, pins = _room(rng, models)
    clutter = np.concatenate([pins, _wall_spots(rng, 10, (15.0, 70.0)), _wall_spots(rng, 6, (80.0, 200.0))])
    leds = _wall_spots(rng, 2, (150.0, 250.0))
    occ_camera = int(rng.integers(len(rates)))
    other_leg, hidden_target, t_occ = _occluder(rng, (foot, shank), targets, models[occ_camera], motion_t0, duration, occlusion_s)
    cameras, optics = _camera_setups(rng, spec, rates, models, views, (cal_start, motion_t0, duration), np.concatenate([clutter, leds]))
    azimuth = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.cos(azimuth) * 0.6, np.sin(azimuth) * 0.6, 0.8])
    scene = Scene(
        cameras=tuple(cameras), bodies=(foot, shank), targets=targets, structure=THESIS_STRUCTURE,
        bead_diameter_cm=spec["bead_cm"],
        jca=JCAParams(foot_width=FOOT_WIDTH_CM, shank_width=SHANK_WIDTH_CM, foot_offset=FOOT_WIDTH_CM / 2.0, shank_offset=SHANK_WIDTH_CM / 2.0, side="left"),
        seed=seed, codec=codec, calibration_videos=calibration_videos,
    )
    parked = None
    if rng.random() < 0.6:  # parked in view, behind the subject
        rotation = Rotation.from_euler("z", rng.uniform(0, 360), degrees=True).as_matrix()
        parked = (rotation, _CENTRE * [1, 1, 0] + np.array([rng.uniform(110, 160), rng.uniform(-120, -80), 0.0]) - rotation @ [17.5, 17.5, 0.0])
    return RealisticScene(
        scene=scene, room=room, optics=tuple(optics),
        solids=subject_solids(targets) + occluder_solids(OCCLUDER_BODY), extra_bodies=(other_leg,),
        pompoms=tuple(PomPom.random(rng) for _ in targets),
        light={"direction": (direction / np.linalg.norm(direction)).astype(np.float32), "key": 200.0, "ambient": 115.0},
        clutter=clutter, leds=leds, parked=parked, quality=quality,
        blink_phase=float(rng.uniform(0, 1)), occluded={"camera": cameras[occ_camera].name, "target": hidden_target, "time_s": t_occ},
    )


def render_realistic_trial(lab: RealisticScene, out_dir, *, show_progress: bool = False, workers: int | None = None, calibration_videos: bool | None = None):
    """Render a :class:`RealisticScene` into ``out_dir``: videos, ``truth.npz``, ``truth.json``.

    Returns
    -------
    TrialTruth
        As :func:`~tracker.render.trial.render_trial`; each camera's
        ``distractors`` are the clutter spots in its view at rest (u, v px,
        diameter px, peak).
    """
    scene = lab.scene
    writer = functools.partial(LabVideoWriter, quality=lab.quality)
    return render_trial(scene, out_dir, calibration_videos=calibration_videos, show_progress=show_progress, workers=workers,
                        renderer=lambda _scene, index: render_lab_camera(lab, index), writer=writer)
