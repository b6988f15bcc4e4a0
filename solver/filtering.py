"""Zero-lag Butterworth low-pass filtering and Winter's residual analysis.

The thesis filtered its angle curves (Figures 17-19) without saying how; this
module uses the biomechanics standard (Winter, *Biomechanics and Motor Control
of Human Movement*): a Butterworth low-pass run forward and backward
(:func:`scipy.signal.sosfiltfilt`, second-order sections), so the result has
no phase lag.

Decisions
---------
Double-pass correction
    Running a filter twice squares its gain, so a filter designed at ``fc``
    passes only 1/2 (-6 dB) at ``fc`` and its -3 dB point moves down (to
    0.802 ``fc`` for a second-order filter). By default (``double_pass_correction=True``)
    the single pass is designed at a higher cutoff so that the **overall**
    forward-backward filter is -3 dB at the cutoff the caller asked for
    (Winter's correction, generalised to order ``n`` by the factor
    ``C = (sqrt(2) - 1) ** (1 / (2 n))``, applied to the pre-warped analogue
    frequency: ``fc_single = fs / pi * arctan(tan(pi fc / fs) / C)``). The
    number a user types after ``--cutoff`` therefore means what it says on the
    filtered curve.
Gaps
    The filter runs separately on every contiguous run of finite samples of
    each column; NaN samples stay NaN and nothing leaks across a gap.
Short runs
    scipy pads a run by ``padlen`` samples (9 for order 2) and needs runs
    longer than that. Runs of :data:`MIN_FILTER_RUN` samples up to the default
    ``padlen`` are filtered with ``padlen = length - 1``; shorter runs are left
    unfiltered and reported (``return_unfiltered=True``, and a log record).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from solver.errors import InputError

__all__ = [
    "butterworth_filter",
    "residual_analysis_cutoff",
    "ResidualAnalysis",
    "residual_analysis",
    "contiguous_runs",
    "single_pass_cutoff",
    "MIN_FILTER_RUN",
]

logger = logging.getLogger(__name__)

MIN_FILTER_RUN = 3
"""Runs of fewer finite samples than this are left unfiltered."""


def single_pass_cutoff(cutoff_hz: float, rate_hz: float, order: int = 2) -> float:
    """Cutoff of one pass such that the forward-backward filter is -3 dB at `cutoff_hz`.

    Parameters
    ----------
    cutoff_hz : float
        Wanted -3 dB frequency of the double-pass filter, Hz (0 < f < rate/2).
    rate_hz : float
        Sampling rate, Hz.
    order : int, optional
        Order of the single-pass Butterworth filter.

    Returns
    -------
    float
        Cutoff to design the single pass with, Hz (< rate/2). For order 2 at
        low cutoffs this is ``cutoff_hz / 0.802``.
    """
    correction = (np.sqrt(2.0) - 1.0) ** (1.0 / (2.0 * order))
    warped = np.tan(np.pi * cutoff_hz / rate_hz) / correction
    return float(rate_hz / np.pi * np.arctan(warped))


def contiguous_runs(finite: np.ndarray) -> np.ndarray:
    """Start and stop indices of the runs of True in a boolean vector.

    Parameters
    ----------
    finite : ndarray of bool, shape (T,)

    Returns
    -------
    ndarray of int, shape (R, 2)
        ``[start, stop)`` of each run of consecutive True values, in order.
    """
    padded = np.concatenate(([False], np.asarray(finite, dtype=bool), [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return edges.reshape(-1, 2)


def butterworth_filter(
    data: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    order: int = 2,
    *,
    double_pass_correction: bool = True,
    return_unfiltered: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Zero-lag Butterworth low-pass, applied per contiguous run of finite samples.

    Parameters
    ----------
    data : ndarray of shape (T, K) or (T,)
        Samples on an even time base (axis 0 is time), any unit; NaN = missing.
    rate_hz : float
        Sampling rate of the base, Hz (> 0).
    cutoff_hz : float
        -3 dB frequency, Hz, with ``0 < cutoff_hz < rate_hz / 2``. With
        `double_pass_correction` it is the cutoff of the whole forward-backward
        filter; without it, the cutoff of each single pass (scipy's meaning).
    order : int, optional
        Order of the single-pass Butterworth filter (the overall filter has
        twice this order). Default 2, the biomechanics standard.
    double_pass_correction : bool, optional
        Design the single pass so that the double pass is -3 dB at `cutoff_hz`
        (Winter's correction, see :func:`single_pass_cutoff`). Default True.
    return_unfiltered : bool, optional
        Also return which samples were left as they were (runs shorter than
        :data:`MIN_FILTER_RUN`).

    Returns
    -------
    filtered : ndarray, same shape as `data`
        Filtered samples; NaN exactly where `data` is NaN.
    unfiltered : ndarray of bool, same shape as `data`
        Only with `return_unfiltered`: True for finite samples copied unfiltered.

    Raises
    ------
    InputError
        If `data` is not 1-D or 2-D or contains inf, or `rate_hz`, `cutoff_hz`
        or `order` is out of range (the message gives the allowed range).
    """
    values = np.asarray(data, dtype=float)
    if values.ndim not in (1, 2):
        raise InputError(f"butterworth_filter: data must have shape (T,) or (T, K), got {values.shape}")
    if np.any(np.isinf(values)):
        raise InputError("butterworth_filter: data contains inf; mark missing samples with NaN")
    sos = _design(rate_hz, cutoff_hz, order, double_pass_correction, "butterworth_filter")
    squeeze = values.ndim == 1
    values_2d = values[:, None] if squeeze else values
    filtered, unfiltered = _filter_runs(values_2d, sos, _finite_runs(np.isfinite(values_2d)))
    if unfiltered.any():
        logger.info("butterworth_filter: %d samples in runs shorter than %d left unfiltered",
                    int(unfiltered.sum()), MIN_FILTER_RUN)
    if squeeze:
        filtered, unfiltered = filtered[:, 0], unfiltered[:, 0]
    return (filtered, unfiltered) if return_unfiltered else filtered


def _finite_runs(finite: np.ndarray) -> np.ndarray:
    """Every column's runs of finite samples, (R, 3) int rows ``column, start, stop`` (by column, then time).

    Parameters
    ----------
    finite : ndarray of bool, shape (T, K)
    """
    edges = np.diff(np.pad(finite, ((1, 1), (0, 0))).astype(np.int8), axis=0).T  # (K, T + 1)
    column, start = np.nonzero(edges == 1)
    _, stop = np.nonzero(edges == -1)
    return np.column_stack([column, start, stop]).astype(np.intp).reshape(-1, 3)


def _filter_runs(values: np.ndarray, sos: np.ndarray, runs: np.ndarray,
                 batches: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each run of :func:`_finite_runs` of ``values`` (T, K) filtered forward and backward: (filtered, unfiltered).

    Runs shorter than :data:`MIN_FILTER_RUN` are copied and marked
    ``unfiltered``; the others are padded as scipy pads them (``padlen``
    its default, or ``length - 1`` for a run not longer than that).
    ``batches`` keeps the padded runs (:class:`_RunBatch`) by padding for
    the next call on the same ``values`` and ``runs`` (residual analysis).
    """
    filtered = values.copy()
    unfiltered = np.zeros(values.shape, dtype=bool)
    length = runs[:, 2] - runs[:, 1]
    short = length < MIN_FILTER_RUN
    for column, start, stop in runs[short]:
        unfiltered[start:stop, column] = True
    if not short.all():
        default = _default_padlen(sos)
        batches = {} if batches is None else batches
        if default not in batches:
            kept = runs[~short]
            padlen = np.where(length[~short] > default, default, length[~short] - 1)
            batches[default] = _RunBatch(values, kept, padlen)
        batch = batches[default]
        filtered[batch.rows, batch.columns] = batch.filtered(sos)
    return filtered, unfiltered


class _RunBatch:
    """Runs of ``values`` padded as :func:`scipy.signal.sosfiltfilt` pads them, one row each, to filter at once.

    :meth:`filtered` is ``sosfiltfilt(sos, run, padlen=p)`` of every run,
    bit for bit: each run is odd-extended by its own ``padlen`` with the
    element-wise operations scipy's ``odd_ext`` uses, the rows padded with
    zeros after their own end (a causal filter's output never depends on
    what follows), filtered by one :func:`scipy.signal.sosfilt` call
    forward and one backward, each row reversed within its own length;
    :func:`~scipy.signal.sosfilt` runs the rows one by one with the same
    arithmetic as it runs one run alone.

    Parameters
    ----------
    values : ndarray of shape (T, K)
    runs : ndarray of int, shape (R, 3)
        ``column, start, stop`` of each run (``stop - start > padlen``).
    padlen : ndarray of int, shape (R,)
    """

    def __init__(self, values: np.ndarray, runs: np.ndarray, padlen: np.ndarray) -> None:
        column, start, stop = runs[:, 0:1], runs[:, 1:2], runs[:, 2:3]
        n, pad = stop - start, padlen[:, None]
        self.extended = n + 2 * pad  # (R, 1)
        j = np.arange(int(self.extended.max()))[None, :]
        left, right = j < pad, (j >= pad + n) & (j < self.extended)
        middle = (j >= pad) & (j < pad + n)
        source = np.where(left, start + pad - j, np.where(middle, start + j - pad, stop - 2 - (j - pad - n)))
        taken = values[np.where(j < self.extended, source, 0), column]
        self.ext = np.zeros(taken.shape)
        self.ext[middle] = taken[middle]
        first = np.broadcast_to(values[start, column], taken.shape)
        last = np.broadcast_to(values[stop - 1, column], taken.shape)
        self.ext[left] = 2 * first[left] - taken[left]  # scipy's odd_ext: 2 * end - mirrored
        self.ext[right] = 2 * last[right] - taken[right]
        self.index = np.arange(len(runs))[:, None]
        self.inside = j < self.extended
        self.flip = np.where(self.inside, self.extended - 1 - j, 0)
        k = np.arange(int(n.max()))[None, :]
        kept = k < n
        self.final = np.where(kept, self.extended - 1 - pad - k, 0)[kept]
        self.final_rows = np.broadcast_to(self.index, kept.shape)[kept]
        self.rows = (start + k)[kept]
        self.columns = np.broadcast_to(column, kept.shape)[kept]

    def filtered(self, sos: np.ndarray) -> np.ndarray:
        """Every run's samples filtered forward and backward, in the order of ``rows``, ``columns``."""
        from scipy.signal import sosfilt, sosfilt_zi  # imported when filtering: import solver stays cheap

        zi = sosfilt_zi(sos)[:, None, :]  # (S, 1, 2)
        forward, _ = sosfilt(sos, self.ext, axis=-1, zi=zi * self.ext[:, :1][None])
        flipped = np.where(self.inside, forward[self.index, self.flip], 0.0)
        end = forward[self.index[:, 0], self.extended[:, 0] - 1]
        backward, _ = sosfilt(sos, flipped, axis=-1, zi=zi * end[None, :, None])
        return backward[self.final_rows, self.final]


def _design(rate_hz: float, cutoff_hz: float, order: int, correction: bool, where: str) -> np.ndarray:
    """Validate the filter parameters and return the single-pass SOS, shape (S, 6)."""
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"{where}: rate_hz must be a positive number of Hz, got {rate_hz!r}")
    nyquist = rate_hz / 2.0
    if not (np.isfinite(cutoff_hz) and 0.0 < cutoff_hz < nyquist):
        raise InputError(
            f"{where}: cutoff {cutoff_hz!r} Hz is outside (0, {nyquist:g}) Hz, the range allowed at {rate_hz:g} Hz sampling"
        )
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= 10:
        raise InputError(f"{where}: order must be an integer from 1 to 10, got {order!r}")
    design_hz = single_pass_cutoff(cutoff_hz, rate_hz, int(order)) if correction else float(cutoff_hz)
    return _butter_sos(int(order), float(design_hz / nyquist)).copy()


@functools.lru_cache(maxsize=1024)
def _butter_sos(order: int, normalised_cutoff: float) -> np.ndarray:
    """The Butterworth low-pass SOS (designs repeat in residual analysis: cached, read-only)."""
    from scipy.signal import butter

    sos = butter(order, normalised_cutoff, btype="low", output="sos")
    sos.setflags(write=False)
    return sos


def _default_padlen(sos: np.ndarray) -> int:
    """The padding :func:`scipy.signal.sosfiltfilt` uses by default for `sos`."""
    taps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * taps


@dataclass(frozen=True)
class ResidualAnalysis:
    """Winter's residual analysis of one signal.

    Attributes
    ----------
    cutoffs : ndarray of shape (F,)
        Trial cutoffs, Hz.
    residuals : ndarray of shape (F,)
        RMS of (signal - filtered signal) at each trial cutoff, signal units.
    slope, intercept : float
        Straight line ``intercept + slope * f`` fitted to the noise tail
        (residual per Hz, and the residual's unit): the intercept estimates the
        RMS of the noise.
    tail : tuple of float
        Frequency range of the fitted tail, Hz.
    cutoff : float
        Chosen cutoff, Hz: the lowest trial cutoff at which the residual falls to
        the intercept (linearly interpolated between trial cutoffs).
    """

    cutoffs: np.ndarray
    residuals: np.ndarray
    slope: float
    intercept: float
    tail: tuple[float, float]
    cutoff: float


def residual_analysis(
    data: np.ndarray,
    rate_hz: float,
    *,
    cutoffs: np.ndarray | None = None,
    tail: tuple[float, float] = (0.4, 0.8),
    order: int = 2,
    double_pass_correction: bool = True,
) -> ResidualAnalysis:
    """Winter's residual analysis: RMS residual against cutoff, and the cutoff it picks.

    Parameters
    ----------
    data : ndarray of shape (T,) or (T, K)
        One coordinate (or K coordinates, analysed each on its own but
        filtered in one call) on an even time base, NaN = missing (gaps are
        respected).
    rate_hz : float
        Sampling rate, Hz.
    cutoffs : ndarray of shape (F,), optional
        Trial cutoffs, Hz, increasing, inside (0, rate/2). Default: 0.5 % to
        90 % of the Nyquist frequency in 180 steps.
    tail : (float, float), optional
        The noise tail to fit the straight line to, as fractions of the Nyquist
        frequency. Above the signal's bandwidth the residual is almost pure
        noise and falls roughly linearly to zero at Nyquist; the default
        (0.4, 0.8) suits signals whose bandwidth is below 40 % of Nyquist
        (e.g. human movement under 20 Hz sampled at 100 Hz).
    order, double_pass_correction
        As in :func:`butterworth_filter`.

    Returns
    -------
    ResidualAnalysis
        The curve, the fitted line and the chosen cutoff; for (T, K) data
        ``residuals`` is (F, K) and ``slope``, ``intercept``, ``cutoff`` are (K,).

    Raises
    ------
    InputError
        If `data` is not 1-D, has fewer than 30 finite samples, or the trial
        cutoffs or tail are outside (0, Nyquist).
    """
    values = np.asarray(data, dtype=float)
    if values.ndim not in (1, 2):
        raise InputError(
            f"residual_analysis: data must have shape (T,) or (T, K), got {values.shape}; analyse coordinates"
        )
    squeeze = values.ndim == 1
    columns = values.reshape(values.shape[0], -1)
    finite = np.isfinite(columns)
    fewest = int(finite.sum(axis=0).min()) if columns.size else 0
    if fewest < 30:
        raise InputError(
            f"residual_analysis: needs at least 30 finite samples, got {fewest}; give a longer recording"
        )
    _design(rate_hz, rate_hz / 4.0, order, double_pass_correction, "residual_analysis")
    nyquist = rate_hz / 2.0
    trial = np.linspace(0.005, 0.9, 180) * nyquist if cutoffs is None else np.asarray(cutoffs, dtype=float)
    if trial.ndim != 1 or trial.size < 4 or np.any(np.diff(trial) <= 0):
        raise InputError("residual_analysis: cutoffs must be at least 4 increasing frequencies in Hz")
    low, high = tail
    if not 0.0 < low < high < 1.0:
        raise InputError(f"residual_analysis: tail {tail!r} must be fractions of Nyquist with 0 < low < high < 1")
    counts = finite.sum(axis=0)
    residuals = np.empty((trial.size, columns.shape[1]))
    runs, batches = _finite_runs(finite), {}
    for i, f in enumerate(trial):  # per trial cutoff, every run of every column in one filter call
        sos = _design(rate_hz, f, order, double_pass_correction, "residual_analysis")
        filtered, _ = _filter_runs(columns, sos, runs, batches)
        difference = np.where(finite, columns - filtered, 0.0)
        residuals[i] = np.sqrt((difference**2).sum(axis=0) / counts)
    in_tail = (trial >= low * nyquist) & (trial <= high * nyquist)
    if in_tail.sum() < 2:
        raise InputError(f"residual_analysis: fewer than 2 trial cutoffs inside the tail {tail!r}; widen it")
    slope, intercept = np.polyfit(trial[in_tail], residuals[in_tail], 1)
    chosen = np.array([_first_crossing(trial, residuals[:, k], intercept[k]) for k in range(columns.shape[1])])
    if squeeze:
        return ResidualAnalysis(trial, residuals[:, 0], float(slope[0]), float(intercept[0]),
                                (float(low * nyquist), float(high * nyquist)), float(chosen[0]))
    return ResidualAnalysis(trial, residuals, slope, intercept, (float(low * nyquist), float(high * nyquist)), chosen)


def residual_analysis_cutoff(data: np.ndarray, rate_hz: float, **options) -> float:
    """Cutoff frequency chosen by Winter's residual analysis, Hz.

    Parameters
    ----------
    data : ndarray of shape (T,)
        One coordinate on an even time base, NaN = missing.
    rate_hz : float
        Sampling rate, Hz.
    **options
        Passed to :func:`residual_analysis` (``cutoffs``, ``tail``, ``order``,
        ``double_pass_correction``).

    Returns
    -------
    float
        The cutoff, Hz, to pass to :func:`butterworth_filter` with the same
        `order` and `double_pass_correction`.
    """
    return residual_analysis(data, rate_hz, **options).cutoff


def _first_crossing(cutoffs: np.ndarray, residuals: np.ndarray, level: float) -> float:
    """Lowest frequency where the residual curve falls to `level`, Hz (interpolated)."""
    below = np.flatnonzero(residuals <= level)
    if below.size == 0:
        return float(cutoffs[-1])
    index = int(below[0])
    if index == 0:
        return float(cutoffs[0])
    r0, r1 = residuals[index - 1], residuals[index]
    f0, f1 = cutoffs[index - 1], cutoffs[index]
    return float(f0 + (r0 - level) / (r0 - r1) * (f1 - f0))
