"""Rays that disagree, and the pixel noise of each camera's rays.

Three or more cameras over-determine a point, so each ray can be checked
against the others. :func:`solver.intersection.outlier_rays` computes, for every camera ``c`` that
saw a point, the point ``X_-c`` intersected from the *other* cameras (rows
weighted by ``1 / sigma_k^2``) and camera ``c``'s reprojection error
``e_c = project(c, X_-c) - (U, V)_c``. If camera ``c``'s ray is right, ``e_c`` is
its own pixel noise plus the uncertainty of ``X_-c`` seen from ``c``; to first
order its covariance is::

    S_c = sigma_c^2 I + J_c N_-c^-1 J_c^T,    J_c = d(u, v)_c / dX = [a1; a2] / w_c

with ``N_-c = sum_(k != c) (a1 a1^T + a2 a2^T) / sigma_k^2`` the weighted normal
matrix of equation (5) without camera ``c`` (so ``N_-c^-1`` is the covariance
of ``X_-c``; the depth ratios ``w_k`` of the other rows are taken as 1, which
they nearly are inside the control volume, see :mod:`solver.intersection`),
``a1, a2`` the rows of equation (3) at the projected pixel and ``w_c`` the
denominator of equation (1). The statistic ``d_c^2 = e_c^T S_c^-1 e_c`` is
then chi-square with 2 degrees of freedom, so ``P(d_c^2 > t) = exp(-t / 2)``.

The suspect of a point is the camera without which the others agree best:
the smallest weighted residual sum of squares ``RSS_-c`` of equation (5) over
the other cameras. (For a linear fit ``RSS = RSS_-c + d_c^2``, so this is the
camera of largest ``d_c^2``; but an outlier of hundreds of pixels pulls every
``X_-k`` that contains it so far that the linearised ``d_k^2`` of a right ray
can come out larger, while ``RSS_-c`` stays exact.) The suspect's ray is
dropped when its ``d_c^2`` exceeds ``t = -2 ln(significance)`` and its error
exceeds ``min_px`` pixels; the test is repeated on the remaining rays while
at least three remain. All of it is vectorised over points: ``N_-c`` is the
full normal matrix minus camera ``c``'s contribution, ``RSS_-c = sum b^2 -
r . X_-c`` with ``sum b^2`` one more row linear in the features of
:func:`solver.normal_equations.feature_weights`, the 3 x 3 inverses by cofactors.

The noise ``sigma_c`` of a camera combines what its calibration leaves in the
projection (:func:`calibration_noise`, from its control-point residuals) and
the detections' scatter in the trial (:func:`detection_noise`, from the
reprojection errors of the intersected points, pooled over the cameras).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera, project
from solver.errors import InputError
from solver.normal_equations import check_inputs, cofactors, feature_weights, ray_features

__all__ = ["calibration_noise", "detection_noise", "drop_outliers", "noise_array"]

#: Probability that the outlier test drops a right ray (chi-square, 2 dof;
#: :func:`solver.intersection.outlier_rays`).
DEFAULT_SIGNIFICANCE = 1e-4

#: A ray closer than this to the other cameras' point (pixels) is never dropped.
DEFAULT_MIN_OUTLIER_PX = 1.0


#: Points whose rays miss by more than this many times the median (squared,
#: per degree of freedom) are left out of :func:`detection_noise`.
_TRIM_FACTOR = 25.0

#: Points whose rays miss the common point by less than this fraction of the
#: threshold (chi-square over all rays) are not tested ray by ray: no single
#: ray's ``d_c^2`` can exceed the sum (see :func:`drop_outliers`).
_SCREEN_FRACTION = 0.8

#: Unknowns of the 11-parameter DLT (:func:`calibration_noise`).
_DLT_UNKNOWNS = 11


def noise_array(noise_px, count: int, where: str) -> np.ndarray:
    """Per-camera noise (C,) px from one number or one per camera, checked positive.

    Raises
    ------
    InputError
        Not positive and finite, or not one per camera; ``where`` names the caller.
    """
    noise = np.asarray(noise_px, dtype=np.float64)
    if noise.ndim == 0:
        noise = np.full(count, float(noise))
    if noise.shape != (count,) or not (np.isfinite(noise) & (noise > 0)).all():
        raise InputError(
            f"{where}: noise_px must be one positive finite number of pixels or one per camera "
            f"({count}), got {noise_px!r}."
        )
    return noise


def drop_outliers(coefficients, uv, seen, chi2, variance, *, significance: float, min_px: float,
                  block_size: int) -> np.ndarray:
    """The rays to drop, given every point's chi-square at its intersection with all rays.

    Parameters
    ----------
    coefficients : ndarray of shape (C, 11)
    uv : ndarray of shape (C, N, 2)
        Pixels, NaN where unseen.
    seen : ndarray of shape (C, N), bool
    chi2 : ndarray of shape (N,)
        ``sum_c |e_c|^2 / sigma_c^2`` at the point intersected from all rays
        (any point will do: the least-squares minimum is below it). The
        minimum is ``RSS_-c + d_c^2 >= d_c^2`` for every ``c``, so a point
        whose ``chi2`` is below the threshold (with the margin
        :data:`_SCREEN_FRACTION` for the linearisation) has no ray to drop
        and skips the per-ray test.
    variance : ndarray of shape (C,)
        Pixel variance per camera, px^2.
    significance, min_px, block_size
        As :func:`solver.intersection.outlier_rays` and :func:`solver.intersection.intersect`.

    Returns
    -------
    ndarray of shape (C, N), bool
    """
    if not 0.0 < significance < 1.0:
        raise InputError(f"intersect: significance must be in (0, 1), got {significance!r}.")
    threshold = -2.0 * np.log(significance)
    per_camera = _per_camera_weights(coefficients)                       # (C, 10, 4)
    matrices = np.stack([_matrix(row) for row in coefficients])          # (C, 3, 4)
    dropped = np.zeros(seen.shape, dtype=bool)
    candidates = np.flatnonzero((seen.sum(axis=0) >= 3) & ~(chi2 <= _SCREEN_FRACTION * threshold))
    for start in range(0, candidates.size, block_size):
        index = candidates[start:start + block_size]
        dropped[:, index] = _drop_block(per_camera, matrices, uv[:, index], seen[:, index],
                                        variance, threshold, min_px)
    return dropped


def _matrix(coefficients: np.ndarray) -> np.ndarray:
    """The 3 x 4 projection matrix of eq. (1)'s coefficients (:attr:`DLTCamera.matrix`)."""
    a, b, c, d, e, f, g, h, j, k, l = coefficients
    return np.array([[a, b, c, d], [h, j, k, l], [e, f, g, 1.0]])


def _per_camera_weights(coefficients: np.ndarray) -> np.ndarray:
    """Per camera, the (10, 4) map from its features to its share of eq. (5).

    Rows 0-8 are :func:`solver.normal_equations.feature_weights`'; row 9 is
    ``b1^2 + b2^2 = (U - D)^2 + (V - L)^2 = (D^2 + L^2) - 2 D U - 2 L V + (U^2 + V^2)``.
    """
    count = coefficients.shape[0]
    weights = np.empty((count, 10, 4))
    weights[:, :9] = feature_weights(coefficients).reshape(9, count, 4).transpose(1, 0, 2)
    d, l = coefficients[:, 3], coefficients[:, 10]
    weights[:, 9] = np.column_stack([d * d + l * l, -2.0 * d, -2.0 * l, np.ones(count)])
    return weights


def _drop_block(per_camera, matrices, uv, seen, variance, threshold, min_px):
    """Rays to drop (C, n) for one block, testing again while three rays remain."""
    active = seen.copy()
    todo = np.arange(seen.shape[1])
    while todo.size:
        statistic, error, others = _leave_one_out(per_camera, matrices, uv[:, todo],
                                                  active[:, todo], variance)
        suspect = np.argmin(others, axis=0)
        columns = np.arange(todo.size)
        drop = (statistic[suspect, columns] > threshold) & (error[suspect, columns] > min_px)
        active[suspect[drop], todo[drop]] = False
        todo = todo[drop]
        todo = todo[active[:, todo].sum(axis=0) >= 3]
    return seen & ~active


def _leave_one_out(per_camera, matrices, uv, active, variance):
    """Per active ray: ``d_c^2``, ``|e_c|`` px and the others' ``RSS_-c``, (C, n) each.

    ``-inf`` statistic and ``inf`` RSS for rays not active or whose others'
    point is undefined.
    """
    count, points = active.shape
    weight = active / variance[:, None]
    features = ray_features(uv, weight).reshape(count, 4, points)
    contributions = np.einsum("ckf,cfn->ckn", per_camera, features)      # (C, 10, n)
    total = contributions[0].copy()
    for contribution in contributions[1:]:
        total += contribution
    statistic = np.empty((count, points))
    error = np.empty((count, points))
    others = np.empty((count, points))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for c in range(count):
            d2, distance, rss = _ray_statistic(total - contributions[c], matrices[c], uv[c],
                                               variance[c])
            keep = active[c] & np.isfinite(d2) & np.isfinite(rss)
            np.copyto(statistic[c], np.where(keep, d2, -np.inf))
            np.copyto(error[c], distance)
            np.copyto(others[c], np.where(keep, rss, np.inf))
    return statistic, error, others


def _ray_statistic(normal, matrix, uv, variance):
    """``d^2``, ``|e|`` and ``RSS`` of one camera's rays against the others' points (notes).

    Parameters
    ----------
    normal : ndarray of shape (10, n)
        The others' weighted normal equations and ``sum b^2`` (:func:`_per_camera_weights`).
    matrix : ndarray of shape (3, 4)
        This camera's projection matrix.
    uv : ndarray of shape (n, 2)
        This camera's measured pixels.
    variance : float
        This camera's pixel variance, px^2.
    """
    (c00, c01, c02, c11, c12, c22), det = cofactors(normal)
    r0, r1, r2 = normal[6:9]
    inverse_det = 1.0 / det
    x = (c00 * r0 + c01 * r1 + c02 * r2) * inverse_det
    y = (c01 * r0 + c11 * r1 + c12 * r2) * inverse_det
    z = (c02 * r0 + c12 * r1 + c22 * r2) * inverse_det
    rss = normal[9] - (r0 * x + r1 * y + r2 * z)
    (a, b, c, d), (h, j, k, l), (e, f, g, one) = matrix
    inverse_w = 1.0 / (e * x + f * y + g * z + one)
    u = (a * x + b * y + c * z + d) * inverse_w
    v = (h * x + j * y + k * z + l) * inverse_w
    du = u - uv[:, 0]
    dv = v - uv[:, 1]
    # Rows of d(u, v)/dX times w; the 1 / w^2 is applied to the quadratic forms.
    ju = ((a - e * u), (b - f * u), (c - g * u))
    jv = ((h - e * v), (j - f * v), (k - g * v))
    cu = _times_symmetric(c00, c01, c02, c11, c12, c22, ju)
    cv = _times_symmetric(c00, c01, c02, c11, c12, c22, jv)
    scale = inverse_w * inverse_w * inverse_det
    s00 = variance + (ju[0] * cu[0] + ju[1] * cu[1] + ju[2] * cu[2]) * scale
    s01 = (jv[0] * cu[0] + jv[1] * cu[1] + jv[2] * cu[2]) * scale
    s11 = variance + (jv[0] * cv[0] + jv[1] * cv[1] + jv[2] * cv[2]) * scale
    d2 = (s11 * du * du - 2.0 * s01 * du * dv + s00 * dv * dv) / (s00 * s11 - s01 * s01)
    return d2, np.sqrt(du * du + dv * dv), rss


def _times_symmetric(c00, c01, c02, c11, c12, c22, vector):
    """``C @ vector`` per point for the symmetric ``C`` given by its six entries."""
    p, q, r = vector
    return (c00 * p + c01 * q + c02 * r,
            c01 * p + c11 * q + c12 * r,
            c02 * p + c12 * q + c22 * r)


def detection_noise(cameras: Sequence[DLTCamera], image_points, points) -> float:
    """The pixel noise of the detections, measured from how the rays miss the intersected points.

    Parameters
    ----------
    cameras : sequence of C DLTCamera
    image_points : array_like of shape (C, N, 2)
        The pixels that were intersected, NaN where a camera's ray was not used.
    points : array_like of shape (N, 3)
        The intersected points, NaN where none.

    Returns
    -------
    float
        Standard deviation of one pixel coordinate, px, pooled over the
        cameras; NaN when no point was intersected.

    Notes
    -----
    A least-squares fit of 3 unknowns to the ``2 n`` coordinates of ``n``
    cameras leaves residuals of expected squared size ``sigma^2 (2 n - 3)``
    (image-space least squares, to which equation (5) is close inside the
    control volume). The estimate is ``sum |e|^2 / sum (2 n - 3)`` over the
    points, leaving out points whose rays miss by more than 25 times the
    median (gross errors, not noise). How that sum splits between cameras
    depends on their resolution and geometry (with two cameras the miss
    lies along the epipolar lines and cannot be split at all), so the noise
    is one figure for the trial; it covers time-matching and calibration
    errors as far as they make the rays miss.
    """
    check_inputs(cameras, image_points)
    uv = np.asarray(image_points, dtype=np.float64)        # observed pixels, as project gives
    xyz = np.asarray(points, dtype=np.float64)
    if xyz.shape != (uv.shape[1], 3):
        raise InputError(
            f"detection_noise: points must have shape ({uv.shape[1]}, 3), got {xyz.shape}."
        )
    seen = np.isfinite(uv).all(axis=2) & np.isfinite(xyz).all(axis=1)
    n_rays = seen.sum(axis=0)
    used = n_rays >= 2
    if not used.any():
        return float("nan")
    squared = np.stack([((project(camera, xyz[used]) - observed[used]) ** 2).sum(axis=1)
                        for camera, observed in zip(cameras, uv)])       # (C, M)
    total = np.where(seen[:, used], squared, 0.0).sum(axis=0)
    dof = 2.0 * n_rays[used] - 3.0
    per_dof = total / dof
    keep = per_dof <= _TRIM_FACTOR * np.median(per_dof)
    return float(np.sqrt(total[keep].sum() / dof[keep].sum()))


def calibration_noise(camera: DLTCamera) -> float:
    """Pixel error the calibration leaves in the camera's projection, px per coordinate.

    With ``M`` control points the 11 coefficients are fitted to ``2 M``
    coordinates; their residuals estimate the control points' noise
    ``s^2 = sum r_i^2 / (2 M - 11)`` and the fitted projection at a point of
    the control volume is off by ``s^2 * 11 / (2 M)`` on average (the mean
    leverage of a least-squares fit). Returns 0 for a camera without
    residuals (built from its coefficients).
    """
    residuals = camera.residuals[np.isfinite(camera.residuals)]
    rows = 2 * residuals.size
    if rows <= _DLT_UNKNOWNS:
        return 0.0
    variance = float((residuals ** 2).sum()) / (rows - _DLT_UNKNOWNS)
    return float(np.sqrt(variance * _DLT_UNKNOWNS / rows))
