"""Exact synthetic detections of markers on two moving rigid bodies, with room clutter.

Known 3D motion projected through known cameras (random pinhole cameras
built as ``conftest.random_camera`` builds them, at a lab's scale),
plus what a room adds to each camera's detections: static spots that come
and go (posters, shelf items), clusters of spots close together that flicker
so a track hops between them, and transient specks. Every detection carries
its truth: the marker it images, or -1 for clutter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.dlt import DLTCamera, project
from tracker.tracking import FrameDetections

#: Marker offsets on each body (cm), three markers a body, in the body's frame.
_BODY_MARKERS = np.array([
    [[0.0, 0.0, 0.0], [9.0, 2.0, 1.0], [3.0, -4.0, 6.0]],
    [[0.0, 0.0, 0.0], [2.0, 5.0, 12.0], [-3.0, 1.0, 22.0]],
])


@dataclass(frozen=True)
class MarkerScene:
    """Truth and detections of one synthetic trial.

    Attributes
    ----------
    cameras : list of DLTCamera
    times : ndarray of shape (F,)
        s, the same for every camera.
    points : ndarray of shape (F, K, 3)
        Markers' true positions, cm.
    detections : list of list of FrameDetections
        Per camera, per frame.
    labels : list of list of ndarray of int
        Per camera, per frame: the marker of each detection, -1 for clutter.
    """

    cameras: list
    times: np.ndarray
    points: np.ndarray
    detections: list
    labels: list


def lab_cameras(rng, n_cameras: int) -> list[DLTCamera]:
    """``n_cameras`` cameras 220-300 cm from the walkway, 50-80° apart, 1280 × 1024 px, f 1100-1400 px."""
    from tests.conftest import look_at_rotation

    cameras = []
    azimuth = rng.uniform(0, 2 * np.pi)
    for _ in range(n_cameras):
        f = rng.uniform(1100, 1400)
        k = np.array([[f, 0, 640 + rng.uniform(-30, 30)], [0, f, 512 + rng.uniform(-30, 30)], [0, 0, 1.0]])
        elevation = np.radians(rng.uniform(5, 30))
        centre = rng.uniform(220, 300) * np.array(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        rotation = look_at_rotation(centre, np.array([0.0, 0.0, 10.0]), rng.uniform(-0.1, 0.1))
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ centre))
        azimuth += np.radians(rng.uniform(50, 80))
    return cameras


def _rotation(angle: float, axis: int) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [a for a in range(3) if a != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def marker_paths(times: np.ndarray) -> np.ndarray:
    """Six markers (F, 6, 3) cm: two bodies swinging and travelling like a foot and a shank."""
    out = []
    for b, offsets in enumerate(_BODY_MARKERS):
        for t in times:
            swing = 0.5 * np.sin(2 * np.pi * 0.9 * t + b)
            origin = np.array([-40.0 + 40.0 * t + 15.0 * np.sin(2 * np.pi * 0.9 * t + b),
                               3.0 * np.sin(2 * np.pi * 0.9 * t), 16.0 * b + 4.0 * swing])
            rot = _rotation(swing, 1) @ _rotation(0.3 * np.sin(2 * np.pi * 0.6 * t + b), 2)
            out.append(origin + offsets @ rot.T)
    return np.stack(out).reshape(2, len(times), 3, 3).transpose(1, 0, 2, 3).reshape(len(times), 6, 3)


def marker_scene(cameras, seconds=2.0, rate_hz=100.0, seed=0, clutter=True, hidden=None,
                 sigma_px=0.1, n_static=12, n_clusters=8) -> MarkerScene:
    """Detections of six markers in every camera, with clutter.

    Parameters
    ----------
    cameras : list of DLTCamera
    seconds, rate_hz : float
        Length and frame rate (every camera at the same times).
    seed : int
    clutter : bool
        Add static, flickering, hopping and transient clutter detections.
    n_static, n_clusters : int
        Static spots, and clusters of four flickering spots, per camera.
    hidden : list of (camera, marker, start_s, stop_s), optional
        A marker's detections left out of one camera over ``[start, stop)``.
    sigma_px : float
        Detection noise of the markers, px.
    """
    rng = np.random.default_rng(seed)
    times = np.arange(int(seconds * rate_hz)) / rate_hz
    points = marker_paths(times)
    all_detections, all_labels = [], []
    for c, camera in enumerate(cameras):
        uv = project(camera, points)  # (F, K, 2)
        lo, hi = uv.reshape(-1, 2).min(axis=0) - 40, uv.reshape(-1, 2).max(axis=0) + 40
        spots = _clutter_spots(rng, lo, hi, n_static, n_clusters) if clutter else None
        frames, labels = [], []
        for f, t in enumerate(times):
            keep = np.ones(len(points[f]), bool)
            for cam, marker, start, stop in hidden or []:
                if cam == c and start <= t < stop:
                    keep[marker] = False
            pts = uv[f][keep] + rng.normal(0, sigma_px, (keep.sum(), 2))
            lab = np.flatnonzero(keep)
            diameter = np.full(len(pts), 5.0) * rng.uniform(0.97, 1.03, len(pts))
            peak = np.full(len(pts), 150.0) * rng.uniform(0.95, 1.05, len(pts))
            if spots is not None:
                c_uv, c_d, c_p = _clutter_frame(rng, spots, lo, hi)
                pts, diameter, peak = np.vstack([pts, c_uv]), np.r_[diameter, c_d], np.r_[peak, c_p]
                lab = np.r_[lab, np.full(len(c_uv), -1)]
            order = rng.permutation(len(pts))
            frames.append(FrameDetections(f, float(t), pts[order], diameter=diameter[order], peak=peak[order]))
            labels.append(lab[order])
        all_detections.append(frames)
        all_labels.append(labels)
    return MarkerScene(list(cameras), times, points, all_detections, all_labels)


def _clutter_spots(rng, lo, hi, n_static, n_clusters) -> dict:
    """Clutter of one camera: static spots, hopping clusters (positions, sizes, how often seen)."""
    static = rng.uniform(lo, hi, (n_static, 2))
    centres = rng.uniform(lo, hi, (n_clusters, 1, 2))
    cluster = (centres + rng.uniform(-5, 5, (n_clusters, 4, 2))).reshape(-1, 2)
    positions = np.vstack([static, cluster])
    return {
        "uv": positions,
        "diameter": rng.uniform(2.0, 8.0, len(positions)),
        "peak": rng.uniform(20.0, 200.0, len(positions)),
        "seen": np.r_[rng.uniform(0.6, 0.95, n_static), np.full(len(cluster), 0.45)],
        "jitter": np.r_[rng.uniform(0.05, 0.6, n_static), rng.uniform(0.05, 0.3, len(cluster))],
    }


def _clutter_frame(rng, spots, lo, hi):
    """One frame's clutter detections: the spots seen this frame, plus 3 transient specks."""
    seen = rng.random(len(spots["uv"])) < spots["seen"]
    n = int(seen.sum())
    uv = spots["uv"][seen] + rng.normal(0, 1, (n, 2)) * spots["jitter"][seen, None]
    diameter = spots["diameter"][seen] * rng.uniform(0.8, 1.2, n)
    peak = spots["peak"][seen] * rng.uniform(0.7, 1.3, n)
    specks = rng.uniform(lo, hi, (3, 2))
    return (np.vstack([uv, specks]), np.r_[diameter, rng.uniform(1.5, 4, 3)],
            np.r_[peak, rng.uniform(20, 60, 3)])
