"""First-order uncertainty of intersected points: pixel noise through equation (5).

Owns :func:`propagate_pixel_noise`: the covariance (object units squared) of
each point :func:`solver.intersection.intersect` returns, for a given pixel
noise per camera, from the gain of the intersection's least squares. Same
inputs and conventions as :func:`~solver.intersection.intersect` (pixels per
SPEC.md section 2, NaN where a camera did not see the point); no files.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera
from solver.errors import InputError
from solver.intersection import _WEIGHTINGS
from solver.normal_equations import check_inputs, denominators

__all__ = ["propagate_pixel_noise"]

#: Conditioning ``27 det(N) / trace(N)^3`` below which a point's system is singular.
_SINGULAR_CONDITIONING = 1e-12


def propagate_pixel_noise(cameras: Sequence[DLTCamera], image_points, points,
                          sigma_px=1.0, *,
                          weighting: str = "equal") -> np.ndarray:
    """First-order covariance of intersected points for pixel noise ``sigma_px``.

    Parameters
    ----------
    cameras : sequence of C DLTCamera
    image_points : array_like of shape (C, N, 2)
        Measured pixels, NaN where unseen (as given to :func:`intersect`).
    points : array_like of shape (N, 3)
        The intersected points (object units).
    sigma_px : float or array_like of shape (C,), optional
        Standard deviation of each measured pixel coordinate, pixels: one
        for all cameras or one per camera.
    weighting : {"equal", "reprojection"}, optional
        The weighting used by :func:`intersect`.

    Returns
    -------
    ndarray of shape (N, 3, 3)
        Covariance in object units squared, NaN where a point is NaN, fewer
        than two cameras saw it, or its normal matrix is singular.

    Notes
    -----
    Derivation. Write eq. (5) as ``M(u) X = b(u)`` with weights ``s`` per row
    (the least squares minimises ``sum s (m . X - b)^2``).
    A change ``du`` of one measured coordinate changes its row's residual by
    ``d(a . X - b)/dU = -(E x + F y + G z + 1) = -w`` (same for ``V``), so
    to first order the weighted normal equations give

        dX = G du,   G = (M^T S M)^-1 M^T S W,

    ``S = diag(s)`` the row weights and ``W = diag(w)`` (up to a sign that does
    not matter). Hence ``Cov(X) = sigma^2 G G^T`` and, for any realised
    noise vector, ``|dX| <= ||G||_2 |du|`` with ``||G||_2^2`` the largest
    eigenvalue of ``Cov / sigma^2``. Equal weights have ``s = 1``;
    ``"reprojection"`` scales each row by ``1 / w``, i.e. ``s = 1 / w^2``.
    With a noise ``sigma_c`` per camera, ``Cov(X) = G diag(sigma^2) G^T``.
    Second-order terms are of relative size ``|du| / (image scale)`` and are
    negligible at sub-pixel noise.
    """
    sigma = np.asarray(sigma_px, dtype=np.float64)
    if not (np.isfinite(sigma).all() and (sigma >= 0).all()) or sigma.ndim > 1:
        raise InputError(
            f"propagate_pixel_noise: sigma_px must be finite numbers >= 0 px, got {sigma_px!r}."
        )
    if weighting not in _WEIGHTINGS:
        raise InputError(
            f"propagate_pixel_noise: weighting must be one of {_WEIGHTINGS}, "
            f"got {weighting!r}."
        )
    coefficients, uv = check_inputs(cameras, image_points)
    if sigma.ndim == 1 and sigma.shape != (uv.shape[0],):
        raise InputError(
            f"propagate_pixel_noise: sigma_px has {sigma.shape[0]} values for {uv.shape[0]} "
            "cameras; give one number or one per camera."
        )
    xyz = np.asarray(points, dtype=np.float64)
    if xyz.shape != (uv.shape[1], 3):
        raise InputError(
            f"propagate_pixel_noise: points must have shape ({uv.shape[1]}, 3), "
            f"got {xyz.shape}."
        )
    seen = np.isfinite(uv).all(axis=2)
    depth = denominators(coefficients, xyz)                           # (C, N)
    uv0 = np.where(seen[..., None], uv, 0.0)
    e_f_g = coefficients[:, None, 4:7]                                 # (C, 1, 3)
    rows_u = coefficients[:, None, 0:3] - e_f_g * uv0[..., :1]         # (C, N, 3)
    rows_v = coefficients[:, None, 7:10] - e_f_g * uv0[..., 1:]        # (C, N, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        row_weight = seen / depth**2 if weighting == "reprojection" else seen * 1.0
    row_weight = np.where(np.isfinite(row_weight), row_weight, 0.0)
    normal = (np.einsum("cn,cni,cnj->nij", row_weight, rows_u, rows_u)
              + np.einsum("cn,cni,cnj->nij", row_weight, rows_v, rows_v))
    gain_weight = row_weight * depth * np.reshape(sigma, (-1, 1))      # (C, N), px
    # G G^T = N^-1 (sum_rows (s w)^2 m m^T) N^-1
    middle = (np.einsum("cn,cni,cnj->nij", gain_weight**2, rows_u, rows_u)
              + np.einsum("cn,cni,cnj->nij", gain_weight**2, rows_v, rows_v))
    covariance = np.full((xyz.shape[0], 3, 3), np.nan)
    valid = np.isfinite(xyz).all(axis=1) & (seen.sum(axis=0) >= 2)
    trace = np.trace(normal, axis1=1, axis2=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        conditioning = 27.0 * np.linalg.det(normal) / trace**3
    valid &= conditioning > _SINGULAR_CONDITIONING
    if valid.any():
        inverse = np.linalg.inv(normal[valid])
        covariance[valid] = inverse @ middle[valid] @ inverse
    return covariance
