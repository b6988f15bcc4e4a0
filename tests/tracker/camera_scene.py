"""A camera's scan made by hand, no video: the still structure, then one marker moving.

For the unit tests of :mod:`tracker.camera` and of what is written from its
results; the camera is a 1280 × 1024 px pinhole looking at the thesis
structure, and the frames are timed at ``RATE`` frames/s from 0 s.
"""

from __future__ import annotations

import numpy as np

from solver.dlt import DLTCamera
from solver.structure import THESIS_STRUCTURE
from tracker.artefacts import Scan, SegmentFit, Timeline

from tests.conftest import look_at_rotation

STILL, MOVING, RATE = 8, 30, 100.0


def camera() -> DLTCamera:
    """A 1280 × 1024 px pinhole camera 260 cm from the structure, looking at its middle."""
    middle = THESIS_STRUCTURE.points.mean(axis=0)
    centre = middle + 260 * np.array([np.cos(0.3) * np.cos(0.5), np.cos(0.3) * np.sin(0.5), np.sin(0.3)])
    rotation = look_at_rotation(centre, middle, 0.0)
    k = np.array([[1400.0, 0, 640], [0, 1400.0, 512], [0, 0, 1]])
    return DLTCamera.from_pinhole(k, rotation, -rotation @ centre)


def timeline(n: int) -> Timeline:
    """``n`` frames timed by the lights at ``RATE`` frames/s from 0 s, none flagged."""
    segment = SegmentFit(index=0, first_frame=0, last_frame=n - 1, rate=RATE, offset=0.0, rms_ms=0.01,
                         max_ms=0.02, n_readings=n, n_dropped=0, n_duplicated=0, exposure_s=0.002)
    time = np.arange(n) / RATE
    return Timeline(time=time, confidence=np.ones(n), segment=np.zeros(n, int), flag=np.full(n, ""),
                    slot=np.arange(n), reading=time.copy(), residual_ms=np.zeros(n), segments=(segment,),
                    exposure_s=0.002)


def target_uv(i: int) -> np.ndarray:
    """The one marker's image position in motion frame ``i``, px: a smooth arc across the image."""
    t = i / RATE
    return np.array([420.0 + 900 * t, 600.0 - 300 * t + 400 * t * t])


def scan_of(control_uv: np.ndarray, rng: np.random.Generator) -> Scan:
    """STILL frames of the still structure, then MOVING frames of one marker (the structure taken away)."""
    frames = [control_uv + rng.normal(0, 0.05, control_uv.shape) for _ in range(STILL)]
    frames += [target_uv(i)[None, :] for i in range(STILL, STILL + MOVING)]
    sizes = [np.full(len(f), 7.0) for f in frames]
    return Scan(camera="cam1", path="/videos/cam1.avi", shape=(1024, 1280), panel_corners=np.zeros((4, 2)),
                timeline=timeline(len(frames)), offsets=np.cumsum([0] + [len(f) for f in frames]),
                uv=np.concatenate(frames), diameter=np.concatenate(sizes),
                peak=np.concatenate([np.full(len(f), 180.0) for f in frames]))
