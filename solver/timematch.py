"""Time matching (the thesis's TMAT01): one camera's observations onto a common base.

Each camera films at its own rate and phase, so a target's image coordinates
exist only at that camera's frame times. Before rays can be intersected every
camera's coordinates must be known at the same instants. TMAT01 did this by
"a linear interpolation between the nearest observed coordinate value on
either side of the desired time" (thesis, Processing, Phase 2). This module
keeps that method (``method="linear"``) and adds a piecewise cubic spline
(``method="cubic"``) that follows accelerating targets much more closely.

Rules that hold for both methods:

- Observations may come unsorted, irregularly spaced, with NaN values (the
  target was not seen) and with NaN times (the frame has no time); NaN rows
  are not observations.
- Times are one per row (every column observed at the frame's time: a
  global shutter) or one per row and column (each observation at its own
  time: a rolling shutter exposes each image row at its own instant, so a
  target's time depends on where it is in the image).
- Several observations at exactly the same time are averaged.
- A *gap* is the time between two consecutive valid observations. A gap longer
  than ``max_gap`` is never bridged: base samples inside it stay NaN. The
  valid observations between such gaps form a *run*.
- Nothing is extrapolated: base samples before a run's first or after its
  last observation are NaN (a base sample exactly at an observation takes that
  observation's value).
- ``"cubic"`` fits one :class:`scipy.interpolate.CubicSpline` (not-a-knot
  ends) per run; a run with fewer than :data:`MIN_CUBIC_RUN` observations falls
  back to linear interpolation.

Columns whose values are missing at the same observations and observed at
the same times (typically ``u`` and ``v`` of one target) are solved together
in one batched evaluation; the only Python loops are over distinct
missing-value and time patterns and over runs.
"""

from __future__ import annotations

import logging

import numpy as np

from solver.errors import InputError

__all__ = ["time_match", "common_time_base", "MIN_CUBIC_RUN", "DEFAULT_GAP_FACTOR"]

logger = logging.getLogger(__name__)

MIN_CUBIC_RUN = 4
"""Fewest observations in a run for which ``method="cubic"`` fits a spline."""

DEFAULT_GAP_FACTOR = 2.5
"""With ``max_gap=None`` the longest bridged gap is this times the median
interval between consecutive valid observations: one missing frame is bridged,
two consecutive missing frames are not."""

_METHODS = ("linear", "cubic")


def common_time_base(start: float, stop: float, step: float, *, aligned: bool = False) -> np.ndarray:
    """Evenly spaced base times from `start` to `stop`, free of float drift.

    Every time is computed as an integer multiple of `step` (never by adding
    `step` repeatedly), so the 10 000th sample is as exact as the first.

    Parameters
    ----------
    start, stop : float
        First and last admissible time, s on the timing-light clock; ``stop`` is
        included when it falls on the grid (to within 1e-9 of a step).
    step : float
        Interval between base samples, s (> 0).
    aligned : bool, optional
        If False (default) the base is ``start + k * step``, k = 0, 1, ....
        If True the base is the clock grid ``k * step`` for every integer k with
        ``start <= k * step <= stop`` (e.g. 1.58, 1.59, ... for a 0.01 s step),
        so that bases built for different trials or cameras coincide.

    Returns
    -------
    ndarray of shape (T,)
        Base times, s, increasing. Empty when no grid point lies in the range.

    Raises
    ------
    InputError
        If a value is not finite, `step` is not positive or `stop` < `start`.
    """
    values = np.array([start, stop, step], dtype=float)
    if not np.all(np.isfinite(values)):
        raise InputError(f"common_time_base: start, stop and step must be finite, got {start!r}, {stop!r}, {step!r}")
    if step <= 0:
        raise InputError(f"common_time_base: step must be > 0 s, got {step!r}; pass the base interval in seconds")
    if stop < start:
        raise InputError(f"common_time_base: stop {stop!r} s is before start {start!r} s; swap them")
    tolerance = 1e-9
    if aligned:
        first = int(np.ceil(start / step - tolerance))
        last = int(np.floor(stop / step + tolerance))
        return np.arange(first, last + 1, dtype=float) * step
    count = int(np.floor((stop - start) / step + tolerance)) + 1
    return start + np.arange(count, dtype=float) * step


def time_match(
    times: np.ndarray,
    values: np.ndarray,
    base_times: np.ndarray,
    *,
    method: str = "linear",
    max_gap: float | None = None,
) -> np.ndarray:
    """Resample one camera's time-stamped observations onto common base times.

    Parameters
    ----------
    times : ndarray of shape (M,) or (M, K)
        Observation times, s on the timing-light clock, in any order: one per
        row, or one per row and column (same shape as `values`, each column's
        observations at their own times). NaN marks an untimed observation
        (ignored); infinite times are an error.
    values : ndarray of shape (M, K) or (M,)
        Observed values at those times (e.g. ``u, v`` pixel coordinates of one or
        more targets), NaN where the target was not seen. Columns are matched
        independently but batched when their NaN patterns coincide.
    base_times : ndarray of shape (T,)
        Times to resample at, s (finite, any order); see :func:`common_time_base`.
    method : {"linear", "cubic"}, optional
        ``"linear"``: TMAT01's interpolation between the nearest valid observation
        on either side. ``"cubic"``: a not-a-knot cubic spline per run, exact for
        cubic motion and fourth-order accurate for smooth motion, so much closer
        than linear when the target accelerates; runs shorter than
        :data:`MIN_CUBIC_RUN` fall back to linear.
    max_gap : float or None, optional
        Longest interval between two consecutive valid observations that may be
        bridged, s (> 0). ``None``: :data:`DEFAULT_GAP_FACTOR` times the median
        interval of that column's valid observations.

    Returns
    -------
    ndarray of shape (T, K) or (T,)
        Values at the base times (same trailing shape as `values`), NaN outside
        the data, inside gaps longer than `max_gap`, and where a column has no
        observation.

    Raises
    ------
    InputError
        On wrong shapes, infinite times or values, non-finite base times, an
        unknown method or a non-positive `max_gap`.

    Notes
    -----
    For base time ``t`` between valid observations ``(t0, y0)`` and ``(t1, y1)``
    with ``t1 - t0 <= max_gap`` the linear value is
    ``y0 + (t - t0) / (t1 - t0) * (y1 - y0)``. The cubic method uses the same
    runs and the same NaN rules, and only differs inside runs of at least
    :data:`MIN_CUBIC_RUN` observations.
    """
    times_arr, values_2d, base, squeeze = _check_inputs(times, values, base_times, method, max_gap)
    out = np.full((base.shape[0], values_2d.shape[1]), np.nan)
    per_column = times_arr.ndim == 2
    times_2d = times_arr if per_column else times_arr[:, None]
    valid = np.isfinite(values_2d) & ~np.isnan(times_2d)
    for columns in _same_rows(valid, times_arr if per_column else None):
        rows = valid[:, columns[0]]
        if not rows.any():
            continue
        column_times = times_arr[rows, columns[0]] if per_column else times_arr[rows]
        obs_times, obs_values = _merge_duplicates(column_times, values_2d[np.ix_(rows, columns)])
        gap = _resolve_max_gap(obs_times, max_gap)
        out[:, columns] = _match_sorted(obs_times, obs_values, base, method, gap)
    return out[:, 0] if squeeze else out


def _same_rows(valid: np.ndarray, times: np.ndarray | None = None) -> list[list[int]]:
    """The columns of ``valid`` (M, K) bool grouped by their pattern of valid rows (and times).

    Each column's pattern is packed to bytes and grouped in a dict:
    ``np.unique(valid.T, axis=0)`` does the same through a structured view of
    M fields, which costs milliseconds a call. With per-column ``times``
    (M, K) a group's columns also share their times at the valid rows.
    """
    packed = np.packbits(valid, axis=0)
    groups: dict[bytes, list[int]] = {}
    for k in range(valid.shape[1]):
        key = packed[:, k].tobytes()
        if times is not None:
            key += np.where(valid[:, k], times[:, k], 0.0).tobytes()
        groups.setdefault(key, []).append(k)
    return list(groups.values())


def _check_inputs(times, values, base_times, method, max_gap):
    """Validate and convert the arguments of :func:`time_match`."""
    times_arr = np.asarray(times, dtype=float)
    values_arr = np.asarray(values, dtype=float)
    base = np.asarray(base_times, dtype=float)
    if times_arr.ndim not in (1, 2):
        raise InputError(f"time_match: times must have shape (M,) or (M, K), got {times_arr.shape}")
    squeeze = values_arr.ndim == 1
    values_2d = values_arr[:, None] if squeeze else values_arr
    if values_2d.ndim != 2 or values_2d.shape[0] != times_arr.shape[0]:
        raise InputError(
            f"time_match: values must have shape (M,) or (M, K) with M = {times_arr.shape[0]} rows like times, "
            f"got {values_arr.shape}"
        )
    if times_arr.ndim == 2 and times_arr.shape != values_arr.shape:
        raise InputError(
            f"time_match: per-observation times must have the shape of values, {values_arr.shape}, "
            f"got {times_arr.shape}"
        )
    if base.ndim != 1:
        raise InputError(f"time_match: base_times must have shape (T,), got {base.shape}")
    if not np.all(np.isfinite(base)):
        raise InputError("time_match: base_times contains NaN or inf; build it with common_time_base")
    if np.any(np.isinf(times_arr)):
        raise InputError("time_match: times contains inf; mark untimed frames with NaN instead")
    if np.any(np.isinf(values_2d)):
        raise InputError("time_match: values contains inf; mark unseen targets with NaN instead")
    if method not in _METHODS:
        raise InputError(f"time_match: unknown method {method!r}; use one of {', '.join(_METHODS)}")
    if max_gap is not None and not (np.isfinite(max_gap) and max_gap > 0):
        raise InputError(f"time_match: max_gap must be a positive number of seconds or None, got {max_gap!r}")
    return times_arr, values_2d, base, squeeze


def _merge_duplicates(obs_times: np.ndarray, obs_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort observations by time and average those sharing one time.

    Parameters
    ----------
    obs_times : ndarray of shape (N,)
        Finite observation times, s, any order.
    obs_values : ndarray of shape (N, K)
        Finite values.

    Returns
    -------
    unique_times : ndarray of shape (U,)
        Strictly increasing times, s.
    mean_values : ndarray of shape (U, K)
        Mean of the values observed at each time.
    """
    unique_times, inverse, counts = np.unique(obs_times, return_inverse=True, return_counts=True)
    if unique_times.shape[0] == obs_times.shape[0]:
        order = np.argsort(obs_times, kind="stable")
        return obs_times[order], obs_values[order]
    logger.debug("time_match: averaged %d duplicated observation times", obs_times.shape[0] - unique_times.shape[0])
    sums = np.zeros((unique_times.shape[0], obs_values.shape[1]))
    np.add.at(sums, np.asarray(inverse).reshape(-1), obs_values)
    return unique_times, sums / counts[:, None]


def _resolve_max_gap(obs_times: np.ndarray, max_gap: float | None) -> float:
    """The gap limit in seconds: given, or from the median observation interval."""
    if max_gap is not None:
        return float(max_gap)
    if obs_times.shape[0] < 2:
        return 0.0
    return DEFAULT_GAP_FACTOR * float(np.median(np.diff(obs_times)))


def _match_sorted(
    obs_times: np.ndarray, obs_values: np.ndarray, base: np.ndarray, method: str, max_gap: float
) -> np.ndarray:
    """Interpolate sorted, unique, finite observations at the base times.

    Parameters
    ----------
    obs_times : ndarray of shape (N,)
        Strictly increasing observation times, s.
    obs_values : ndarray of shape (N, K)
        Finite values.
    base : ndarray of shape (T,)
        Base times, s.
    method : {"linear", "cubic"}
    max_gap : float
        Longest bridged interval, s.

    Returns
    -------
    ndarray of shape (T, K)
        Interpolated values, NaN outside runs.
    """
    n_obs = obs_times.shape[0]
    right = np.searchsorted(obs_times, base, side="right")
    left = np.clip(right - 1, 0, n_obs - 1)
    right_c = np.clip(right, 0, n_obs - 1)
    exact = (right > 0) & (obs_times[left] == base)
    span = obs_times[right_c] - obs_times[left]
    bridged = (right > 0) & (right < n_obs) & (span <= max_gap)
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(bridged, (base - obs_times[left]) / np.where(span > 0, span, 1.0), 0.0)
    out = obs_values[left] + weight[:, None] * (obs_values[right_c] - obs_values[left])
    out[~(bridged | exact)] = np.nan
    if method == "cubic":
        _overwrite_with_splines(obs_times, obs_values, base, max_gap, out)
    return out


def _overwrite_with_splines(
    obs_times: np.ndarray, obs_values: np.ndarray, base: np.ndarray, max_gap: float, out: np.ndarray
) -> None:
    """Replace linear values by a cubic spline inside every long-enough run (in place).

    Parameters
    ----------
    obs_times : ndarray of shape (N,)
        Strictly increasing observation times, s.
    obs_values : ndarray of shape (N, K)
        Finite values.
    base : ndarray of shape (T,)
        Base times, s.
    max_gap : float
        Longest bridged interval, s; longer intervals split runs.
    out : ndarray of shape (T, K)
        Linear result, overwritten inside runs of at least :data:`MIN_CUBIC_RUN`.
    """
    from scipy.interpolate import CubicSpline  # imported when splining: import solver stays cheap

    breaks = np.flatnonzero(np.diff(obs_times) > max_gap) + 1
    starts = np.concatenate(([0], breaks))
    stops = np.concatenate((breaks, [obs_times.shape[0]]))
    for start, stop in zip(starts, stops):
        if stop - start < MIN_CUBIC_RUN:
            continue
        run_times = obs_times[start:stop]
        inside = (base >= run_times[0]) & (base <= run_times[-1])
        if not inside.any():
            continue
        spline = CubicSpline(run_times, obs_values[start:stop], axis=0, bc_type="not-a-knot", extrapolate=False)
        out[inside] = spline(base[inside])
