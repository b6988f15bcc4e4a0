"""The standard demo trial: an ankle in a running stance filmed by two unsynchronized cameras.

Geometry (structure frame, cm; the thesis structure spans x ≈ 0–35,
y ≈ 0–35, z ≈ −47–17, z up): the subject runs toward +x, so for the left
limb +y is lateral. Both bodies' frames are anatomical (x anterior, y lateral,
z along AB — normal to the sole — for the foot, along DE — the tibial axis,
proximal — for the shank) with their origin at the ankle joint centre.

Targets (thesis section V, Figure 8; ~7 cm apart within a body):

====  =====  ==========================  =====================================
name  body   local position (cm)         where
====  =====  ==========================  =====================================
A     foot   (−6.5, 0, −6.5)             low on the heel, posterior midline
B     foot   (−6.5, 0, 0.5)              above A: AB normal to the sole
C     foot   (0.5, w_f / 2, −5.5)        lateral side of the shoe
D     shank  (−3.5, 0, 9)                posterior midline of the shank
E     shank  (−3.5, 0, 16)               above D: DE along the tibial axis
F     shank  (0, w_s / 2, 12.5)          lateral side of the shank
====  =====  ==========================  =====================================

with the thesis subject's widths ``w_f = 7.33`` (shoe) and ``w_s = 5.62``
(calf), so C and F lie ``w / 2`` lateral of the anterior-posterior lines
through A and D (the ``d`` of the JCA, :class:`solver.jca.JCAParams`).

Motion (period 0.7 s, one stance-like cycle): the ankle centre sweeps about
10 cm along x, 4 cm along z and 2 cm along y inside the control volume; the
shank tilts ±12° about its lateral axis and yaws ±10°; relative to the shank
the foot moves through dorsi/plantar flexion ±15°, inversion/eversion ±8° and
medial/lateral rotation ±6°, composed as ``R_foot = R_shank Ry(−α) Rx(−β)
Rz(γ)`` (the JCA Euler sequence of :mod:`solver.jca`).

Views: "full" — camera 1 looks from the front-lateral side almost along AC,
so A and C pass within 10 px of each other in its image (from ≈ 30 px apart)
while the foot rotates (a tracking test); camera 2 looks from the lateral
side, 75° away. "small" — the images are cramped (≈ 3 px/cm), so the views
are chosen to keep every pair of targets ≥ 7.5 px apart: D and F stay
within 7.6–10.3 px of each other in camera 1 throughout.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial.transform import Rotation

from solver.jca import JCAParams
from solver.structure import THESIS_STRUCTURE
from tracker.errors import InputError
from tracker.render.cameras import PinholeCamera, look_at
from tracker.render.motion import RigidBody, Target, Trajectory
from tracker.render.scene import CameraSetup, Occlusion, Scene

__all__ = ["standard_trial", "FOOT_WIDTH_CM", "SHANK_WIDTH_CM", "STANDARD_PERIOD_S"]

log = logging.getLogger(__name__)

FOOT_WIDTH_CM = 7.33
"""Medial-lateral shoe width at C (thesis Table 10), cm."""
SHANK_WIDTH_CM = 5.62
"""Medial-lateral calf width at F (thesis Table 10), cm."""
STANDARD_PERIOD_S = 0.7
"""Period of the standard motion, s."""

_CENTRE = np.array([17.5, 17.5, -15.0])  # middle of the control volume, cm
_KEYFRAME_STEP_S = 0.01

_SIZES = {
    # width, height, principal distance px, target/bead diameter cm, motion s, panel enlargement
    "small": dict(width=320, height=256, f=840.0, target_cm=1.6, bead_cm=1.9, motion_s=0.4, panel=1.44),
    "full": dict(width=1280, height=1024, f=2300.0, target_cm=0.6, bead_cm=0.95, motion_s=2.0, panel=1.0),
}
# "full" on a 960 × 720 px sensor: the same views, principal distance and spots; the panel scaled to the image.
_SIZES["960x720"] = dict(_SIZES["full"], width=960, height=720)

# Per camera: azimuth of the camera seen from the volume centre (deg, from +x
# toward +y), elevation (deg), distance (cm), roll (deg), principal-point
# offset from the image centre (fraction of the width), aspect ratio.
_CAMERAS = {
    "full": (
        dict(azimuth=33.0, elevation=11.0, distance=270.0, roll=3.0, pp=(0.006, -0.004), aspect=1.0),
        dict(azimuth=108.0, elevation=7.0, distance=285.0, roll=-2.0, pp=(-0.004, 0.005), aspect=0.998),
    ),
    # Small images are cramped (≈ 3 px/cm): views chosen so that no two
    # targets come closer than ≈ 7.5 px while their spots are ≈ 5 px wide.
    "small": (
        dict(azimuth=65.0, elevation=15.0, distance=270.0, roll=3.0, pp=(0.006, -0.004), aspect=1.0),
        dict(azimuth=-15.0, elevation=8.0, distance=285.0, roll=-2.0, pp=(-0.004, 0.005), aspect=0.998),
    ),
}
_CAMERAS["960x720"] = _CAMERAS["full"]
# Panel corners TL, TR, BR, BL for a 1280 x 1024 image (scaled for other sizes).
_PANELS = (
    np.array([[70.0, 330.0], [218.0, 346.0], [212.0, 690.0], [64.0, 676.0]]),
    np.array([[1070.0, 350.0], [1208.0, 334.0], [1216.0, 680.0], [1078.0, 690.0]]),
)
_DISTRACTORS = (  # u, v as a fraction of the image; diameter as a multiple of a target's; peak
    np.array([[0.80, 0.12, 1.4, 140.0], [0.30, 0.90, 1.0, 120.0]]),
    np.array([[0.22, 0.10, 1.2, 130.0]]),
)


def _axis_angle(axis: int, angle_rad: np.ndarray) -> Rotation:
    vectors = np.zeros((len(angle_rad), 3))
    vectors[:, axis] = angle_rad
    return Rotation.from_rotvec(vectors)


def _standard_motion(t0: float, duration: float, period_s: float = STANDARD_PERIOD_S, scale: float = 1.0) -> tuple[RigidBody, RigidBody]:
    """Keyframed shank and foot trajectories over ``[t0 - 0.05, t0 + duration + 0.05]`` s.

    ``period_s`` is the cycle's period; ``scale`` multiplies every amplitude
    (translations and angles; 1 gives exactly the standard motion).
    """
    times = np.arange(t0 - 0.05, t0 + duration + 0.05 + 1e-9, _KEYFRAME_STEP_S)
    phase = 2.0 * np.pi * (times - t0) / period_s
    ankle = np.column_stack([
        17.0 + 5.0 * scale * np.sin(phase),
        15.5 + 1.0 * scale * np.sin(phase + 1.0),
        -31.0 + 2.0 * scale * np.cos(phase),
    ])
    deg = np.deg2rad
    shank_rot = _axis_angle(2, deg(10.0 * scale) * np.sin(phase + 0.4)) * _axis_angle(1, deg(12.0 * scale) * np.sin(phase + 2.0))
    alpha = deg(15.0 * scale) * np.sin(phase + 0.5)
    beta = deg(8.0 * scale) * np.sin(2.0 * phase)
    gamma = deg(6.0 * scale) * np.sin(phase + 2.0)
    foot_rot = shank_rot * _axis_angle(1, -alpha) * _axis_angle(0, -beta) * _axis_angle(2, gamma)
    shank = RigidBody("shank", Trajectory(times, ankle, shank_rot.as_rotvec()))
    foot = RigidBody("foot", Trajectory(times, ankle, foot_rot.as_rotvec()))
    return foot, shank


def _targets(diameter_cm: float) -> tuple:
    half_f, half_s = FOOT_WIDTH_CM / 2.0, SHANK_WIDTH_CM / 2.0
    return (
        Target("A", "foot", (-6.5, 0.0, -6.5), diameter_cm),
        Target("B", "foot", (-6.5, 0.0, 0.5), diameter_cm),
        Target("C", "foot", (0.5, half_f, -5.5), diameter_cm),
        Target("D", "shank", (-3.5, 0.0, 9.0), diameter_cm),
        Target("E", "shank", (-3.5, 0.0, 16.0), diameter_cm),
        Target("F", "shank", (0.0, half_s, 12.5), diameter_cm),
    )


def _camera_model(spec: dict, size: dict, distortion) -> PinholeCamera:
    az, el = np.deg2rad(spec["azimuth"]), np.deg2rad(spec["elevation"])
    direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    centre = _CENTRE + spec["distance"] * direction
    width, height = size["width"], size["height"]
    pp = np.array([(width - 1) / 2.0 + spec["pp"][0] * width, (height - 1) / 2.0 + spec["pp"][1] * width])
    k1, k2 = (0.0, 0.0) if distortion is None else (float(distortion[0]), float(distortion[1]))
    return PinholeCamera(
        principal_distance_px=size["f"],
        principal_point=pp,
        rotation=look_at(centre, _CENTRE, roll_deg=spec["roll"]),
        centre=centre,
        aspect=spec["aspect"],
        k1=k1,
        k2=k2,
    )


def _checked_options(caller: str, size: str, rates_hz, duration) -> tuple[dict, tuple, float]:
    """The size's parameters, the frame rates and the motion length, checked (one-line errors naming ``caller``)."""
    if size not in _SIZES:
        raise InputError(f"{caller}: size must be one of {', '.join(map(repr, _SIZES))}, got {size!r}")
    rates = tuple(float(r) for r in rates_hz)
    if not 1 <= len(rates) <= 2:
        raise InputError(f"{caller}: give 1 or 2 frame rates, got {len(rates)}")
    duration = float(duration)
    if duration <= 0:
        raise InputError(f"{caller}: motion_seconds must be > 0")
    return _SIZES[size], rates, duration


def _checked_readouts(caller: str, readout_frames, count: int) -> tuple:
    """Per camera, its readout in frame intervals (one value for all), each in [0, 1)."""
    values = np.atleast_1d(np.asarray(readout_frames, dtype=float))
    if values.size == 1:
        values = np.repeat(values, count)
    if values.size != count or not np.all((values >= 0.0) & (values < 1.0)):
        raise InputError(f"{caller}: readout_frames must be one value or one per camera ({count}), each in [0, 1) "
                         f"frame intervals, got {readout_frames!r}")
    return tuple(float(v) for v in values)


def standard_trial(
    size: str = "small",
    *,
    seed: int = 0,
    motion_seconds: float | None = None,
    rates_hz=(100.0, 120.0),
    distortion=None,
    codec: str = "FFV1",
    noise_sigma: float = 2.0,
    calibration_videos: bool = False,
    frame_faults: bool = False,
    readout_frames=0.0,
) -> Scene:
    """The demo trial: six targets on foot and shank, two unsynchronized cameras.

    Parameters
    ----------
    size : {"small", "full", "960x720"}
        "small" (CI): 320 × 256 px, 0.4 s of motion, targets and beads
        enlarged to 1.9 cm (≈ 5 px). "full": 1280 × 1024 px, 2 s of motion
        (crossing the clock's 10 s wrap), 0.6 cm targets (≈ 5 px) and
        0.95 cm beads (≈ 8 px). "960x720": "full" on a
        960 × 720 px sensor (the same views and spots).
    seed : int, optional
        Seed of every random draw.
    motion_seconds : float, optional
        Length of the motion, s (default by size).
    rates_hz : tuple of float, optional
        Frame rate per camera, frames/s (default 100 and 120). Its length
        sets the number of cameras (at most 2).
    distortion : tuple (k1, k2) or None, optional
        Radial distortion of both cameras.
    codec : str, optional
        Video codec (default lossless "FFV1").
    noise_sigma : float, optional
        Image noise, grey levels (default 2).
    calibration_videos : bool, optional
        Render the calibration sequences as separate ``camN_cal`` videos.
    frame_faults : bool, optional
        Drop one motion frame of camera 1 and duplicate one of camera 2.
    readout_frames : float or tuple of float, optional
        Rolling-shutter readout of each camera (one value: all of them), in
        frame intervals, in [0, 1): camera ``i`` gets ``readout_s =
        readout_frames[i] / rate_hz[i]`` (:class:`CameraSetup`). 0, the
        default, is a global shutter.

    Returns
    -------
    Scene

    Notes
    -----
    Timing: 8 calibration frames per camera around clock 3.2 s ("small") or
    6.2 s ("full"); the cameras stop; the motion is filmed from clock 4.05 s
    ("small") or 8.9 s ("full"), each camera starting at its own instant.
    Shutter: 1/4 of the frame interval. Camera 2 cannot see target E for
    0.05 s in the middle of the motion. Distractor spots: two in camera 1,
    one in camera 2.
    """
    default_s = _SIZES.get(size, {}).get("motion_s", 1.0) if motion_seconds is None else motion_seconds
    spec, rates, duration = _checked_options("standard_trial", size, rates_hz, default_s)
    cal_start, motion_t0 = (3.2, 4.05) if size == "small" else (6.2, 8.9)
    foot, shank = _standard_motion(motion_t0, duration)
    targets = _targets(spec["target_cm"])
    target_px = spec["f"] * spec["target_cm"] / 275.0
    scale = spec["width"] / 1280.0
    starts = ((0.0123, -0.0071), (0.0457, 0.0093))  # per camera offsets of calibration and motion starts, s
    readouts = _checked_readouts("standard_trial", readout_frames, len(rates))
    cameras = []
    for index, rate in enumerate(rates):
        # The panel keeps its place in the image; small images get a relatively larger board.
        corners = _PANELS[index] * scale
        corners = corners.mean(axis=0) + (corners - corners.mean(axis=0)) * spec["panel"]
        distractors = _DISTRACTORS[index].copy()
        distractors[:, 0] *= spec["width"]
        distractors[:, 1] *= spec["height"]
        distractors[:, 2] *= target_px
        motion_start = motion_t0 + starts[index][1]
        frames = int(np.floor(duration * rate)) + 1
        mid = motion_t0 + duration / 2.0
        cameras.append(CameraSetup(
            name=f"cam{index + 1}",
            model=_camera_model(_CAMERAS[size][index], spec, distortion),
            width=spec["width"],
            height=spec["height"],
            rate_hz=rate,
            calibration_start_s=cal_start + starts[index][0],
            motion_start_s=motion_start,
            motion_frames=frames,
            panel_corners=corners,
            noise_sigma=noise_sigma,
            texture_scale_px=6.0 * max(scale, 0.5),
            distractors=distractors,
            occlusions=(Occlusion("E", mid - 0.025, mid + 0.025),) if index == 1 else (),
            dropped_frames=(8 + frames // 3,) if frame_faults and index == 0 else (),
            duplicated_frames=(8 + frames // 2,) if frame_faults and index == 1 else (),
            readout_s=readouts[index] / rate,
        ))
    return Scene(
        cameras=tuple(cameras),
        bodies=(foot, shank),
        targets=targets,
        structure=THESIS_STRUCTURE,
        bead_diameter_cm=spec["bead_cm"],
        jca=JCAParams(foot_width=FOOT_WIDTH_CM, shank_width=SHANK_WIDTH_CM, foot_offset=FOOT_WIDTH_CM / 2.0, shank_offset=SHANK_WIDTH_CM / 2.0, side="left"),
        seed=seed,
        codec=codec,
        calibration_videos=calibration_videos,
    )
