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
  V^2)`` (see :func:`feature_weights`), so the six distinct entries of the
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
from solver.normal_equations import (check_inputs, combine, feature_weights,
                                      homogeneous_projection, ray_features, solve_symmetric)
from solver.rays import DEFAULT_MIN_OUTLIER_PX, DEFAULT_SIGNIFICANCE, drop_outliers, noise_array

__all__ = ["Intersection", "intersect", "outlier_rays"]

logger = logging.getLogger(__name__)

#: Default lower limit of the conditioning ``27 det(N) / trace(N)^3``.
#: For two cameras of equal image scale whose rays meet at angle ``theta``
#: it is ``0.84 sin(theta)^2``: 1e-6 corresponds to theta ~ 0.06 degree.
DEFAULT_MIN_CONDITIONING = 1e-6

_WEIGHTINGS = ("equal", "reprojection")

#: Points per vectorised block in :func:`intersect` (temporaries stay in cache).
DEFAULT_BLOCK_SIZE = 8192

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
        outlier (:func:`outlier_rays`); such a camera is not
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
    points, conditioning = solve_symmetric(combine(weights_matrix, ray_features(uv, weight)))
    with np.errstate(divide="ignore", invalid="ignore"):
        projected = homogeneous_projection(matrices, points)
        if reweight:
            scale = 1.0 / projected[:, 2]
            scale[~np.isfinite(scale)] = 0.0
            weight *= scale * scale
            points, _ = solve_symmetric(combine(weights_matrix, ray_features(uv, weight)))
            projected = homogeneous_projection(matrices, points)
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
        dropped before the intersection (:func:`outlier_rays`);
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
    coefficients, uv = check_inputs(cameras, image_points)
    test = noise_px is not None and len(cameras) >= 3
    if test:

        variance = noise_array(noise_px, len(cameras), "intersect") ** 2
    weights_matrix = feature_weights(coefficients)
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


def outlier_rays(cameras: Sequence[DLTCamera], image_points, noise_px, *,
                 significance: float = DEFAULT_SIGNIFICANCE,
                 min_px: float = DEFAULT_MIN_OUTLIER_PX) -> np.ndarray:
    """Which rays disagree with the other cameras' (the test is in :mod:`solver.rays`).

    Parameters
    ----------
    cameras : sequence of C DLTCamera
    image_points : array_like of shape (C, N, 2)
        Measured pixels, NaN where a camera did not see the point.
    noise_px : float or array_like of shape (C,)
        Standard deviation of each measured pixel coordinate per camera, px.
    significance : float, optional
        Probability, per test, of dropping a ray that is right (0 < s < 1).
    min_px : float, optional
        Rays whose reprojection error against the others' point is below this
        many pixels are kept whatever the statistic says.

    Returns
    -------
    ndarray of shape (C, N), bool
        True for a ray to drop. Points seen by fewer than three cameras never
        have one; at least two rays of every point are kept. The same as
        ``intersect(cameras, image_points, noise_px=noise_px).dropped``,
        which also intersects without them.
    """
    return intersect(cameras, image_points, noise_px=noise_px, significance=significance,
                     min_outlier_px=min_px).dropped
