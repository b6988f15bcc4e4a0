"""Validation of a calibration, as in thesis section VI.

Two tests from the thesis:

* **Leave-out control points** (Figure 13). Of the N control points only a
  subset is treated as *known*: every camera is calibrated from the known
  points alone, then all N points are intersected and compared with their
  known coordinates. The *radius of error* of a point is the 3D distance
  between computed and known position. The thesis ran several combinations
  with 6, 8 and 10 knowns; :func:`leave_out_combinations` runs all (or a
  seeded sample of) the combinations and summarises them.
* **Vector magnitudes** (Tables 7 and 8). The structure filmed at another
  place in the field of view is reconstructed; vectors from a local origin
  (control point #6) to every other point are compared by magnitude with the
  known vectors. The error of a vector is ``|computed magnitude - known
  magnitude|``, and the thesis's "mean radius of error" of a position is the
  mean of these errors over the vectors (origin excluded): 0.48 cm Fore,
  1.31 cm Aft, 0.39 cm High.

Lengths are in the structure's unit (cm for the default structure).
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass
from math import comb

import numpy as np

from solver.dlt import MIN_CONTROL_POINTS, calibrate_dlt
from solver.errors import CalibrationError, InputError
from solver.intersection import intersect

__all__ = [
    "LeaveOutResult",
    "LeaveOutSummary",
    "VectorMagnitudeResult",
    "leave_out_combinations",
    "leave_out_validation",
    "radius_of_error",
    "vector_magnitude_test",
]

logger = logging.getLogger(__name__)


def _points(array, name: str, count: int | None = None) -> np.ndarray:
    out = np.asarray(array, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 3 or (count is not None and out.shape[0] != count):
        expected = f"({count}, 3)" if count is not None else "(N, 3)"
        raise InputError(f"{name} must have shape {expected}, got {out.shape}.")
    return out


def radius_of_error(computed, known) -> np.ndarray:
    """3D distance between computed and known points.

    Parameters
    ----------
    computed : array_like of shape (N, 3)
        Reconstructed coordinates (structure unit), NaN where not computed.
    known : array_like of shape (N, 3)
        True coordinates.

    Returns
    -------
    ndarray of shape (N,)
        ``|computed - known|``, NaN where either is NaN.
    """
    computed = _points(computed, "radius_of_error: computed")
    known = _points(known, "radius_of_error: known", computed.shape[0])
    return np.linalg.norm(computed - known, axis=1)


def _known_mask(known, count: int) -> np.ndarray:
    """Turn a boolean mask or an index set into a boolean mask of length ``count``."""
    candidate = np.asarray(list(known) if isinstance(known, (set, frozenset)) else known)
    if candidate.dtype == bool:
        if candidate.shape != (count,):
            raise InputError(
                f"leave_out_validation: boolean known mask must have shape ({count},), "
                f"got {candidate.shape}."
            )
        return candidate.copy()
    if candidate.size and not np.issubdtype(candidate.dtype, np.integer):
        raise InputError(
            "leave_out_validation: known must be a boolean mask or integer indices, "
            f"got dtype {candidate.dtype}."
        )
    indices = candidate.astype(np.int64).ravel()
    if indices.size and (indices.min() < 0 or indices.max() >= count):
        raise InputError(
            f"leave_out_validation: known indices must be in 0..{count - 1}, "
            f"got {indices.min()}..{indices.max()}."
        )
    mask = np.zeros(count, dtype=bool)
    mask[indices] = True
    return mask


@dataclass(frozen=True, eq=False)
class LeaveOutResult:
    """One leave-out validation (:func:`leave_out_validation`).

    Parameters
    ----------
    known : ndarray of shape (N,), bool
        Which control points calibrated the cameras.
    cameras : tuple of DLTCamera
        One camera per view, calibrated from the known points only.
    points : ndarray of shape (N, 3)
        All control points intersected with those cameras (structure unit).
    radius : ndarray of shape (N,)
        Radius of error per point, NaN where a point could not be intersected.
    """

    known: np.ndarray
    cameras: tuple
    points: np.ndarray
    radius: np.ndarray

    @property
    def known_mean(self) -> float:
        """Mean radius of error of the known points."""
        return _nan_stat(np.nanmean, self.radius[self.known])

    @property
    def known_max(self) -> float:
        """Largest radius of error of the known points."""
        return _nan_stat(np.nanmax, self.radius[self.known])

    @property
    def unknown_mean(self) -> float:
        """Mean radius of error of the points treated as unknown (NaN if none)."""
        return _nan_stat(np.nanmean, self.radius[~self.known])

    @property
    def unknown_max(self) -> float:
        """Largest radius of error of the points treated as unknown (NaN if none)."""
        return _nan_stat(np.nanmax, self.radius[~self.known])


def _nan_stat(function, values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(function(values)) if values.size else float("nan")


def _check_views(cameras_image_points, object_points):
    views = np.asarray(cameras_image_points, dtype=np.float64)
    if views.ndim != 3 or views.shape[2] != 2:
        raise InputError(
            f"leave_out_validation: cameras_image_points must have shape (C, N, 2), "
            f"got {views.shape}."
        )
    if views.shape[0] < 2:
        raise InputError(
            f"leave_out_validation: need at least 2 cameras, got {views.shape[0]}."
        )
    obj = _points(object_points, "leave_out_validation: object_points", views.shape[1])
    return views, obj


def leave_out_validation(cameras_image_points, object_points, known) -> LeaveOutResult:
    """Calibrate from the known control points only and measure every point's error.

    Parameters
    ----------
    cameras_image_points : array_like of shape (C, N, 2)
        Measured pixels of the N control points in each of C >= 2 cameras,
        NaN where a camera did not see a point.
    object_points : array_like of shape (N, 3)
        Known coordinates of the control points (structure unit).
    known : array_like of bool, shape (N,), or sequence of int
        The control points used to calibrate (at least 6).

    Returns
    -------
    LeaveOutResult

    Raises
    ------
    InputError
        Shapes, a bad mask or indices.
    CalibrationError
        Fewer than 6 known points, or the known points cannot calibrate a
        camera (coplanar, too few seen by that camera, ...); the message names
        the camera.
    """
    views, obj = _check_views(cameras_image_points, object_points)
    mask = _known_mask(known, obj.shape[0])
    if mask.sum() < MIN_CONTROL_POINTS:
        raise CalibrationError(
            f"leave_out_validation: {int(mask.sum())} known points, need at least "
            f"{MIN_CONTROL_POINTS} to calibrate."
        )
    cameras = []
    for index, uv in enumerate(views):
        try:
            cameras.append(calibrate_dlt(obj[mask], uv[mask]))
        except CalibrationError as error:
            raise CalibrationError(f"camera {index + 1}: {error}") from error
    points = intersect(cameras, views).points
    mask.setflags(write=False)
    radius = radius_of_error(points, obj)
    points.setflags(write=False)
    radius.setflags(write=False)
    return LeaveOutResult(known=mask, cameras=tuple(cameras), points=points,
                          radius=radius)


@dataclass(frozen=True, eq=False)
class LeaveOutSummary:
    """Many leave-out validations with the same number of knowns (Figure 13).

    Parameters
    ----------
    n_known : int
        Known control points per combination.
    combinations : ndarray of shape (K, n_known), int
        0-based indices of the known points of each combination run.
    known_mean, known_max, unknown_mean, unknown_max : ndarray of shape (K,)
        Radius-of-error statistics per combination (structure unit); NaN for a
        combination whose known points could not calibrate a camera.
    """

    n_known: int
    combinations: np.ndarray
    known_mean: np.ndarray
    known_max: np.ndarray
    unknown_mean: np.ndarray
    unknown_max: np.ndarray

    @property
    def failed(self) -> int:
        """Number of combinations that could not be calibrated."""
        return int(np.isnan(self.known_mean).sum())

    @property
    def worst(self) -> np.ndarray:
        """ndarray of shape (n_known,): the known set with the largest unknown error."""
        return self.combinations[int(np.nanargmax(self.unknown_max))]

    def summary(self) -> dict:
        """Mean and worst figures over all combinations that calibrated.

        Returns
        -------
        dict
            ``n_known``, ``combinations`` (count), ``failed``, and the mean
            and maximum over combinations of ``known_mean``, ``known_max``,
            ``unknown_mean``, ``unknown_max``.
        """
        out = {"n_known": self.n_known, "combinations": int(self.combinations.shape[0]),
               "failed": self.failed}
        for name in ("known_mean", "known_max", "unknown_mean", "unknown_max"):
            values = getattr(self, name)
            out[f"{name}_mean"] = _nan_stat(np.nanmean, values)
            out[f"{name}_max"] = _nan_stat(np.nanmax, values)
        return out


def leave_out_combinations(cameras_image_points, object_points, n_known: int, *,
                           max_combinations: int | None = None,
                           seed: int = 0) -> LeaveOutSummary:
    """Run :func:`leave_out_validation` for many choices of ``n_known`` known points.

    Parameters
    ----------
    cameras_image_points : array_like of shape (C, N, 2)
        Measured pixels of the N control points, NaN where unseen.
    object_points : array_like of shape (N, 3)
        Known coordinates (structure unit).
    n_known : int
        Points used to calibrate in each combination, 6 <= n_known <= N.
    max_combinations : int, optional
        If given and smaller than ``comb(N, n_known)``, a random sample of that
        many distinct combinations (seeded by ``seed``); otherwise all of them
        in lexicographic order.
    seed : int, optional
        Seed of the sample.

    Returns
    -------
    LeaveOutSummary
        Combinations whose known points cannot calibrate a camera (e.g.
        coplanar) are kept with NaN statistics and counted in ``failed``.
    """
    views, obj = _check_views(cameras_image_points, object_points)
    count = obj.shape[0]
    if not isinstance(n_known, (int, np.integer)) or not MIN_CONTROL_POINTS <= n_known <= count:
        raise InputError(
            f"leave_out_combinations: n_known must be an integer in "
            f"{MIN_CONTROL_POINTS}..{count}, got {n_known!r}."
        )
    total = comb(count, int(n_known))
    if max_combinations is not None and max_combinations < total:
        if max_combinations < 1:
            raise InputError(
                f"leave_out_combinations: max_combinations must be >= 1, got {max_combinations}."
            )
        rng = np.random.default_rng(seed)
        chosen: set[tuple[int, ...]] = set()
        while len(chosen) < max_combinations:
            chosen.add(tuple(sorted(rng.choice(count, size=n_known, replace=False).tolist())))
        combinations = np.array(sorted(chosen), dtype=np.int64)
    else:
        combinations = np.array(list(itertools.combinations(range(count), int(n_known))),
                                dtype=np.int64)
    stats = np.full((combinations.shape[0], 4), np.nan)
    for row, known in enumerate(combinations):
        try:
            result = leave_out_validation(views, obj, known)
        except CalibrationError as error:
            logger.debug("leave_out_combinations: %s skipped: %s", known.tolist(), error)
            continue
        stats[row] = (result.known_mean, result.known_max, result.unknown_mean,
                      result.unknown_max)
    combinations.setflags(write=False)
    columns = []
    for column in stats.T:
        column = column.copy()
        column.setflags(write=False)
        columns.append(column)
    return LeaveOutSummary(int(n_known), combinations, *columns)


@dataclass(frozen=True, eq=False)
class VectorMagnitudeResult:
    """The vector-magnitude test of Tables 7 and 8.

    Parameters
    ----------
    origin_index : int
        0-based index of the local origin (CP6 of the thesis: 5).
    vectors : ndarray of shape (N, 3)
        Computed vectors ``points - points[origin_index]`` (Table 7).
    computed_magnitude : ndarray of shape (N,)
        Their lengths (Table 8 "computed").
    known_magnitude : ndarray of shape (N,)
        Lengths of ``known_points - known_points[origin_index]`` (Table 8
        "known", Table 3 magnitudes).
    error : ndarray of shape (N,)
        ``|computed_magnitude - known_magnitude|`` (Table 8 "error"), NaN at
        the origin and where a point is missing.
    """

    origin_index: int
    vectors: np.ndarray
    computed_magnitude: np.ndarray
    known_magnitude: np.ndarray
    error: np.ndarray

    @property
    def mean_radius_of_error(self) -> float:
        """Mean of ``error`` over the vectors (origin excluded), structure unit."""
        return _nan_stat(np.nanmean, self.error)

    @property
    def max_error(self) -> float:
        """Largest vector-magnitude error."""
        return _nan_stat(np.nanmax, self.error)


def vector_magnitude_test(points, known_points, origin_index: int, *,
                          known_magnitude=None) -> VectorMagnitudeResult:
    """Compare vector magnitudes from a local origin with the known ones.

    Parameters
    ----------
    points : array_like of shape (N, 3)
        Reconstructed control points at some position in the field of view,
        in any frame (magnitudes do not depend on it), NaN where missing.
    known_points : array_like of shape (N, 3)
        The structure's known coordinates (e.g. Table 3).
    origin_index : int
        0-based index of the local origin (the thesis's CP6: 5).
    known_magnitude : array_like of shape (N,), optional
        Known vector lengths to use instead of those of ``known_points`` (e.g.
        the magnitudes printed in Table 3, which the thesis computed from
        unrounded coordinates).

    Returns
    -------
    VectorMagnitudeResult

    Raises
    ------
    InputError
        Shapes, a bad index, or a missing origin point.
    """
    computed = _points(points, "vector_magnitude_test: points")
    known = _points(known_points, "vector_magnitude_test: known_points", computed.shape[0])
    if (not isinstance(origin_index, (int, np.integer)) or isinstance(origin_index, bool)
            or not 0 <= origin_index < computed.shape[0]):
        raise InputError(
            f"vector_magnitude_test: origin_index must be in 0..{computed.shape[0] - 1}, "
            f"got {origin_index!r}."
        )
    if not (np.isfinite(computed[origin_index]).all() and np.isfinite(known[origin_index]).all()):
        raise InputError(
            f"vector_magnitude_test: the origin point {origin_index} must be finite in "
            "both point sets."
        )
    vectors = computed - computed[origin_index]
    computed_magnitude = np.linalg.norm(vectors, axis=1)
    if known_magnitude is None:
        known_magnitude = np.linalg.norm(known - known[origin_index], axis=1)
    else:
        known_magnitude = np.array(known_magnitude, dtype=np.float64)
        if known_magnitude.shape != (computed.shape[0],):
            raise InputError(
                f"vector_magnitude_test: known_magnitude must have shape "
                f"({computed.shape[0]},), got {known_magnitude.shape}."
            )
    error = np.abs(computed_magnitude - known_magnitude)
    error[origin_index] = np.nan
    for array in (vectors, computed_magnitude, known_magnitude, error):
        array.setflags(write=False)
    return VectorMagnitudeResult(int(origin_index), vectors, computed_magnitude,
                                 known_magnitude, error)
