"""The calibration structure as a camera sees it in a room: beads on rods, a base frame, legs.

Every bead sits on a thin vertical rod that runs down to a base frame just
below the lowest bead; the base frame joins the corners of the beads'
convex hull (seen from above) and stands on legs to the floor. Segments are
drawn far to near (painter's order) as anti-aliased lines whose width is the
rod's diameter at its depth; the beads are opaque soft discs over them, so
a bead's image is where its centre projects (the truth), with a rod
touching it as on a real structure.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy.spatial import ConvexHull

from tracker.render.spots import draw_spots

__all__ = ["structure_segments", "draw_segments", "draw_beads"]

log = logging.getLogger(__name__)

_ROD_CM = 0.6
_FRAME_CM = 2.0
_LEG_CM = 3.0
_BASE_DROP_CM = 3.0
_SUPERSAMPLE = 4


def structure_segments(points: np.ndarray, floor_z: float) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Rods, base frame and legs of a structure with beads at ``points``.

    Parameters
    ----------
    points : ndarray of shape (M, 3)
        Bead centres, cm (structure frame, z up).
    floor_z : float
        Floor height, cm.

    Returns
    -------
    list of (start (3,), end (3,), diameter cm, reflectance)
    """
    base_z = float(points[:, 2].min()) - _BASE_DROP_CM
    segments = [(p, np.array([p[0], p[1], base_z]), _ROD_CM, 0.22) for p in points]
    hull = ConvexHull(points[:, :2])
    corners = np.column_stack([points[hull.vertices, :2], np.full(len(hull.vertices), base_z)])
    centre = corners.mean(axis=0)
    for k in range(len(corners)):
        segments.append((corners[k], corners[(k + 1) % len(corners)], _FRAME_CM, 0.35))
        foot = corners[k] + np.array([*(0.15 * (corners[k][:2] - centre[:2])), 0.0])
        foot[2] = floor_z
        segments.append((corners[k], foot, _LEG_CM, 0.45))
    return segments


def _alpha_of_line(p0, p1, thickness_px: float, shape: tuple) -> tuple[tuple, np.ndarray] | None:
    """Coverage (0–1) of an anti-aliased line, in its bounding box of the image."""
    height, width = shape
    pad = thickness_px / 2.0 + 2.0
    u_lo = int(max(np.floor(min(p0[0], p1[0]) - pad), 0))
    v_lo = int(max(np.floor(min(p0[1], p1[1]) - pad), 0))
    u_hi = int(min(np.ceil(max(p0[0], p1[0]) + pad) + 1, width))
    v_hi = int(min(np.ceil(max(p0[1], p1[1]) + pad) + 1, height))
    if u_lo >= u_hi or v_lo >= v_hi:
        return None
    s = _SUPERSAMPLE
    mask = np.zeros(((v_hi - v_lo) * s, (u_hi - u_lo) * s), dtype=np.uint8)
    shift = 4
    def fixed(p):
        return (int(round(((p[0] - u_lo + 0.5) * s - 0.5) * 2**shift)), int(round(((p[1] - v_lo + 0.5) * s - 0.5) * 2**shift)))
    cv2.line(mask, fixed(p0), fixed(p1), 255, max(1, int(round(thickness_px * s))), cv2.LINE_AA, shift)
    alpha = cv2.resize(mask.astype(np.float32) / 255.0, (u_hi - u_lo, v_hi - v_lo), interpolation=cv2.INTER_AREA)
    return (slice(v_lo, v_hi), slice(u_lo, u_hi)), alpha


def draw_segments(image: np.ndarray, model, segments, light: float) -> None:
    """Paint rods and legs (far to near) into ``image`` in place.

    Parameters
    ----------
    image : ndarray of shape (H, W), float32
    model : camera model (``project``, ``depth``, ``principal_distance_px``)
    segments : list from :func:`structure_segments` (object frame, cm)
    light : float
        Grey level of a white surface under the room's light.
    """
    depths = [float(model.depth((a + b) / 2.0)) for a, b, _, _ in segments]
    for index in np.argsort(depths)[::-1]:
        start, end, diameter, reflectance = segments[index]
        if depths[index] <= 0:
            continue
        uv = model.project(np.stack([start, end]))
        if not np.all(np.isfinite(uv)):
            continue
        found = _alpha_of_line(uv[0], uv[1], model.principal_distance_px * diameter / depths[index], image.shape)
        if found is None:
            continue
        window, alpha = found
        patch = image[window]
        patch[...] = (1.0 - alpha) * patch + alpha * np.float32(reflectance * light)


def draw_beads(image: np.ndarray, model, points: np.ndarray, diameter_cm: float, level: float) -> None:
    """Paint opaque beads (soft discs of grey ``level``) at the projections of ``points`` (M, 3) cm."""
    depth = model.depth(points)
    uv = model.project(points)
    shown = (depth > 0) & np.all(np.isfinite(uv), axis=1)
    if not shown.any():
        return
    alpha = np.zeros_like(image)
    draw_spots(alpha, uv[shown], model.principal_distance_px * diameter_cm / depth[shown], 1.0)
    np.clip(alpha, 0.0, 1.0, out=alpha)
    image *= 1.0 - alpha
    image += alpha * np.float32(level)
