"""Ray casting of smooth solids (limbs, shoes) and of point visibility, for the realistic preset.

A body part is a :class:`Solid`: an ellipsoid, or an elliptic cylinder
clipped to a range of its axis, fixed in a rigid body's frame (cm). Rays
start at a camera's projection centre; ``t`` along a ray is the distance
(cm, unit directions), so depths from different solids compare directly.

Everything works on whole arrays of rays at once (numpy), restricted by the
caller to the pixels a solid can cover (:func:`solid_bounds`).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from tracker.errors import InputError

__all__ = ["Solid", "pixel_rays", "intersect", "solid_bounds", "segment_blocked", "fit_semi_axis"]

log = logging.getLogger(__name__)

_KINDS = ("ellipsoid", "cylinder")


@dataclass(frozen=True)
class Solid:
    """One smooth solid fixed on a rigid body.

    Parameters
    ----------
    body : str
        Name of the :class:`~tracker.render.motion.RigidBody` it moves with.
    kind : {"ellipsoid", "cylinder"}
        An ellipsoid, or an elliptic cylinder along the body's ``z`` axis.
    centre : tuple of 3 floats
        Centre in the body frame, cm (for a cylinder: a point of its axis).
    semi_axes : tuple of 3 floats
        Semi-axes along the body's x, y, z, cm (a cylinder ignores z).
    z_range : tuple of 2 floats, optional
        Body-frame z extent of a cylinder, cm.
    albedo : float, optional
        Reflectance, 0–1 (skin about 0.5, a dark shoe about 0.1).
    texture : float, optional
        Relative amplitude of the surface's fine texture (pores, fabric).
    """

    body: str
    kind: str
    centre: tuple
    semi_axes: tuple
    z_range: tuple = (-np.inf, np.inf)
    albedo: float = 0.5
    texture: float = 0.05

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise InputError(f"Solid: kind must be one of {_KINDS}, got {self.kind!r}")
        if min(self.semi_axes) <= 0:
            raise InputError(f"Solid on {self.body}: semi-axes must be > 0 cm, got {self.semi_axes}")


@functools.lru_cache(maxsize=1)
def _unit_sphere() -> np.ndarray:
    """Points of the unit sphere every 2° of latitude and longitude, (N, 3)."""
    theta, phi = np.meshgrid(np.linspace(0, np.pi, 91), np.linspace(-np.pi, np.pi, 181), indexing="ij")
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1).reshape(-1, 3)


def _distance_to_ellipsoid(point: np.ndarray, centre: np.ndarray, semi_axes: np.ndarray) -> float:
    """Distance from an outside point to an ellipsoid's surface, cm (the surface sampled every 2°)."""
    surface = _unit_sphere() * semi_axes + centre
    return float(np.sqrt(((surface - point) ** 2).sum(axis=-1).min()))


def fit_semi_axis(point, centre, semi_axes, axis: int, distance: float) -> float:
    """The semi-axis along ``axis`` that puts an ellipsoid's surface ``distance`` from ``point``.

    Used to rest a pom-pom of radius ``distance`` centred at ``point`` on a
    shoe: the surface touches its sphere without cutting it.

    Parameters
    ----------
    point, centre : array_like of shape (3,)
        cm, body frame; ``point`` outside the ellipsoid.
    semi_axes : array_like of shape (3,)
        The other two semi-axes are kept; the one at ``axis`` is solved for.
    axis : int
    distance : float
        cm.

    Returns
    -------
    float
        cm (bisection to 1e-4 cm).
    """
    point, centre = np.asarray(point, float), np.asarray(centre, float)
    semi = np.asarray(semi_axes, float).copy()
    low, high = 0.05, 100.0
    for _ in range(40):
        semi[axis] = (low + high) / 2.0
        inside = np.sum(((point - centre) / semi) ** 2) < 1.0
        if inside or _distance_to_ellipsoid(point, centre, semi) < distance:
            high = semi[axis]
        else:
            low = semi[axis]
        if high - low < 1e-4:
            break
    return float(low)


def pixel_rays(model, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Unit ray directions (object frame) through image points of an undistorted pinhole.

    Parameters
    ----------
    model : PinholeCamera
    us, vs : ndarray of shape (...)
        Image coordinates, px (SPEC §2).

    Returns
    -------
    ndarray of shape (..., 3), float32
    """
    if getattr(model, "has_distortion", False):
        raise InputError("pixel_rays: the realistic preset draws through undistorted pinholes; give distortion=None")
    f = float(model.principal_distance_px)
    y = (vs - model.principal_point[1]) / (model.aspect * f)
    x = (us - model.principal_point[0] - model.skew * y) / f
    cam = np.stack([x, y, np.ones_like(x)], axis=-1).astype(np.float32)
    cam /= np.linalg.norm(cam, axis=-1, keepdims=True)
    return cam @ model.rotation.astype(np.float32)  # R^T d for row vectors


def _local(solid: Solid, rotation: np.ndarray, translation: np.ndarray, origin: np.ndarray, dirs: np.ndarray):
    """Ray origin (3,) and directions (N, 3) in the solid's scaled frame (unit sphere / unit circle), float32."""
    scale = np.asarray(solid.semi_axes, dtype=np.float64)
    o = ((np.asarray(origin, float) - translation) @ rotation - np.asarray(solid.centre, float)) / scale
    d = dirs @ (rotation / scale[None, :]).astype(np.float32)
    return o.astype(np.float32), d


def intersect(solid: Solid, rotation, translation, origin, dirs) -> tuple[np.ndarray, np.ndarray]:
    """First hit of rays with a solid in a given pose.

    Parameters
    ----------
    solid : Solid
    rotation : ndarray of shape (3, 3)
        Body → object rotation.
    translation : ndarray of shape (3,)
        Body origin, cm.
    origin : ndarray of shape (3,)
        Common ray origin (the camera centre), cm.
    dirs : ndarray of shape (N, 3), float32
        Unit directions.

    Returns
    -------
    t : ndarray of shape (N,), float32
        Distance to the hit, cm; ``inf`` where the ray misses.
    normal : ndarray of shape (N, 3), float32
        Unit outward surface normal at the hit (object frame); 0 on a miss.
    """
    rotation = np.asarray(rotation, dtype=float)
    o, d = _local(solid, rotation, np.asarray(translation, float), origin, dirs)
    dims = 3 if solid.kind == "ellipsoid" else 2
    od, dd = o[:dims], d[:, :dims]
    a = np.einsum("ij,ij->i", dd, dd)
    b = dd @ od
    c = np.float32(od @ od - 1.0)
    disc = b * b - a * c
    t = np.full(len(dirs), np.inf, dtype=np.float32)
    hit = np.flatnonzero(disc > 0)
    t_hit = (-b[hit] - np.sqrt(disc[hit])) / a[hit]
    local = o[None, :] + t_hit[:, None] * d[hit]  # scaled frame
    keep = t_hit > 0
    if solid.kind == "cylinder":
        z = local[:, 2] * np.float32(solid.semi_axes[2]) + np.float32(solid.centre[2])
        keep &= (z >= solid.z_range[0]) & (z <= solid.z_range[1])
        local[:, 2] = 0.0
    hit, t_hit, local = hit[keep], t_hit[keep], local[keep]
    t[hit] = t_hit
    normal = np.zeros((len(dirs), 3), dtype=np.float32)
    grad = (local / np.asarray(solid.semi_axes, dtype=np.float32)) @ rotation.T.astype(np.float32)
    normal[hit] = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), np.float32(1e-12))
    return t, normal


@functools.lru_cache(maxsize=256)
def _box_corners(solid: Solid) -> np.ndarray:
    """The 8 corners of a solid's body-frame box (a cylinder's spans its ``z_range``, clipped to ±200 cm)."""
    half = np.asarray(solid.semi_axes, dtype=float).copy()
    centre = np.asarray(solid.centre, dtype=float).copy()
    if solid.kind == "cylinder":
        lo, hi = max(solid.z_range[0], -200.0), min(solid.z_range[1], 200.0)
        centre[2], half[2] = (lo + hi) / 2.0, (hi - lo) / 2.0
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    corners = centre + signs * half
    corners.flags.writeable = False
    return corners


def solid_bounds(solid: Solid, rotation, translation, model) -> np.ndarray:
    """Image bounding box of a solid in a pose: ``(u_min, v_min, u_max, v_max)`` px (NaN if behind).

    The eight corners of the solid's body-frame box are projected.
    """
    world = _box_corners(solid) @ np.asarray(rotation, float).T + translation
    uv = model.project(world)
    if not np.all(np.isfinite(uv)):
        return np.full(4, np.nan)
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


def segment_blocked(solids, poses: dict, origin, points) -> np.ndarray:
    """Whether the segments from ``origin`` to each of ``points`` pass through any solid.

    Parameters
    ----------
    solids : sequence of Solid
    poses : dict
        ``{body: (rotation (3, 3), translation (3,))}`` at one instant.
    origin : ndarray of shape (3,)
        Camera centre, cm.
    points : ndarray of shape (N, 3)
        cm.

    Returns
    -------
    ndarray of shape (N,), bool
        True where a solid is hit before the point is reached.
    """
    points = np.asarray(points, dtype=float)
    vectors = points - origin
    length = np.linalg.norm(vectors, axis=1)
    dirs = (vectors / length[:, None]).astype(np.float32)
    blocked = np.zeros(len(points), dtype=bool)
    for solid in solids:
        rotation, translation = poses[solid.body]
        t, _ = intersect(solid, rotation, translation, origin, dirs)
        blocked |= t < length - 1e-3
    return blocked
