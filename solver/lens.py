"""Lens distortion of one camera: radial (k1, k2) and tangential (p1, p2) terms.

The DLT of equation (1) maps an object point to its *ideal* pixel ``(u, v)``;
a real lens moves it to the *observed* pixel by the Brown-Conrady model on
coordinates normalised by a centre ``(cx, cy)`` and a scale ``f`` (both
pixels, fixed with the model: the principal point and principal distance of
the camera's linear DLT)::

    x = (u - cx) / f,   y = (v - cy) / f,   r2 = x^2 + y^2
    q  = 1 + k1 r2 + k2 r2^2
    xd = x q + 2 p1 x y + p2 (r2 + 2 x^2)
    yd = y q + p1 (r2 + 2 y^2) + 2 p2 x y
    observed = (cx + f xd, cy + f yd)

Negative ``k1`` is barrel distortion (action cameras, phones). With every
term 0 the model is the identity and the camera is the thesis's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.errors import InputError

__all__ = ["TERMS", "LensDistortion", "displace"]

#: The distortion terms in the order they are stored and fitted.
TERMS = ("k1", "k2", "p1", "p2")

#: Newton iterations of :meth:`LensDistortion.undistort` (quadratic convergence:
#: 6 reach 1e-12 px at |k1 r2| = 0.4 from the observed pixel as start).
_UNDISTORT_ITERATIONS = 8


def displace(x, y, k1=0.0, k2=0.0, p1=0.0, p2=0.0):
    """The model's ``(xd, yd)`` of normalised ideal coordinates ``(x, y)`` (module notes)."""
    r2 = x * x + y * y
    q = 1.0 + k1 * r2 + k2 * r2 * r2
    xy = x * y
    return (x * q + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x),
            y * q + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy)


@dataclass(frozen=True)
class LensDistortion:
    """Radial and tangential distortion about a fixed centre (module notes).

    Parameters
    ----------
    centre : tuple of 2 float
        ``(cx, cy)`` px.
    scale : float
        ``f`` px (> 0).
    k1, k2 : float
        Radial terms (dimensionless, on normalised coordinates).
    p1, p2 : float
        Tangential terms.
    """

    centre: tuple[float, float]
    scale: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def __post_init__(self) -> None:
        centre = tuple(float(c) for c in np.asarray(self.centre, dtype=np.float64).reshape(-1))
        values = (*centre, float(self.scale), *(float(getattr(self, t)) for t in TERMS))
        if len(centre) != 2 or not np.isfinite(values).all() or not self.scale > 0:
            raise InputError(
                f"LensDistortion: centre must be 2 finite pixels, scale a positive number of "
                f"pixels and the terms finite, got centre {self.centre!r}, scale {self.scale!r}."
            )
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "scale", float(self.scale))
        for term in TERMS:
            object.__setattr__(self, term, float(getattr(self, term)))

    @property
    def terms(self) -> dict[str, float]:
        """``{"k1": ..., "k2": ..., "p1": ..., "p2": ...}``."""
        return {term: getattr(self, term) for term in TERMS}

    def _normalised(self, uv) -> tuple[np.ndarray, np.ndarray]:
        uv = np.asarray(uv, dtype=np.float64)
        if uv.ndim == 0 or uv.shape[-1] != 2:
            raise InputError(f"LensDistortion: pixels must have shape (..., 2), got {uv.shape}.")
        return (uv[..., 0] - self.centre[0]) / self.scale, (uv[..., 1] - self.centre[1]) / self.scale

    def _pixels(self, x, y) -> np.ndarray:
        return np.stack([self.centre[0] + self.scale * x, self.centre[1] + self.scale * y], axis=-1)

    def _displace(self, x, y):
        """The model's ``(xd, yd)`` of normalised ``(x, y)``."""
        return displace(x, y, self.k1, self.k2, self.p1, self.p2)

    def distort(self, uv) -> np.ndarray:
        """Ideal pixels (the DLT's) to observed pixels.

        Parameters
        ----------
        uv : array_like of shape (..., 2)
            Ideal pixels, px; NaN stays NaN.

        Returns
        -------
        ndarray of shape (..., 2)
            Where the lens puts them, px.
        """
        return self._pixels(*self._displace(*self._normalised(uv)))

    def _jacobian(self, x, y):
        """``d(xd, yd) / d(x, y)``: four arrays ``(a, b, c, d)`` of ``[[a, b], [c, d]]``."""
        r2 = x * x + y * y
        q = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        dq = 2.0 * self.k1 + 4.0 * self.k2 * r2                       # dq/dx = dq x, dq/dy = dq y
        cross = dq * x * y + 2.0 * self.p1 * x + 2.0 * self.p2 * y    # the Jacobian is symmetric
        return (q + dq * x * x + 2.0 * self.p1 * y + 6.0 * self.p2 * x, cross, cross,
                q + dq * y * y + 6.0 * self.p1 * y + 2.0 * self.p2 * x)

    def undistort(self, uv) -> np.ndarray:
        """Observed pixels to ideal pixels: :meth:`distort` inverted by Newton's method.

        Parameters
        ----------
        uv : array_like of shape (..., 2)
            Observed pixels, px; NaN stays NaN.

        Returns
        -------
        ndarray of shape (..., 2)
            The ideal pixels; NaN where the iteration does not settle to 1e-6 px (far outside
            the field the model was fitted on, where a barrel model folds back).
        """
        xd, yd = self._normalised(uv)
        x, y = xd.copy(), yd.copy()
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for _ in range(_UNDISTORT_ITERATIONS):
                ex, ey = self._displace(x, y)
                a, b, c, d = self._jacobian(x, y)
                rx, ry = xd - ex, yd - ey
                det = a * d - b * c
                x = x + (d * rx - b * ry) / det
                y = y + (a * ry - c * rx) / det
            ex, ey = self._displace(x, y)
            settled = np.hypot(ex - xd, ey - yd) * self.scale < 1e-6
        out = self._pixels(x, y)
        out[~settled] = np.nan
        return out
