"""The normal equations of equation (5), built and solved for many points at once.

For a camera with coefficients ``A..L`` and an image point ``(U, V)`` the
rows of equation (3) are ``a1 . X = b1``, ``a2 . X = b2``; a point seen by
several cameras is the least-squares solution of ``N X = r`` with
``N = sum_c (a1 a1^T + a2 a2^T)``, ``r = sum_c (a1 b1 + a2 b2)``. This module
holds the pieces :mod:`solver.intersection` (the intersection itself),
:mod:`solver.rays` (outlier rays) and :mod:`solver.uncertainty` (error
propagation) share: the input checks, ``N`` and ``r`` as one matrix product
of per-camera features, the closed-form 3 x 3 solve, and the projections.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera
from solver.errors import InputError

__all__ = ["check_inputs", "cofactors", "combine", "denominators", "feature_weights",
           "homogeneous_projection", "ray_features", "solve_symmetric"]


def check_inputs(cameras: Sequence[DLTCamera], image_points) -> tuple[np.ndarray, np.ndarray]:
    """Validate and return coefficients (C, 11) and image points (C, N, 2)."""
    cameras = list(cameras)
    for index, camera in enumerate(cameras):
        if not isinstance(camera, DLTCamera):
            raise InputError(
                f"intersect: camera {index + 1} is a {type(camera).__name__}, not a "
                "DLTCamera; build it with DLTCamera.from_coefficients."
            )
    uv = np.asarray(image_points, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[2] != 2:
        raise InputError(
            f"intersect: image_points must have shape (C, N, 2), got {uv.shape}."
        )
    if uv.shape[0] != len(cameras):
        raise InputError(
            f"intersect: image_points has {uv.shape[0]} cameras along axis 0 but "
            f"{len(cameras)} cameras were given; pass one (N, 2) block per camera."
        )
    if len(cameras) < 2:
        raise InputError(
            f"intersect: need at least 2 cameras, got {len(cameras)}."
        )
    if np.isinf(uv).any():
        raise InputError(
            "intersect: image_points contain inf; mark unseen points with NaN."
        )
    if any(camera.distortion is not None for camera in cameras):
        # Equation (5) holds for the DLT's ideal pixels: the lens comes off first.
        uv = np.stack([camera.ideal(points) for camera, points in zip(cameras, uv)])
    coefficients = np.stack([camera.coefficients for camera in cameras])
    return coefficients, uv


def feature_weights(coefficients: np.ndarray) -> np.ndarray:
    """Matrix taking per-camera features to the normal equations of eq. (5).

    With ``p = (A, B, C)``, ``q = (H, J, K)``, ``e = (E, F, G)`` the rows of
    eq. (3) are ``a1 = p - U e``, ``b1 = U - D``, ``a2 = q - V e``,
    ``b2 = V - L``, so one camera contributes

        a1 a1^T + a2 a2^T = (p p^T + q q^T) - U (p e^T + e p^T)
                            - V (q e^T + e q^T) + (U^2 + V^2) e e^T
        a1 b1 + a2 b2     = -(D p + L q) + U (p + D e) + V (q + L e)
                            - (U^2 + V^2) e,

    linear in the features ``(1, U, V, U^2 + V^2)``. Summing over cameras is
    then one matrix product of this (9, 4C) matrix with the (4C, N) features.

    Parameters
    ----------
    coefficients : ndarray of shape (C, 11)

    Returns
    -------
    ndarray of shape (9, 4 C)
        Rows ``N00, N01, N02, N11, N12, N22, r0, r1, r2``; column ``4 c + f``
        for camera ``c`` and feature ``f`` in ``(1, U, V, U^2 + V^2)``.
    """
    upper = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    blocks = []
    for a, b, c, d, e, f, g, h, j, k, l in coefficients:
        p = np.array([a, b, c])
        q = np.array([h, j, k])
        den = np.array([e, f, g])
        matrices = [
            np.outer(p, p) + np.outer(q, q),
            -(np.outer(p, den) + np.outer(den, p)),
            -(np.outer(q, den) + np.outer(den, q)),
            np.outer(den, den),
        ]
        vectors = [-(d * p + l * q), p + d * den, q + l * den, -den]
        block = np.empty((9, 4))
        for feature in range(4):
            block[:6, feature] = [matrices[feature][i, m] for i, m in upper]
            block[6:, feature] = vectors[feature]
        blocks.append(block)
    return np.stack(blocks, axis=1).reshape(9, -1)


def ray_features(uv: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Features ``w (1, U, V, U^2 + V^2)`` per camera, shape (4 C, n).

    Parameters
    ----------
    uv : ndarray of shape (C, n, 2)
        Pixels; may hold NaN where ``weight`` is 0.
    weight : ndarray of shape (C, n)
        Squared row scale, 0 where the camera did not see the point.
    """
    cameras, count = weight.shape
    seen = weight != 0.0
    u = np.where(seen, uv[:, :, 0], 0.0)
    v = np.where(seen, uv[:, :, 1], 0.0)
    features = np.empty((cameras, 4, count))
    features[:, 0] = weight
    np.multiply(u, weight, out=features[:, 1])
    np.multiply(v, weight, out=features[:, 2])
    features[:, 3] = u * features[:, 1]
    features[:, 3] += v * features[:, 2]
    return features.reshape(4 * cameras, count)


def combine(weights_matrix: np.ndarray, features: np.ndarray) -> np.ndarray:
    """``weights_matrix @ features`` without BLAS threads, shape (9, n).

    :func:`numpy.einsum` without ``optimize`` runs numpy's own loop; a BLAS
    product of these skinny matrices was slower on a shared machine, where
    BLAS threads compete for cores (docs/solver.md).
    """
    return np.einsum("kf,fn->kn", weights_matrix, features)


def cofactors(normal: np.ndarray):
    """Cofactors and determinant of the symmetric 3 x 3 matrices in ``normal``.

    Parameters
    ----------
    normal : ndarray of shape (>= 6, n)
        ``N00, N01, N02, N11, N12, N22`` per point first.

    Returns
    -------
    cofactors : tuple of 6 ndarray of shape (n,)
        ``C00, C01, C02, C11, C12, C22``: ``N^-1 = C / det``.
    det : ndarray of shape (n,)
    """
    n00, n01, n02, n11, n12, n22 = normal[:6]
    c00 = n11 * n22 - n12 * n12
    c01 = n02 * n12 - n01 * n22
    c02 = n01 * n12 - n02 * n11
    c11 = n00 * n22 - n02 * n02
    c12 = n01 * n02 - n00 * n12
    c22 = n00 * n11 - n01 * n01
    det = n00 * c00 + n01 * c01 + n02 * c02
    return (c00, c01, c02, c11, c12, c22), det


def solve_symmetric(normal: np.ndarray):
    """Solve the symmetric 3 x 3 systems ``N X = r`` by the adjugate.

    Parameters
    ----------
    normal : ndarray of shape (9, n)
        ``N00, N01, N02, N11, N12, N22, r0, r1, r2`` per point.

    Returns
    -------
    points : ndarray of shape (n, 3)
    conditioning : ndarray of shape (n,)
        ``27 det / trace^3``.
    """
    n00, n01, n02, n11, n12, n22, r0, r1, r2 = normal
    (c00, c01, c02, c11, c12, c22), det = cofactors(normal)
    trace = n00 + n11 + n22
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / det
        points = np.empty((det.shape[0], 3))
        points[:, 0] = (c00 * r0 + c01 * r1 + c02 * r2) * inv_det
        points[:, 1] = (c01 * r0 + c11 * r1 + c12 * r2) * inv_det
        points[:, 2] = (c02 * r0 + c12 * r1 + c22 * r2) * inv_det
        conditioning = 27.0 * det / (trace * trace * trace)
    return points, conditioning


def denominators(coefficients: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Denominator ``E x + F y + G z + 1`` of eq. (1), shape (C, N)."""
    return coefficients[:, 4:7] @ points.T + 1.0


def homogeneous_projection(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``P [x, y, z, 1]`` for every camera, shape (C, 3, n).

    Parameters
    ----------
    matrices : ndarray of shape (3 C, 4)
        The cameras' projection matrices stacked.
    points : ndarray of shape (n, 3)
    """
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    projected = np.empty((matrices.shape[0], points.shape[0]))
    for row, (a, b, c, d) in zip(projected, matrices):
        np.multiply(x, a, out=row)
        row += b * y
        row += c * z
        row += d
    return projected.reshape(matrices.shape[0] // 3, 3, -1)
