"""Intersection of rays from two or more DLT cameras: equation (5), batched.

For a camera with coefficients ``A..L`` and a measured image point ``(U, V)``,
equation (3) of the thesis gives two linear equations in the unknown object
point ``X = (x, y, z)``::

    a1 . X = b1,   a1 = (A - E U, B - F U, C - G U),   b1 = U - D
    a2 . X = b2,   a2 = (H - E V, J - F V, K - G V),   b2 = V - L

Stacking them for every camera that saw the point is equation (5); its least
squares solution solves the 3 x 3 normal equations ``N X = r`` with
``N = sum_c (a1 a1^T + a2 a2^T)`` and ``r = sum_c (a1 b1 + a2 b2)``.

All points are solved at once, with no Python loop over points:

* ``N`` and ``r`` are linear in the per-camera features ``(1, U, V, U^2 +
  V^2)`` (see :func:`_feature_weights`), so the six distinct entries of the
  symmetric ``N`` and the three of ``r`` for every point are one product of a
  (9, 4C) matrix with the (4C, N) features; a camera that did not see a point
  contributes zero features.
* ``N X = r`` is solved in closed form by the adjugate (Cramer's rule), about
  4 times faster than :func:`numpy.linalg.solve` on the stack of 3 x 3
  systems (measured in ``benchmarks/bench_intersect.py``, docs/solver.md).
* The work runs over blocks of :data:`DEFAULT_BLOCK_SIZE` points so that the
  temporaries stay in the CPU cache; the result does not depend on the block
  size.

Row weights. The residual of a row is ``a1 . X - b1 = w (u(X) - U)`` with
``w = E x + F y + G z + 1`` the denominator of equation (1), so equal row
weights (the thesis's choice, ``weighting="equal"``) minimise image error
multiplied by ``w``. Because the coefficients are scaled so that ``w = 1`` at
the structure origin, ``w`` is the ratio of the point's depth to the origin's
depth along that camera's axis, close to 1 inside the control volume: equal
weights then nearly minimise the image-space error. ``weighting="reprojection"``
divides each row by ``w`` evaluated at the equal-weight solution and solves
again (one step of iteratively reweighted least squares), making it an
image-space (pixel) least squares to first order; it costs a second solve.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera
from solver.errors import InputError

__all__ = ["Intersection", "intersect"]

logger = logging.getLogger(__name__)

#: Default lower limit of the conditioning ``27 det(N) / trace(N)^3``.
#: For two cameras of equal image scale whose rays meet at angle ``theta``
#: it is ``0.84 sin(theta)^2``: 1e-6 corresponds to theta ~ 0.06 degree.
DEFAULT_MIN_CONDITIONING = 1e-6

_WEIGHTINGS = ("equal", "reprojection")

#: Points per vectorised block in :func:`intersect` (temporaries stay in cache).
DEFAULT_BLOCK_SIZE = 8192

#: Probability that the outlier test drops a right ray (chi-square, 2 dof;
#: :func:`solver.rays.outlier_rays`).
DEFAULT_SIGNIFICANCE = 1e-4

#: A ray closer than this to the other cameras' point (pixels) is never dropped.
DEFAULT_MIN_OUTLIER_PX = 1.0


def _readonly(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array`` (the caller's array keeps its flags)."""
    out = np.asarray(array).view()
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Intersection:
    """The 3D points computed by :func:`intersect`.

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Object coordinates (structure frame and unit). NaN where fewer than
        two cameras saw the point or where the rays are (nearly) parallel.
    residual : ndarray of shape (N,)
        RMS reprojection error in pixels over the cameras that saw the point:
        ``sqrt(mean_c |project(c, X) - (U, V)_c|^2)``. NaN where ``points``
        is NaN.
    n_cameras : ndarray of shape (N,), int
        How many cameras saw the point (finite ``u`` and ``v``).
    ill_conditioned : ndarray of shape (N,), bool
        True where at least two cameras saw the point but the normal
        equations were too close to singular (near-parallel rays, a camera
        centre on the point's ray...). Those points are NaN. A NaN point is
        therefore explained by ``n_cameras < 2`` or by ``ill_conditioned``.
    conditioning : ndarray of shape (N,)
        ``27 det(N) / trace(N)^3`` of the normal matrix, in [0, 1] (1 for
        isotropic rays). NaN where ``n_cameras < 2``.
    dropped : ndarray of shape (C, N), bool
        True for a camera that saw the point but whose ray was dropped as an
        outlier (:func:`solver.rays.outlier_rays`); such a camera is not
        counted in ``n_cameras`` nor in ``residual``. Shape (0, N) when built
        without it.
    """

    points: np.ndarray
    residual: np.ndarray
    n_cameras: np.ndarray
    ill_conditioned: np.ndarray = field(default=None)
    conditioning: np.ndarray = field(default=None)
    dropped: np.ndarray = field(default=None)

    def __post_init__(self) -> None:
        n = np.asarray(self.points).shape[0]
        if self.dropped is None:
            object.__setattr__(self, "dropped", np.zeros((0, n), dtype=bool))
        if self.ill_conditioned is None:
            object.__setattr__(self, "ill_conditioned", np.zeros(n, dtype=bool))
        if self.conditioning is None:
            object.__setattr__(self, "conditioning", np.full(n, np.nan))
        for name in ("points", "residual", "n_cameras", "ill_conditioned",
                     "conditioning", "dropped"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))


def _check_inputs(cameras: Sequence[DLTCamera], image_points) -> tuple[np.ndarray, np.ndarray]:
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


def _feature_weights(coefficients: np.ndarray) -> np.ndarray:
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


def _features(uv: np.ndarray, weight: np.ndarray) -> np.ndarray:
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


def _combine(weights_matrix: np.ndarray, features: np.ndarray) -> np.ndarray:
    """``weights_matrix @ features`` without BLAS threads, shape (9, n).

    :func:`numpy.einsum` without ``optimize`` runs numpy's own loop; a BLAS
    product of these skinny matrices was slower on a shared machine, where
    BLAS threads compete for cores (docs/solver.md).
    """
    return np.einsum("kf,fn->kn", weights_matrix, features)


def _cofactors(normal: np.ndarray):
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


def _solve_symmetric(normal: np.ndarray):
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
    (c00, c01, c02, c11, c12, c22), det = _cofactors(normal)
    trace = n00 + n11 + n22
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / det
        points = np.empty((det.shape[0], 3))
        points[:, 0] = (c00 * r0 + c01 * r1 + c02 * r2) * inv_det
        points[:, 1] = (c01 * r0 + c11 * r1 + c12 * r2) * inv_det
        points[:, 2] = (c02 * r0 + c12 * r1 + c22 * r2) * inv_det
        conditioning = 27.0 * det / (trace * trace * trace)
    return points, conditioning


def _denominators(coefficients: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Denominator ``E x + F y + G z + 1`` of eq. (1), shape (C, N)."""
    return coefficients[:, 4:7] @ points.T + 1.0


def _homogeneous_projection(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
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


def _intersect_block(weights_matrix, matrices, uv, seen, reweight, inverse_variance=None):
    """Solve one block of points; see :func:`intersect`.

    Parameters
    ----------
    inverse_variance : ndarray of shape (C, 1), optional
        ``1 / sigma_c^2`` per camera, px^-2: with it, the last result is
        the chi-square of the rays as well.

    Returns
    -------
    points : ndarray of shape (n, 3)
    conditioning : ndarray of shape (n,)
    residual_sq : ndarray of shape (n,)
        Sum over seen cameras of the squared pixel distances.
    chi2 : ndarray of shape (n,) or None
        ``sum_c |e_c|^2 / sigma_c^2`` over the seen cameras.
    """
    weight = seen.astype(np.float64)
    points, conditioning = _solve_symmetric(_combine(weights_matrix, _features(uv, weight)))
    with np.errstate(divide="ignore", invalid="ignore"):
        projected = _homogeneous_projection(matrices, points)
        if reweight:
            scale = 1.0 / projected[:, 2]
            scale[~np.isfinite(scale)] = 0.0
            weight *= scale * scale
            points, _ = _solve_symmetric(_combine(weights_matrix, _features(uv, weight)))
            projected = _homogeneous_projection(matrices, points)
        inverse = 1.0 / projected[:, 2]
        du = projected[:, 0] * inverse - uv[:, :, 0]
        dv = projected[:, 1] * inverse - uv[:, :, 1]
        squared = np.where(seen, du * du + dv * dv, 0.0)
        chi2 = None if inverse_variance is None else (squared * inverse_variance).sum(axis=0)
    return points, conditioning, squared.sum(axis=0), chi2


def _intersect_all(weights_matrix, matrices, uv, seen, reweight, block_size,
                   inverse_variance=None):
    """:func:`_intersect_block` over blocks of ``block_size`` points; the same results, (N, ...)."""
    count = uv.shape[1]
    points = np.empty((count, 3))
    conditioning = np.empty(count)
    squared = np.empty(count)
    chi2 = None if inverse_variance is None else np.empty(count)
    for start in range(0, count, block_size):
        block = slice(start, start + block_size)
        points[block], conditioning[block], squared[block], block_chi2 = _intersect_block(
            weights_matrix, matrices, uv[:, block], seen[:, block], reweight, inverse_variance)
        if chi2 is not None:
            chi2[block] = block_chi2
    return points, conditioning, squared, chi2


def intersect(cameras: Sequence[DLTCamera], image_points, *,
              weighting: str = "equal",
              min_conditioning: float = DEFAULT_MIN_CONDITIONING,
              block_size: int = DEFAULT_BLOCK_SIZE,
              noise_px=None, significance: float = DEFAULT_SIGNIFICANCE,
              min_outlier_px: float = DEFAULT_MIN_OUTLIER_PX) -> Intersection:
    """Intersect the rays of two or more cameras: equation (5), all points at once.

    Parameters
    ----------
    cameras : sequence of C DLTCamera, C >= 2
    image_points : array_like of shape (C, N, 2)
        Pixel coordinates ``(u, v)`` of N points in every camera (SPEC.md
        section 2 convention), NaN where a camera did not see a point. The
        points of one column ``n`` must be the same object point at the same
        time (time-matched).
    weighting : {"equal", "reprojection"}, optional
        ``"equal"`` (default, the thesis): every row of eq. (5) weighs the
        same. ``"reprojection"``: rows divided by the denominator of eq. (1)
        at the first solution, then solved again, approximating an
        image-space least squares (see the module notes).
    min_conditioning : float, optional
        Points whose normal matrix has ``27 det / trace^3`` below this are
        returned as NaN and flagged ``ill_conditioned``.
    block_size : int, optional
        Points solved per vectorised block (a performance knob only: blocks
        keep the temporaries in cache; results do not depend on it).
    noise_px : float or array_like of shape (C,), optional
        Pixel noise per camera (standard deviation of one coordinate, px).
        Given, and with three or more cameras, the rays of every point seen
        by at least three are tested against the others and the outliers
        dropped before the intersection (:func:`solver.rays.outlier_rays`);
        without it every ray is used.
    significance : float, optional
        Probability that the test drops a right ray.
    min_outlier_px : float, optional
        Rays closer than this to the other cameras' point are never dropped.

    Returns
    -------
    Intersection
        ``points`` (N, 3) in object units, ``residual`` (N,) RMS px,
        ``n_cameras`` (N,) int (rays used), ``ill_conditioned`` (N,) bool,
        ``conditioning`` (N,), ``dropped`` (C, N) bool.

    Raises
    ------
    InputError
        Fewer than 2 cameras, shapes that do not match, inf in the input, an
        unknown ``weighting``.

    Notes
    -----
    A point seen by fewer than two cameras, or whose system is
    ill-conditioned, is NaN in ``points`` and ``residual``; no exception is
    raised for it, because in a trial this happens every time a target is
    hidden. ``n_cameras`` and ``ill_conditioned`` tell which of the two.
    """
    if weighting not in _WEIGHTINGS:
        raise InputError(
            f"intersect: weighting must be one of {_WEIGHTINGS}, got {weighting!r}."
        )
    if not (isinstance(block_size, (int, np.integer)) and block_size > 0):
        raise InputError(
            f"intersect: block_size must be a positive integer, got {block_size!r}."
        )
    coefficients, uv = _check_inputs(cameras, image_points)
    test = noise_px is not None and len(cameras) >= 3
    if test:
        from solver.rays import drop_outliers, noise_array  # solver.rays builds on this module

        variance = noise_array(noise_px, len(cameras), "intersect") ** 2
    weights_matrix = _feature_weights(coefficients)
    matrices = np.concatenate([camera.matrix for camera in cameras])   # (3C, 4)
    seen = np.isfinite(uv[:, :, 0]) & np.isfinite(uv[:, :, 1])
    reweight = weighting == "reprojection"
    points, conditioning, squared, chi2 = _intersect_all(
        weights_matrix, matrices, uv, seen, reweight, block_size,
        1.0 / variance[:, None] if test else None)
    dropped = np.zeros(seen.shape, dtype=bool)
    if test:
        dropped = drop_outliers(coefficients, uv, seen, chi2, variance, significance=significance,
                                min_px=min_outlier_px, block_size=block_size)
        redo = np.flatnonzero(dropped.any(axis=0))
        if redo.size:
            seen = seen & ~dropped
            points[redo], conditioning[redo], squared[redo], _ = _intersect_all(
                weights_matrix, matrices, np.where(seen[:, redo, None], uv[:, redo], np.nan),
                seen[:, redo], reweight, block_size)
    n_cameras = seen.sum(axis=0)

    enough = n_cameras >= 2
    good = conditioning >= min_conditioning
    ill = enough & ~good
    valid = enough & good & np.isfinite(points).all(axis=1)
    points[~valid] = np.nan
    conditioning = np.where(enough, conditioning, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        residual = np.sqrt(squared / n_cameras)
    residual[~valid] = np.nan
    if ill.any():
        logger.debug("intersect: %d of %d points ill-conditioned", int(ill.sum()),
                     ill.size)
    return Intersection(points=points, residual=residual,
                        n_cameras=n_cameras.astype(np.int64), ill_conditioned=ill,
                        conditioning=conditioning, dropped=dropped)
