"""A third camera with an action camera's lens, added to the standard trial.

:func:`with_action_camera` adds ``cam3`` to a scene of
:func:`~tracker.render.standard.standard_trial`: a wide lens (principal
distance half the image width, so a 90° horizontal field — 640 px at
1280 × 1024, 160 px at 320 × 256 — with radial ``k1``, ``k2``) placed close
to the control volume so that the structure fills about as much of its image
as of the other cameras', looking from behind and above (azimuth 160°,
elevation 25°), at 110 frames/s with its own start. Its truth is the render's
(``PinholeCamera.k1``, ``k2``); :func:`tracker.render.board.board_lens_of`
gives its lens in OpenCV's terms.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tracker.render.cameras import PinholeCamera, look_at
from tracker.render.scene import Scene

__all__ = ["with_action_camera"]


def with_action_camera(scene: Scene, k1: float = -0.25, k2: float = 0.08, *, distance_cm: float = 85.0,
                       azimuth_deg: float = 160.0, elevation_deg: float = 25.0) -> Scene:
    """``scene`` with ``cam3``, an action camera (module notes).

    Parameters
    ----------
    scene : Scene
        A standard trial (its first camera's image size, timing and panel are copied).
    k1, k2 : float
        Radial distortion of the new camera.
    distance_cm : float
        From the control volume's centre, cm.
    azimuth_deg, elevation_deg : float
        Its direction seen from the volume's centre, degrees (azimuth from +x toward +y).

    Returns
    -------
    Scene
    """
    first = scene.cameras[0]
    aim = scene.structure.points.mean(axis=0)
    azimuth, elevation = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    centre = aim + distance_cm * np.array([np.cos(elevation) * np.cos(azimuth),
                                           np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    model = PinholeCamera(principal_distance_px=first.width / 2.0,
                          principal_point=np.array([(first.width - 1) / 2.0 + 0.004 * first.width,
                                                    (first.height - 1) / 2.0 - 0.003 * first.width]),
                          rotation=look_at(centre, aim), centre=centre, k1=k1, k2=k2)
    third = dataclasses.replace(first, name="cam3", model=model, rate_hz=110.0, distractors=np.empty((0, 4)),
                                calibration_start_s=first.calibration_start_s + 0.0031,
                                motion_start_s=first.motion_start_s + 0.0043)
    return dataclasses.replace(scene, cameras=scene.cameras + (third,))
