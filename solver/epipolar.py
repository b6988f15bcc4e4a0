"""Epipolar geometry of two DLT cameras: where a pixel of one camera can be in another.

A pixel ``x`` of camera 1 is the image of every point on its ray; camera 2
sees that ray as a line, the epipolar line ``l₂ = F x`` with the fundamental
matrix built from the two 3 × 4 DLT matrices (Hartley & Zisserman,
*Multiple View Geometry*, 2nd ed., eq. 9.1)::

    F = [e₂]ₓ P₂ P₁⁺,   e₂ = P₂ C₁

where ``C₁`` is camera 1's centre (the null vector of ``P₁``), ``P₁⁺`` its
pseudo-inverse and ``[e₂]ₓ`` the cross-product matrix of the epipole. Pixel
coordinates follow SPEC §2; lines are ``a u + b v + c = 0`` scaled so that
``a² + b² = 1``, which makes ``a u + b v + c`` a signed distance in pixels.
"""

from __future__ import annotations

import numpy as np

from solver.dlt import DLTCamera
from solver.errors import InputError

__all__ = ["fundamental_matrix", "epipolar_line", "distance_to_line"]


def _cross_matrix(vector: np.ndarray) -> np.ndarray:
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def fundamental_matrix(first: DLTCamera, second: DLTCamera) -> np.ndarray:
    """The fundamental matrix mapping pixels of ``first`` to lines in ``second``.

    Parameters
    ----------
    first, second : DLTCamera

    Returns
    -------
    ndarray of shape (3, 3)
        ``F`` with ``x₂ᵀ F x₁ = 0`` for homogeneous pixels ``x₁ = (u₁, v₁, 1)``
        and ``x₂`` of one object point; scaled to unit Frobenius norm.

    Raises
    ------
    InputError
        If the cameras share their centre (no baseline: no epipolar line).
    """
    p1, p2 = first.matrix, second.matrix
    centre = np.append(first.centre, 1.0)
    epipole = p2 @ centre
    f = _cross_matrix(epipole) @ p2 @ np.linalg.pinv(p1)
    norm = np.linalg.norm(f)
    if not np.isfinite(norm) or norm < 1e-12 * np.linalg.norm(p2) * np.linalg.norm(np.linalg.pinv(p1)):
        raise InputError("fundamental_matrix: the two cameras share their centre; they have no epipolar geometry")
    return f / norm


def epipolar_line(first: DLTCamera, uv, second: DLTCamera) -> np.ndarray:
    """The line in ``second`` on which the object seen at pixel(s) ``uv`` of ``first`` must lie.

    Parameters
    ----------
    first : DLTCamera
    uv : array_like of shape (..., 2)
        Pixels of ``first``.
    second : DLTCamera

    Returns
    -------
    ndarray of shape (..., 3)
        ``(a, b, c)`` with ``a u + b v + c = 0`` in ``second``'s pixels and
        ``a² + b² = 1``; NaN where ``uv`` has a NaN.
    """
    points = np.asarray(uv, dtype=np.float64)
    if points.ndim == 0 or points.shape[-1] != 2:
        raise InputError(f"epipolar_line: uv must have shape (..., 2), got {points.shape}")
    homogeneous = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1)
    lines = homogeneous @ fundamental_matrix(first, second).T
    with np.errstate(invalid="ignore", divide="ignore"):
        lines = lines / np.linalg.norm(lines[..., :2], axis=-1, keepdims=True)
    lines[~np.isfinite(lines).all(axis=-1)] = np.nan
    return lines


def distance_to_line(lines, uv) -> np.ndarray:
    """Signed distance (pixels) of pixels ``uv (..., 2)`` to lines ``(..., 3)`` of :func:`epipolar_line`."""
    lines = np.asarray(lines, dtype=np.float64)
    points = np.asarray(uv, dtype=np.float64)
    return lines[..., 0] * points[..., 0] + lines[..., 1] * points[..., 1] + lines[..., 2]
