"""The standard trial filmed by 2 to 6 unsynchronized cameras placed around the subject.

:func:`multi_camera_trial` with ``cameras=2`` is exactly
:func:`tracker.render.standard_trial` (the same scene, so the same videos
and truth). Each further camera keeps the standard trial's image size,
principal distance, noise and motion, and has its own:

====  =========  =========  ==========  ===========  ==========  =================
name  azimuth °  elevation  rate fps    calibration  motion      timing-light board
                 °                      start + s    start + s
====  =========  =========  ==========  ===========  ==========  =================
cam3  135        15         110         0.0031       0.0043      left
cam4  −60        12         105         0.0188       −0.0036     right
cam5  100        22         125         −0.0047      0.0121      left
cam6  −100       10         115         0.0094       0.0212      right
====  =========  =========  ==========  ===========  ==========  =================

(azimuth from +x toward +y seen from the control volume's centre, as the
standard cameras'; offsets added to the standard calibration and motion
starts, s.) The views are chosen, like the standard ones, so that no two
targets come closer than ≈ 10 px in the small images (≈ 29 px in the full
ones) through the motion. Every added camera films at least as fast as
camera 1 (100 frames/s), so the 3D time base — the slowest camera's
interval — stays camera 1's whatever the count. ``distortion`` gives every camera, the standard
two included, the same radial lens terms (k1, k2).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tracker.errors import InputError
from tracker.render.scene import Scene
from tracker.render.standard import _PANELS, _SIZES, _camera_model, standard_trial

__all__ = ["MIN_CAMERAS", "MAX_CAMERAS", "multi_camera_trial", "check_camera_count"]

MIN_CAMERAS = 2
"""Fewest cameras of a trial: 3D needs two rays."""
MAX_CAMERAS = 6
"""Most cameras the renderer places around the subject."""

# Cameras 3..6: view (as the standard cameras' specs), rate (frames/s),
# offsets of the calibration and motion starts (s), board on the left (0) or right (1).
_EXTRA = (
    (dict(azimuth=135.0, elevation=15.0, distance=280.0, roll=1.5, pp=(0.003, 0.002), aspect=1.0), 110.0, 0.0031, 0.0043, 0),
    (dict(azimuth=-60.0, elevation=12.0, distance=275.0, roll=-1.0, pp=(-0.002, -0.003), aspect=1.0), 105.0, 0.0188, -0.0036, 1),
    (dict(azimuth=100.0, elevation=22.0, distance=290.0, roll=2.5, pp=(0.004, -0.001), aspect=0.999), 125.0, -0.0047, 0.0121, 0),
    (dict(azimuth=-100.0, elevation=10.0, distance=280.0, roll=-2.0, pp=(-0.001, 0.004), aspect=1.0), 115.0, 0.0094, 0.0212, 1),
)


def check_camera_count(cameras, caller: str = "demo", name: str = "--cameras") -> int:
    """``cameras`` as an int in ``[MIN_CAMERAS, MAX_CAMERAS]``.

    Raises
    ------
    InputError
        One line naming ``caller``, the option ``name`` and the range, for any other value.
    """
    if isinstance(cameras, bool) or not isinstance(cameras, (int, np.integer)) or not MIN_CAMERAS <= cameras <= MAX_CAMERAS:
        raise InputError(f"{caller}: {name} must be a whole number from {MIN_CAMERAS} to {MAX_CAMERAS} "
                         f"(3D needs two cameras; the renderer places at most {MAX_CAMERAS}), got {cameras!r}")
    return int(cameras)


def multi_camera_trial(cameras: int = 2, size: str = "small", *, distortion=None, **standard) -> Scene:
    """The standard trial filmed by ``cameras`` cameras.

    Parameters
    ----------
    cameras : int, optional
        2 to 6 (default 2: exactly :func:`~tracker.render.standard_trial`).
    size : {"small", "full"}, optional
    distortion : tuple (k1, k2) or None, optional
        Radial distortion of every camera.
    **standard
        Every other keyword of :func:`~tracker.render.standard_trial`
        (``seed``, ``motion_seconds``, ``codec``, ``noise_sigma``,
        ``calibration_videos``, ``frame_faults``, ``readout_frames``);
        ``rates_hz`` applies to cameras 1 and 2 only, and a per-camera
        ``readout_frames`` has their two values (the cameras added take
        camera 1's).

    Returns
    -------
    Scene
        Cameras ``cam1`` … ``camN``; the truth of every camera comes with the render.

    Raises
    ------
    InputError
        For a camera count outside 2–6 or a bad standard option.
    """
    count = check_camera_count(cameras, "multi_camera_trial", "cameras")
    scene = standard_trial(size, distortion=distortion, **standard)
    if len(scene.cameras) != MIN_CAMERAS:
        raise InputError(f"multi_camera_trial: rates_hz must give cameras 1 and 2 their rates, got {len(scene.cameras)}")
    if count == MIN_CAMERAS:
        return scene
    spec = _SIZES[size]
    template = scene.cameras[0]
    scale = spec["width"] / 1280.0
    extra = []
    for index, (view, rate, cal_offset, motion_offset, side) in enumerate(_EXTRA[:count - 2], start=3):
        corners = _PANELS[side] * scale
        corners = corners.mean(axis=0) + (corners - corners.mean(axis=0)) * spec["panel"]
        # The standard cameras' starts are the trial's: the extra camera films the same span.
        duration = (template.motion_frames - 1) / template.rate_hz
        extra.append(dataclasses.replace(
            template,
            readout_s=template.readout_s * template.rate_hz / rate,  # the same fraction of its frame interval
            name=f"cam{index}",
            model=_camera_model(view, spec, distortion),
            rate_hz=rate,
            calibration_start_s=template.calibration_start_s + cal_offset,
            motion_start_s=template.motion_start_s + motion_offset,
            motion_frames=int(np.floor(duration * rate)) + 1,
            panel_corners=corners,
            distractors=np.empty((0, 4)),
            occlusions=(),
            dropped_frames=(),
            duplicated_frames=(),
        ))
    return dataclasses.replace(scene, cameras=scene.cameras + tuple(extra))

