"""Many DLT fits at once: equation (2) over a batch of point sets.

:func:`solver.dlt.calibrate_dlt` calibrates one camera, with every check a
user's data needs. This module fits thousands of candidate cameras in one
numpy pass, for searches that try many assignments of image points to the
same object points (control-point identification, :mod:`tracker.identify`):

* :func:`fit_dlt_batch` -- the 11 coefficients per item by batched normal
  equations, with each used point's *deleted residual* (its residual under
  the fit without it) and whether the item is well conditioned;
* :func:`project_batch` -- equation (1) for every item's camera;
* :func:`right_handed` -- cheirality: the points in front of a right-handed
  camera (a mirror-image fit is not a camera).

Contract: pure math on arrays, no checks of user data, no exceptions for
degenerate items (they are flagged ``conditioned = False`` and solved as a
placeholder). Coordinates are whatever the caller normalised them to; the
gauge ``P[2, 3] = 1`` requires the object origin in front of every camera
and far from its principal plane, which holds when the object points are
centred on their centroid (Hartley normalisation, as the identification
does). The winner of a search is refitted by :func:`solver.dlt.calibrate_dlt`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from solver.dlt import MIN_CONTROL_POINTS

__all__ = ["COPLANAR_TOL", "DLTBatch", "fit_dlt_batch", "project_batch", "right_handed"]

#: Relative size below which object points are taken as coplanar: the
#: smallest over the largest scatter eigenvalue of an item's used points is
#: compared with its square.
COPLANAR_TOL = 0.05


class DLTBatch(NamedTuple):
    """The result of :func:`fit_dlt_batch` (unpacks as ``p, conditioned, deleted2``).

    Attributes
    ----------
    p : ndarray of shape (C, 3, 4)
        Projection matrices in the caller's coordinates, ``p[:, 2, 3] = 1``.
    conditioned : ndarray of shape (C,), bool
        False where fewer than 6 points are used or they are (nearly)
        coplanar in space; ``p`` of such an item is meaningless.
    deleted2 : ndarray of shape (C, M)
        Squared residual of each used point's two equations under the fit
        *without* it (its reprojection error times its depth ``p[2] . X``,
        which is near 1 with the gauge below), in the image coordinates'
        unit squared; NaN where the point is not used or the item has no
        redundant point (6 used, or not conditioned).
    """

    p: np.ndarray
    conditioned: np.ndarray
    deleted2: np.ndarray


def fit_dlt_batch(object_h: np.ndarray, image_points: np.ndarray,
                  use: np.ndarray) -> DLTBatch:
    """Fit one DLT per item to the used points, with deleted residuals.

    Parameters
    ----------
    object_h : ndarray of shape (M, 4)
        Homogeneous object points ``[x, y, z, 1]``, shared by every item,
        centred on their centroid (normalised units).
    image_points : ndarray of shape (C, M, 2)
        Image position of each object point in each item (normalised image
        units); any finite value where not used.
    use : ndarray of shape (C, M), bool
        Points each item's fit uses.

    Returns
    -------
    DLTBatch

    Notes
    -----
    Per item and used point ``j`` the thesis's two rows, with the unknowns
    ordered ``(A, B, C, D, H, J, K, L, E, F, G)``::

        [X_j 1  0   0  -u_j X_j] p = u_j
        [0   0  X_j 1  -v_j X_j] p = v_j

    solved by batched normal equations ``(D^T D) p = D^T b`` (11 x 11); a
    ridge of 1e-12 of the mean diagonal changes no real solution but keeps an
    exactly singular system (collinear image points) from raising. Fixing
    the denominator's constant at 1 is well posed because the origin (the
    object points' centroid) lies in front of the camera. The deleted
    residual of point ``j`` comes from the hat matrix without refitting:
    ``e_(j) = (I - H_jj)^-1 e_j``, ``H_jj = D_j (D^T D)^-1 D_j^T`` (2 x 2).
    One wrong pair among nine pulls an ordinary fit until its own residual
    looks like the others'; its deleted residual stays large.
    """
    c, m = use.shape
    uv = image_points
    weighted = object_h * use[..., None]
    design = np.zeros((c, m, 2, 11))
    design[:, :, 0, 0:4] = weighted
    design[:, :, 1, 4:8] = weighted
    design[:, :, 0, 8:11] = -uv[..., :1] * weighted[..., :3]
    design[:, :, 1, 8:11] = -uv[..., 1:] * weighted[..., :3]
    rhs = (uv * use[..., None]).reshape(c, 2 * m, 1)
    flat = design.reshape(c, 2 * m, 11)
    normal = np.swapaxes(flat, 1, 2) @ flat
    conditioned = _conditioned(object_h, use)
    normal[~conditioned] = np.eye(11)
    ridge = 1e-12 * np.trace(normal, axis1=1, axis2=2) / 11.0
    inverse = np.linalg.inv(normal + ridge[:, None, None] * np.eye(11))
    solution = inverse @ (np.swapaxes(flat, 1, 2) @ rhs)  # (C, 11, 1)
    p = np.concatenate([solution[..., 0], np.ones((c, 1))], axis=1).reshape(c, 3, 4)
    deleted2 = _deleted_residuals2(flat, inverse, rhs - flat @ solution, use, conditioned)
    return DLTBatch(p, conditioned, deleted2)


def _conditioned(object_h: np.ndarray, use: np.ndarray) -> np.ndarray:
    """(C,) bool: at least 6 used points, not coplanar in space.

    The object side decides (a 3 x 3 scatter per item is cheap): the
    smallest scatter eigenvalue must exceed ``COPLANAR_TOL**2`` of the largest.
    """
    count = use.sum(axis=1)
    mean = (object_h[:, :3] * use[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    centred = (object_h[None, :, :3] - mean[:, None]) * use[..., None]
    spread = np.linalg.eigvalsh(np.swapaxes(centred, 1, 2) @ centred)
    return (count >= MIN_CONTROL_POINTS) & (spread[:, 0] > COPLANAR_TOL**2 * spread[:, -1])


def _deleted_residuals2(flat: np.ndarray, inverse: np.ndarray, residual: np.ndarray,
                        use: np.ndarray, conditioned: np.ndarray) -> np.ndarray:
    """Squared deleted residuals (C, M) from the hat matrix's 2 x 2 diagonal blocks.

    Parameters
    ----------
    flat : ndarray of shape (C, 2M, 11)
        Design matrices.
    inverse : ndarray of shape (C, 11, 11)
        ``(D^T D)^-1`` per item.
    residual : ndarray of shape (C, 2M, 1)
        ``b - D p`` per item.
    use : ndarray of shape (C, M), bool
    conditioned : ndarray of shape (C,), bool
    """
    c, m = use.shape
    error = residual.reshape(c, m, 2)
    lever = (flat @ inverse).reshape(c, m, 2, 11)
    design = flat.reshape(c, m, 2, 11)
    a = 1.0 - np.sum(lever[:, :, 0] * design[:, :, 0], axis=2)
    b = -np.sum(lever[:, :, 0] * design[:, :, 1], axis=2)
    d = 1.0 - np.sum(lever[:, :, 1] * design[:, :, 1], axis=2)
    det = a * d - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        du = (d * error[..., 0] - b * error[..., 1]) / det
        dv = (a * error[..., 1] - b * error[..., 0]) / det
    deleted2 = du**2 + dv**2
    redundant = conditioned & (use.sum(axis=1) > MIN_CONTROL_POINTS)
    usable = use & redundant[:, None] & (det > 1e-9)
    return np.where(usable, deleted2, np.nan)


def project_batch(p: np.ndarray, object_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project homogeneous object points through a batch of cameras: equation (1).

    Parameters
    ----------
    p : ndarray of shape (C, 3, 4)
        Projection matrices.
    object_h : ndarray of shape (M, 4)
        Homogeneous object points, in the coordinates ``p`` was fitted in.

    Returns
    -------
    uv : ndarray of shape (C, M, 2)
        Image coordinates in ``p``'s image units (NaN where the depth is 0).
    depth : ndarray of shape (C, M)
        Third homogeneous coordinate (the denominator of equation (1)).
    """
    h = np.einsum("cij,mj->cmi", p, object_h)
    depth = h[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[..., :2] / depth[..., None]
    return uv, depth


def right_handed(p: np.ndarray, depth: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Cheirality: every used point in front of a right-handed camera.

    A real camera ``P = K [R | t]`` (positive focal lengths, ``v`` down,
    proper rotation) has ``det(P[:, :3]) * depth > 0`` for every point in
    front of it, whatever the scale sign of ``P``. A DLT fitted to the mirror
    image of the object points (which an affine map of them fits as well)
    has the opposite sign.

    Parameters
    ----------
    p : ndarray of shape (C, 3, 4)
    depth : ndarray of shape (C, M)
        From :func:`project_batch`.
    used : ndarray of shape (C, M), bool
        Points that must be in front.

    Returns
    -------
    ndarray of shape (C,), bool
    """
    det = np.linalg.det(p[:, :, :3])
    signed = det[:, None] * depth
    return np.all((signed > 0) | ~used, axis=1)
