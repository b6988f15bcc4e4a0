"""The lab room of the realistic preset: walls, floor and posters from real photographs, lit by ceiling lamps.

The room is an axis-aligned box in the structure frame (cm, z up) around
the volume: floor, ceiling and four walls, each covered by a tiled
photograph from scikit-image's bundled data (``skimage.data``: brick,
gravel, grass, …) at a physical tile size, with posters (other bundled
photographs) on the walls. Every pixel's ray is cast to the box (exact
perspective: the far corner, the floor's vanishing lines), the material is
sampled with ``cv2.remap`` at 2 × 2 sub-pixels (then averaged: no
aliasing of fine texture), and lit by point lamps under the ceiling
(inverse-square, cosine law) plus ambient light. The result is a static
albedo × irradiance image, in grey levels before flicker and vignetting, and
its depth along the optical axis (for defocus).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.errors import InputError
from tracker.render.raycast import pixel_rays

__all__ = ["Poster", "Room", "photo", "render_room", "floor_points", "defocus"]

log = logging.getLogger(__name__)

#: Planes of the box: (axis, which bound: 0 low / 1 high, name).
_PLANES = ((0, 0, "wall_x0"), (0, 1, "wall_x1"), (1, 0, "wall_y0"), (1, 1, "wall_y1"), (2, 0, "floor"), (2, 1, "ceiling"))
#: Axes of the 2D coordinates on each plane's surface.
_SURFACE_AXES = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
#: Photographs bundled in scikit-image's wheel (no download).
PHOTOS = ("astronaut", "brick", "camera", "chelsea", "clock", "coffee", "coins", "grass", "gravel", "hubble_deep_field", "moon", "page", "rocket", "text", "immunohistochemistry")


@functools.lru_cache(maxsize=32)
def photo(name: str) -> np.ndarray:
    """A bundled scikit-image photograph as grey reflectance, ndarray (H, W) float32 in [0, 1]."""
    if name not in PHOTOS:
        raise InputError(f"room: unknown photograph {name!r}; use one of {', '.join(PHOTOS)}")
    import skimage.data

    image = np.asarray(getattr(skimage.data, name)())
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
    out = image.astype(np.float32) / 255.0
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Poster:
    """A photograph hung on a wall.

    Parameters
    ----------
    plane : str
        ``"wall_x0"``, ``"wall_x1"``, ``"wall_y0"`` or ``"wall_y1"``.
    centre : tuple of 2 floats
        Centre in the wall's surface coordinates (the two other object axes, cm).
    width_cm : float
        Width; the height follows the photograph's aspect.
    image : str
        Name of the photograph (:data:`PHOTOS`).
    gain : float, optional
        Reflectance scale (glossy white paper about 1).
    """

    plane: str
    centre: tuple
    width_cm: float
    image: str
    gain: float = 0.95

    def size_cm(self) -> tuple[float, float]:
        """(width, height) cm."""
        h, w = photo(self.image).shape
        return self.width_cm, self.width_cm * h / w


@dataclass(frozen=True)
class Room:
    """The room: box bounds, materials, posters and lamps.

    Parameters
    ----------
    bounds : tuple of 6 floats
        ``x0, x1, y0, y1, z_floor, z_ceiling`` cm (cameras inside).
    materials : dict
        Plane name → ``(photograph, tile size cm, mean reflectance, contrast)``.
    posters : tuple of Poster
    lamps : ndarray of shape (L, 4)
        Lamp positions (cm) and power (grey levels at 100 cm on a white surface).
    ambient : float
        Light reaching every surface, grey levels on white.
    """

    bounds: tuple
    materials: dict
    posters: tuple
    lamps: np.ndarray
    ambient: float = 40.0

    def plane_value(self, axis: int, side: int) -> float:
        """Coordinate of a plane along its axis, cm."""
        return float(self.bounds[2 * axis + side])


def _box_hits(origin: np.ndarray, dirs: np.ndarray, room: Room) -> tuple[np.ndarray, np.ndarray]:
    """Distance to the box's wall seen along each ray (from inside) and which plane (index into _PLANES)."""
    ts = []
    for axis, side, _ in _PLANES:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (room.plane_value(axis, side) - origin[axis]) / dirs[..., axis]
        ts.append(np.where(t > 0, t, np.inf))
    ts = np.stack(ts, axis=-1)
    which = np.argmin(ts, axis=-1)
    return np.take_along_axis(ts, which[..., None], axis=-1)[..., 0], which


def _sample(texture: np.ndarray, s: np.ndarray, z: np.ndarray, scale: float, wrap: bool, blur_px: float) -> np.ndarray:
    """Sample a texture at surface coordinates ``s, z`` cm, ``scale`` texels per cm."""
    if blur_px > 0.6:
        texture = cv2.GaussianBlur(texture, (0, 0), blur_px * 0.5)
    count = s.size
    columns = 4096  # remap wants 2-D maps under 32767 on a side
    rows = -(-count // columns)
    map_x = np.zeros(rows * columns, dtype=np.float32)
    map_y = np.zeros(rows * columns, dtype=np.float32)
    map_x[:count] = s.ravel() * scale
    map_y[:count] = texture.shape[0] - 1 - z.ravel() * scale  # image rows run down, z up
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_CONSTANT
    out = cv2.remap(texture, map_x.reshape(rows, columns), map_y.reshape(rows, columns), cv2.INTER_LINEAR, borderMode=border, borderValue=-1.0)
    return out.ravel()[:count]


def _albedo(room: Room, points: np.ndarray, which: np.ndarray, footprint_cm: np.ndarray) -> np.ndarray:
    """Reflectance of the room at hit points (…, 3) cm on planes ``which``."""
    albedo = np.zeros(which.shape, dtype=np.float32)
    for index, (axis, side, name) in enumerate(_PLANES):
        mask = which == index
        if not mask.any():
            continue
        a, b = _SURFACE_AXES[axis]
        s, z = points[..., a][mask], points[..., b][mask]
        image, tile_cm, mean, contrast = room.materials[name]
        texture = photo(image)
        scale = texture.shape[1] / tile_cm
        values = _sample(texture, s, z, scale, True, float(np.median(footprint_cm[mask])) * scale)
        values = (mean + contrast * (values - float(texture.mean()))).ravel()
        for poster in room.posters:
            if poster.plane != name:
                continue
            width, height = poster.size_cm()
            picture = photo(poster.image)
            ps = s - (poster.centre[0] - width / 2.0)
            pz = z - (poster.centre[1] - height / 2.0)
            p_scale = picture.shape[1] / width
            sampled = _sample(picture, ps, pz, p_scale, False, float(np.median(footprint_cm[mask])) * p_scale).ravel()
            on = sampled >= 0
            values[on] = poster.gain * sampled[on]
        albedo[mask] = values
    return np.clip(albedo, 0.0, 1.0)


def _irradiance(room: Room, points: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Light falling on the hit points from the lamps (cosine law, inverse square) plus ambient."""
    normals = np.zeros(points.shape, dtype=np.float32)
    for index, (axis, side, _) in enumerate(_PLANES):
        normals[which == index, axis] = 1.0 if side == 0 else -1.0  # pointing into the room
    light = np.full(which.shape, room.ambient, dtype=np.float32)
    for x, y, z, power in np.asarray(room.lamps, dtype=float):
        vec = np.array([x, y, z], dtype=np.float32) - points
        dist2 = np.maximum(np.einsum("...i,...i->...", vec, vec), 100.0)
        cos = np.einsum("...i,...i->...", vec, normals) / np.sqrt(dist2)
        light += np.float32(power * 1e4) * np.maximum(cos, 0.0) / dist2
    return light


def render_room(room: Room, model, width: int, height: int, supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The room as one camera sees it.

    Parameters
    ----------
    room : Room
    model : PinholeCamera
        Undistorted pinhole; its centre must be inside the room.
    width, height : int
        Image size, px.
    supersample : int, optional
        Sub-pixels per pixel side (averaged).

    Returns
    -------
    image : ndarray of shape (H, W), float32
        Grey levels (albedo × irradiance).
    depth : ndarray of shape (H, W), float32
        Depth of the room surface along the optical axis, cm.
    """
    x0, x1, y0, y1, zf, zc = room.bounds
    c = model.centre
    if not (x0 < c[0] < x1 and y0 < c[1] < y1 and zf < c[2] < zc):
        raise InputError(f"room: camera centre {np.round(c, 1).tolist()} cm is outside the room {room.bounds}; enlarge the room")
    n = supersample
    offsets = (np.arange(n) + 0.5) / n - 0.5
    us = (np.arange(width)[:, None] + offsets[None, :]).ravel().astype(np.float32)
    vs = (np.arange(height)[:, None] + offsets[None, :]).ravel().astype(np.float32)
    uu, vv = np.meshgrid(us, vs)
    dirs = pixel_rays(model, uu, vv)
    t, which = _box_hits(c.astype(np.float32), dirs, room)
    points = c.astype(np.float32) + t[..., None] * dirs
    depth = t * (dirs @ model.rotation[2].astype(np.float32))
    footprint = depth / np.float32(model.principal_distance_px * n)  # cm per sub-pixel
    value = _albedo(room, points, which, footprint) * _irradiance(room, points, which)
    image = cv2.resize(value, (width, height), interpolation=cv2.INTER_AREA)
    depth = cv2.resize(depth, (width, height), interpolation=cv2.INTER_AREA)
    return image, depth


def floor_points(room: Room, model, width: int, height: int) -> np.ndarray:
    """The floor point (x, y) cm seen at each pixel centre, ndarray (H, W, 2); NaN where a wall is seen."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    dirs = pixel_rays(model, u, v)
    c = model.centre.astype(np.float32)
    t, which = _box_hits(c, dirs, room)
    points = c[:2] + t[..., None] * dirs[..., :2]
    floor = [name for _, _, name in _PLANES].index("floor")
    points[which != floor] = np.nan
    return points


def defocus(image: np.ndarray, depth: np.ndarray, *, f_px: float, aperture_cm: float, focus_cm: float) -> np.ndarray:
    """Blur each pixel by its circle of confusion (thin lens), vectorised over a few blur levels.

    The blur diameter of a point at depth ``z`` is ``f A |1/z_f − 1/z|`` px
    (``A`` the aperture diameter); it is applied as a Gaussian of σ = diameter / 2.5,
    interpolated per pixel between blurred copies at σ = 0, 0.5, 1, 2, 4 px.

    Returns
    -------
    ndarray of shape (H, W), float32
    """
    sigma = f_px * aperture_cm * np.abs(1.0 / focus_cm - 1.0 / np.maximum(depth, 1.0)) / 2.5
    levels = np.array([0.0, 0.5, 1.0, 2.0, 4.0], dtype=np.float32)
    stack = [image] + [cv2.GaussianBlur(image, (0, 0), float(s)) for s in levels[1:]]
    position = np.interp(sigma.ravel(), levels, np.arange(len(levels))).reshape(sigma.shape).astype(np.float32)
    low = np.clip(np.floor(position).astype(int), 0, len(levels) - 2)
    frac = position - low
    out = np.zeros_like(image)
    for k in range(len(levels) - 1):
        sel = low == k
        out[sel] = (1 - frac[sel]) * stack[k][sel] + frac[sel] * stack[k + 1][sel]
    return out
