"""Camera models of the renderer: a pinhole with pose and radial distortion, or bare DLT coefficients.

Both models map object points (structure frame, cm) to pixels (SPEC §2:
``u`` right, ``v`` down, centre of the top-left pixel at ``(0, 0)``) and give
the depth of a point along the optical axis (to size the spots) and the
principal distance in pixels.

Pinhole model (camera frame: ``x`` right, ``y`` down, ``z`` forward)::

    X_c = R (X - c)                       R: object -> camera rotation, c: centre
    x = X_c[0] / X_c[2],  y = X_c[1] / X_c[2]
    r2 = x**2 + y**2,  q = 1 + k1 r2 + k2 r2**2           (radial distortion)
    u = f x q + s y q + u0,   v = a f y q + v0

with principal distance ``f`` (px), skew ``s`` (px), aspect ratio ``a`` and
principal point ``(u0, v0)`` (px). Without distortion this is exactly the DLT
of equation (1) with ``P = K [R | -R c]`` scaled so that ``P[2, 3] = 1``
(:meth:`PinholeCamera.coefficients`); with distortion the coefficients are
those of the undistorted pinhole (the best linear camera), and the images and
the image truth carry the distortion.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.linalg import rq

from solver.dlt import DLTCamera
from tracker.errors import InputError

__all__ = ["PinholeCamera", "CoefficientCamera", "look_at", "camera_from_dict"]

log = logging.getLogger(__name__)


def look_at(centre, target, *, up=(0.0, 0.0, 1.0), roll_deg: float = 0.0) -> np.ndarray:
    """Rotation of a camera at ``centre`` looking at ``target``.

    Parameters
    ----------
    centre, target : array_like of shape (3,)
        Projection centre and the point on the optical axis, object units.
    up : array_like of shape (3,), optional
        Object direction that appears up in the image before the roll.
    roll_deg : float, optional
        Rotation of the image about the optical axis, degrees (positive turns
        the image content clockwise as seen on screen).

    Returns
    -------
    ndarray of shape (3, 3)
        ``R`` (object -> camera): rows are the camera's ``x`` (right), ``y``
        (down) and ``z`` (forward) axes in object coordinates.

    Raises
    ------
    InputError
        If ``target`` equals ``centre`` or the view direction is parallel to ``up``.
    """
    c = np.asarray(centre, dtype=float)
    forward = np.asarray(target, dtype=float) - c
    norm = np.linalg.norm(forward)
    if norm == 0:
        raise InputError("look_at: target equals the camera centre; give a target on the optical axis")
    z = forward / norm
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise InputError("look_at: view direction is parallel to 'up'; pass another up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    angle = np.deg2rad(roll_deg)
    cos, sin = np.cos(angle), np.sin(angle)
    x, y = cos * x + sin * y, -sin * x + cos * y
    return np.stack([x, y, z])


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A pinhole camera with pose and optional radial distortion.

    Parameters
    ----------
    principal_distance_px : float
        ``f``: distance from projection centre to image plane, px (> 0).
    principal_point : array_like of shape (2,)
        ``(u0, v0)`` px, SPEC §2 convention.
    rotation : array_like of shape (3, 3)
        ``R`` object -> camera (rows: camera x right, y down, z forward).
    centre : array_like of shape (3,)
        Projection centre in object coordinates, cm.
    skew : float, optional
        ``s``, px (default 0).
    aspect : float, optional
        ``a``: vertical over horizontal principal distance (default 1).
    k1, k2 : float, optional
        Radial distortion coefficients on normalised coordinates (default 0).
    """

    principal_distance_px: float
    principal_point: np.ndarray
    rotation: np.ndarray
    centre: np.ndarray
    skew: float = 0.0
    aspect: float = 1.0
    k1: float = 0.0
    k2: float = 0.0

    def __post_init__(self) -> None:
        rotation = np.asarray(self.rotation, dtype=float)
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9) or np.linalg.det(rotation) < 0:
            raise InputError("PinholeCamera: rotation must be a proper 3x3 rotation matrix; build it with look_at()")
        pp = np.asarray(self.principal_point, dtype=float)
        centre = np.asarray(self.centre, dtype=float)
        if pp.shape != (2,) or centre.shape != (3,):
            raise InputError(f"PinholeCamera: principal_point must be (2,) px and centre (3,) cm, got {pp.shape} and {centre.shape}")
        if not self.principal_distance_px > 0 or not self.aspect > 0:
            raise InputError("PinholeCamera: principal_distance_px and aspect must be > 0")
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "principal_point", pp)
        object.__setattr__(self, "centre", centre)

    @property
    def intrinsics(self) -> np.ndarray:
        """ndarray of shape (3, 3): ``K = [[f, s, u0], [0, a f, v0], [0, 0, 1]]``."""
        f = float(self.principal_distance_px)
        return np.array([[f, self.skew, self.principal_point[0]], [0.0, self.aspect * f, self.principal_point[1]], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        """True when ``k1`` or ``k2`` is non-zero."""
        return self.k1 != 0.0 or self.k2 != 0.0

    def matrix(self) -> np.ndarray:
        """ndarray of shape (3, 4): ``P = K [R | -R c]`` of the undistorted camera."""
        return self.intrinsics @ np.column_stack([self.rotation, -self.rotation @ self.centre])

    def coefficients(self) -> np.ndarray:
        """ndarray of shape (11,): DLT coefficients A..L of eq. (1) (undistorted pinhole)."""
        return DLTCamera.from_matrix(self.matrix()).coefficients.copy()

    def dlt(self) -> DLTCamera:
        """The undistorted camera as a :class:`solver.dlt.DLTCamera`."""
        return DLTCamera.from_coefficients(self.coefficients())

    def depth(self, points) -> np.ndarray:
        """Depth along the optical axis, cm.

        Parameters
        ----------
        points : array_like of shape (..., 3)
            Object points, cm.

        Returns
        -------
        ndarray of shape (...,)
            ``z`` of the point in the camera frame (negative behind the camera).
        """
        pts = np.asarray(points, dtype=float)
        return (pts - self.centre) @ self.rotation[2]

    def project(self, points) -> np.ndarray:
        """Project object points to pixels, distortion included.

        Parameters
        ----------
        points : array_like of shape (..., 3)
            Object points, cm.

        Returns
        -------
        ndarray of shape (..., 2)
            ``(u, v)`` px; NaN for points at or behind the projection centre.
        """
        cam = (np.asarray(points, dtype=float) - self.centre) @ self.rotation.T
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(z > 0, cam[..., 0] / z, np.nan)
            y = np.where(z > 0, cam[..., 1] / z, np.nan)
        if self.has_distortion:
            r2 = x * x + y * y
            q = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
            x, y = x * q, y * q
        f = float(self.principal_distance_px)
        u = f * x + self.skew * y + self.principal_point[0]
        v = self.aspect * f * y + self.principal_point[1]
        return np.stack([u, v], axis=-1)

    def to_dict(self) -> dict:
        """JSON-ready description (inverse of :func:`camera_from_dict`)."""
        return {
            "model": "pinhole",
            "principal_distance_px": float(self.principal_distance_px),
            "principal_point": self.principal_point.tolist(),
            "rotation": self.rotation.tolist(),
            "centre": self.centre.tolist(),
            "skew": float(self.skew),
            "aspect": float(self.aspect),
            "k1": float(self.k1),
            "k2": float(self.k2),
        }


@dataclass(frozen=True, eq=False)
class CoefficientCamera:
    """A camera given only by its 11 DLT coefficients (eq. (1)).

    Parameters
    ----------
    dlt_coefficients : array_like of shape (11,)
        ``A, B, C, D, E, F, G, H, J, K, L`` in thesis order.

    Notes
    -----
    The principal distance (for spot sizes) comes from the RQ decomposition
    of the left 3 × 3 block ``M`` of ``P``: ``M = K R`` with ``K`` upper
    triangular, and ``f = sqrt(|K[0, 0] K[1, 1]|) / K[2, 2]``. The depth of a
    point is ``w / |(E, F, G)|`` with ``w = E x + F y + G z + 1``, signed so
    that points in front of the camera have positive depth.
    """

    dlt_coefficients: np.ndarray

    def __post_init__(self) -> None:
        camera = DLTCamera.from_coefficients(self.dlt_coefficients)
        object.__setattr__(self, "dlt_coefficients", camera.coefficients.copy())
        m = camera.matrix[:, :3]
        k, _ = rq(m)
        k = k * np.sign(np.diag(k))[None, :]  # positive diagonal
        f = float(np.sqrt(abs(k[0, 0] * k[1, 1])) / k[2, 2])
        # Sign of w for points in front: det(M) > 0 means the third row points forward.
        sign = 1.0 if np.linalg.det(m) > 0 else -1.0
        object.__setattr__(self, "_principal_distance", f)
        object.__setattr__(self, "_depth_scale", sign / np.linalg.norm(m[2]))
        object.__setattr__(self, "_camera", camera)

    @property
    def principal_distance_px(self) -> float:
        """Principal distance from the RQ decomposition, px."""
        return self._principal_distance

    @property
    def has_distortion(self) -> bool:
        """Always False: eq. (1) is a linear camera."""
        return False

    def coefficients(self) -> np.ndarray:
        """ndarray of shape (11,): the coefficients A..L."""
        return self.dlt_coefficients.copy()

    def dlt(self) -> DLTCamera:
        """The camera as a :class:`solver.dlt.DLTCamera`."""
        return self._camera

    def depth(self, points) -> np.ndarray:
        """Depth along the optical axis, cm (negative behind the camera).

        Parameters
        ----------
        points : array_like of shape (..., 3)

        Returns
        -------
        ndarray of shape (...,)
        """
        pts = np.asarray(points, dtype=float)
        a, b, c, d, e, f, g, h, j, k, l = self.dlt_coefficients
        w = e * pts[..., 0] + f * pts[..., 1] + g * pts[..., 2] + 1.0
        return w * self._depth_scale

    def project(self, points) -> np.ndarray:
        """Project object points with eq. (1).

        Parameters
        ----------
        points : array_like of shape (..., 3)

        Returns
        -------
        ndarray of shape (..., 2)
            px; NaN for points at or behind the camera.
        """
        pts = np.asarray(points, dtype=float)
        a, b, c, d, e, f, g, h, j, k, l = self.dlt_coefficients
        w = e * pts[..., 0] + f * pts[..., 1] + g * pts[..., 2] + 1.0
        in_front = self.depth(pts) > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(in_front, (a * pts[..., 0] + b * pts[..., 1] + c * pts[..., 2] + d) / w, np.nan)
            v = np.where(in_front, (h * pts[..., 0] + j * pts[..., 1] + k * pts[..., 2] + l) / w, np.nan)
        return np.stack([u, v], axis=-1)

    def to_dict(self) -> dict:
        """JSON-ready description (inverse of :func:`camera_from_dict`)."""
        return {"model": "dlt", "coefficients": self.dlt_coefficients.tolist()}


def camera_from_dict(data: dict) -> PinholeCamera | CoefficientCamera:
    """Rebuild a camera model from :meth:`PinholeCamera.to_dict` / :meth:`CoefficientCamera.to_dict`.

    Raises
    ------
    InputError
        On an unknown model name.
    """
    model = data.get("model")
    if model == "pinhole":
        fields = {k: v for k, v in data.items() if k != "model"}
        return PinholeCamera(**fields)
    if model == "dlt":
        return CoefficientCamera(np.asarray(data["coefficients"], dtype=float))
    raise InputError(f"camera_from_dict: unknown camera model {model!r}; expected 'pinhole' or 'dlt'")
