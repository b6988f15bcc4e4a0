"""Evidence that each separate calibration video belongs to its camera.

``--calibration-videos`` are given in the order of the motion videos, and a
mix-up calibrates one camera with another's view: every 3D point is then
wrong by centimetres and nothing else in the chain can tell. A camera's two
videos share what the camera sees of things that do not move between them:
the timing-light panel stands in both at the same image position (same
camera, same place), and the frames are the same size. So each calibration
video is compared with each motion video by the panel's corners, and the
given order is refused when another order fits clearly better.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tracker.errors import ConfigError

__all__ = ["panel_distances", "check_calibration_order"]

_CLEARLY_BETTER = 3.0
"""The given order is refused when another one's panel distances sum to less than this fraction of it…"""
_SLACK_PX = 10.0
"""…and it is off by more than this many pixels per camera (a panel that moved a little is not evidence)."""


def panel_distances(motion, calibration) -> np.ndarray:
    """(C, C) mean distance (px) of the panel's corners between calibration video i and motion video j.

    Infinite where the frame sizes differ.
    """
    n = len(motion)
    out = np.empty((n, n))
    for i, cal in enumerate(calibration):
        for j, mot in enumerate(motion):
            same_size = tuple(cal.shape) == tuple(mot.shape)
            d = np.linalg.norm(np.asarray(cal.panel_corners) - np.asarray(mot.panel_corners), axis=1).mean()
            out[i, j] = d if same_size else np.inf
    return out


def check_calibration_order(motion, calibration, names: Sequence[str], paths: Sequence[Path]) -> None:
    """Refuse ``--calibration-videos`` whose order the panel's position contradicts.

    Parameters
    ----------
    motion, calibration : sequence of Scan
        Per camera, in command-line order.
    names : sequence of str
        The cameras.
    paths : sequence of Path
        The calibration videos, as given.

    Raises
    ------
    ConfigError
        When another order matches the panel clearly better, naming the
        video and the camera it looks like.
    """
    if len(motion) < 2:
        return
    from scipy.optimize import linear_sum_assignment  # here: scipy.optimize is a second's import a run may not need

    distance = panel_distances(motion, calibration)
    given = np.trace(np.where(np.isfinite(distance), distance, 1e9))
    rows, cols = linear_sum_assignment(np.where(np.isfinite(distance), distance, 1e9))
    best = distance[rows, cols].sum()
    if np.all(cols == rows) or not (best < given / _CLEARLY_BETTER and given > _SLACK_PX * len(names)):
        return
    i = int(np.flatnonzero(cols != rows)[0])
    j = int(cols[i])
    raise ConfigError(
        f"--calibration-videos: {paths[i]} shows the timing panel where {names[j]}'s motion video does "
        f"({distance[i, j]:.1f} px from it, {distance[i, i]:.1f} px from {names[i]}'s); give the calibration "
        "videos in the order of the motion videos"
    )
