"""A camera's lens as a board calibration measures it: OpenCV's pinhole or fisheye model.

The lens maps a camera's *ideal* pixels (where an undistorted pinhole with
camera matrix ``K`` puts a point; the DLT of equation (1) fitted to them is
that pinhole's) to the *observed* pixels, on coordinates normalised by ``K``::

    K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    x = (u - cx) / fx,   y = (v - cy) / fy,   r2 = x^2 + y^2

    pinhole (k1, k2, p1, p2, k3), OpenCV's ``calibrateCamera`` model:
        q  = 1 + k1 r2 + k2 r2^2 + k3 r2^3
        xd = x q + 2 p1 x y + p2 (r2 + 2 x^2)
        yd = y q + p1 (r2 + 2 y^2) + 2 p2 x y

    fisheye (k1, k2, k3, k4), OpenCV's ``cv2.fisheye`` model:
        theta = atan(sqrt(r2)),  theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
        xd = x theta_d / sqrt(r2),  yd = y theta_d / sqrt(r2)

    observed = (cx + fx xd, cy + fy yd)

:func:`calibrate_through_lens` calibrates a camera whose lens is known: the
observed control points are undistorted to ideal pixels, the linear DLT of
:func:`solver.dlt.calibrate_dlt` is fitted to those, and the camera carries
the lens, its residuals measured on the observed pixels.

It has the interface of :class:`solver.lens.LensDistortion` (``distort``,
``undistort``), so a :class:`~solver.dlt.DLTCamera` carries either:
``project`` lands on observed pixels, ``intersect`` undistorts them first.
The inverse is Newton's method on the model above (exact to 1e-9 px inside
the field), the same numbers as ``cv2.undistortPoints(..., P=K)`` with a
tight stopping criterion, in numpy so that the solver needs no OpenCV.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.dlt import DLTCamera, calibrate_dlt, project
from solver.errors import InputError

__all__ = ["MODEL_TERMS", "BoardLens", "BoardLensFit", "calibrate_through_lens"]

#: The distortion terms of each model, in OpenCV's order.
MODEL_TERMS = {"pinhole": ("k1", "k2", "p1", "p2", "k3"), "fisheye": ("k1", "k2", "k3", "k4")}

_NEWTON_STEPS = 20
_CONVERGED = 1e-15  # normalised units: far below 1e-9 px
_SETTLED_PX = 1e-6


@dataclass(frozen=True)
class BoardLens:
    """One camera's lens: image size, camera matrix and distortion terms (module notes).

    Parameters
    ----------
    model : {"pinhole", "fisheye"}
    image_size : tuple of 2 int
        ``(width, height)`` px of the frames the lens was measured on.
    fx, fy : float
        Focal lengths, px (> 0).
    cx, cy : float
        Principal point, px (SPEC §2 convention).
    terms : tuple of float
        The model's terms in the order of :data:`MODEL_TERMS`.
    """

    model: str
    image_size: tuple[int, int]
    fx: float
    fy: float
    cx: float
    cy: float
    terms: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.model not in MODEL_TERMS:
            raise InputError(f"BoardLens: model must be one of {', '.join(MODEL_TERMS)}, got {self.model!r}.")
        terms = tuple(float(t) for t in np.asarray(self.terms, dtype=np.float64).reshape(-1))
        if len(terms) != len(MODEL_TERMS[self.model]):
            raise InputError(f"BoardLens: the {self.model} model has the terms {', '.join(MODEL_TERMS[self.model])}, "
                             f"got {len(terms)} numbers.")
        numbers = (self.fx, self.fy, self.cx, self.cy, *terms)
        if not np.isfinite(numbers).all() or not (self.fx > 0 and self.fy > 0):
            raise InputError("BoardLens: focal lengths must be positive and every number finite.")
        size = tuple(int(s) for s in self.image_size)
        if len(size) != 2 or min(size) < 1:
            raise InputError(f"BoardLens: image_size must be (width, height) px, got {self.image_size!r}.")
        object.__setattr__(self, "terms", terms)
        object.__setattr__(self, "image_size", size)
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @classmethod
    def from_opencv(cls, model: str, image_size, camera_matrix, dist_coeffs) -> "BoardLens":
        """From OpenCV's ``cameraMatrix`` (3 × 3) and ``distCoeffs`` (the model's terms first)."""
        k = np.asarray(camera_matrix, dtype=np.float64)
        coeffs = np.asarray(dist_coeffs, dtype=np.float64).reshape(-1)
        n = len(MODEL_TERMS.get(model, ()))
        if k.shape != (3, 3) or len(coeffs) < n:
            raise InputError(f"BoardLens.from_opencv: camera matrix must be 3 × 3 and the {model} model needs "
                             f"{n} distortion terms; got {k.shape} and {len(coeffs)}.")
        return cls(model, image_size, k[0, 0], k[1, 1], k[0, 2], k[1, 2], tuple(coeffs[:n]))

    @property
    def camera_matrix(self) -> np.ndarray:
        """ndarray of shape (3, 3): ``K``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def named_terms(self) -> dict[str, float]:
        """``{"k1": ..., ...}`` in the model's order."""
        return dict(zip(MODEL_TERMS[self.model], self.terms))

    def _normalised(self, uv) -> tuple[np.ndarray, np.ndarray]:
        uv = np.asarray(uv, dtype=np.float64)
        if uv.ndim == 0 or uv.shape[-1] != 2:
            raise InputError(f"BoardLens: pixels must have shape (..., 2), got {uv.shape}.")
        return (uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy

    def _pixels(self, x, y) -> np.ndarray:
        return np.stack([self.cx + self.fx * x, self.cy + self.fy * y], axis=-1)

    def displace(self, x, y):
        """The model's ``(xd, yd)`` of normalised ideal coordinates ``(x, y)``."""
        if self.model == "fisheye":
            r = np.hypot(x, y)
            theta = np.arctan(r)
            t2 = theta * theta
            k1, k2, k3, k4 = self.terms
            theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
            return x * scale, y * scale
        k1, k2, p1, p2, k3 = self.terms
        r2 = x * x + y * y
        q = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy = x * y
        return x * q + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x), y * q + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy

    def distort(self, uv) -> np.ndarray:
        """Ideal pixels (camera matrix ``K``) to observed pixels.

        Shapes ``(..., 2)`` px in and out, NaN stays NaN, as :meth:`solver.lens.LensDistortion.distort`.
        """
        return self._pixels(*self.displace(*self._normalised(uv)))

    def undistort(self, uv) -> np.ndarray:
        """Observed pixels to ideal pixels: :meth:`distort` inverted, as :meth:`solver.lens.LensDistortion.undistort`.

        NaN where the inverse does not settle to 1e-6 px (beyond the field
        where the model folds back); shapes ``(..., 2)`` px in and out.
        """
        xd, yd = self._normalised(uv)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            x, y = (self._fisheye_inverse(xd, yd) if self.model == "fisheye" else self._pinhole_inverse(xd, yd))
            ex, ey = self.displace(x, y)
            settled = np.hypot((ex - xd) * self.fx, (ey - yd) * self.fy) < _SETTLED_PX
        out = self._pixels(x, y)
        out[~settled] = np.nan
        return out

    def _pinhole_inverse(self, xd, yd):
        """Newton's method in two unknowns from the observed point."""
        k1, k2, p1, p2, k3 = self.terms
        x, y = xd.copy(), yd.copy()
        for _ in range(_NEWTON_STEPS):
            r2 = x * x + y * y
            q = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dq = 2.0 * k1 + r2 * (4.0 * k2 + 6.0 * k3 * r2)          # dq/dx = dq x, dq/dy = dq y
            cross = dq * x * y + 2.0 * p1 * x + 2.0 * p2 * y
            a = q + dq * x * x + 2.0 * p1 * y + 6.0 * p2 * x
            d = q + dq * y * y + 6.0 * p1 * y + 2.0 * p2 * x
            ex, ey = self.displace(x, y)
            rx, ry = xd - ex, yd - ey
            det = a * d - cross * cross
            step_x, step_y = (d * rx - cross * ry) / det, (a * ry - cross * rx) / det
            x, y = x + step_x, y + step_y
            moved = np.abs(step_x) + np.abs(step_y)
            if not (moved[np.isfinite(moved)] > _CONVERGED).any():
                break
        return x, y

    def _fisheye_inverse(self, xd, yd):
        """Newton's method on ``theta`` alone: the model keeps the direction of ``(x, y)``."""
        k1, k2, k3, k4 = self.terms
        theta_d = np.hypot(xd, yd)
        theta = np.minimum(theta_d, 1.5)
        for _ in range(_NEWTON_STEPS):
            t2 = theta * theta
            value = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            slope = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + 9.0 * k4 * t2)))
            step = value / slope
            theta = theta - step
            if not (np.abs(step[np.isfinite(step)]) > _CONVERGED).any():
                break
        theta = np.where((theta >= 0) & (theta < np.pi / 2), theta, np.nan)
        scale = np.where(theta_d > 1e-12, np.tan(theta) / np.where(theta_d > 1e-12, theta_d, 1.0), 1.0)
        return xd * scale, yd * scale


@dataclass(frozen=True)
class BoardLensFit:
    """A camera calibrated through a known lens (:func:`calibrate_through_lens`).

    Attributes
    ----------
    camera : DLTCamera
        The DLT of the ideal pixels, carrying ``lens``; residuals on the observed pixels, px.
    lens : BoardLens
    rms_before_px : float
        Control-point RMS of the linear DLT fitted to the observed pixels, px.
    rms_after_px : float
        Control-point RMS of ``camera`` on the observed pixels, px.
    label : str
        Where the lens came from (its file), for the records.
    """

    camera: DLTCamera
    lens: BoardLens
    rms_before_px: float
    rms_after_px: float
    label: str = ""

    #: The name calibration.json and the report give this lens model.
    model = "board"


def calibrate_through_lens(object_points, image_points, lens: BoardLens) -> BoardLensFit:
    """Calibrate one camera whose lens is known (module notes).

    Parameters
    ----------
    object_points : array_like of shape (N, 3)
        Control points (structure frame and unit).
    image_points : array_like of shape (N, 2)
        Their observed pixels, NaN where unseen.
    lens : BoardLens

    Returns
    -------
    BoardLensFit

    Raises
    ------
    CalibrationError
        What :func:`calibrate_dlt` raises (on the ideal pixels).
    """
    obj = np.asarray(object_points, dtype=np.float64)
    observed = np.asarray(image_points, dtype=np.float64)
    before = calibrate_dlt(obj, observed)
    ideal = calibrate_dlt(obj, lens.undistort(observed))
    camera = DLTCamera(coefficients=ideal.coefficients, conditioning=ideal.conditioning, distortion=lens)
    residuals = np.linalg.norm(project(camera, obj) - observed, axis=1)
    camera = DLTCamera(coefficients=ideal.coefficients, residuals=residuals, conditioning=ideal.conditioning,
                       distortion=lens)
    return BoardLensFit(camera=camera, lens=lens, rms_before_px=before.rms, rms_after_px=camera.rms)
