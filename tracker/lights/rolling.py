"""Decoding the lamps of a rolling-shutter camera: each lamp read at its own image rows' time.

A rolling shutter exposes image row ``v`` at ``t + (v - (H - 1) / 2) * readout / H``
(``t`` the frame's time, that of the middle row; :mod:`solver.rolling_shutter`).
The panel's lamps sit on different rows, so lamp ``(d, c)`` shows the clock
over its own window ``t + δ[d, c] ± E / 2``, ``δ`` the lamp's row offset
(:class:`LampRows`). A column's lit fractions then need not sum to 1, and
the thousandths column need not show the global shutter's run (a partly lit
lamp at each end, whole milliseconds between): the windows slide down the
column slower than the lit lamp does, so one edge of the exposure may
cross several lamps, each partly lit.

Owns :class:`LampRows`, :func:`thousandths_table` (each thousandths
lamp's lit milliseconds against the frame's phase) and
:func:`decode_rolling_stack`, the rolling twin of
:func:`tracker.lights.decode.decode_level_stack`. Per frame, the phase is
the one whose lit milliseconds match the thousandths lamps' best in least
squares: a 0.02 ms grid over the 10 ms cycle, then 1 µs steps around the
best; without the camera's lamp calibration the lamps' brightness scale is
fitted too (a column's sum no longer fixes it). Each coarse column is then
placed against its brightest lamp's own time, and the misfit is taken
against the exact fractions of every lamp's own window
(:func:`tracker.lights.layout.own_lamp_fractions`). Global cameras use
:mod:`tracker.lights.decode` itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.rolling_shutter import row_time_offset_s
from tracker.errors import InputError
from tracker.lights.decode import LampCalibration, LightReading, _lit_fractions, _place_phase, _reasons
from tracker.lights.layout import N_COLUMNS, N_ROWS, own_lamp_fractions
from tracker.lights.thousandths import Thousandths, finite_or_zero

__all__ = ["LampRows", "decode_rolling_stack", "thousandths_table", "fit_phase"]

_COARSE_STEP_MS = 0.02
_FINE_STEP_MS = 0.001
#: A saturated lamp is lit at least about this fraction of its window (so a model under it misfits).
_SATURATED_FRACTION = 0.6


@dataclass(frozen=True)
class LampRows:
    """Where the panel's lamps are among a camera's image rows.

    Attributes
    ----------
    rows : ndarray of shape (10, 4)
        Mean image row ``v`` of the pixels sampled for each lamp
        ``[digit, column]``, px (SPEC.md §2).
    height : int
        Image height ``H``, px.
    """

    rows: np.ndarray
    height: int

    def __post_init__(self) -> None:
        rows = np.asarray(self.rows, dtype=float)
        if rows.shape != (N_ROWS, N_COLUMNS) or not np.all(np.isfinite(rows)) or int(self.height) < 1:
            raise InputError(f"LampRows: rows must be a finite (10, 4) array and height positive, got "
                             f"{rows.shape} and {self.height}")
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "height", int(self.height))

    def offsets_s(self, readout_s: float) -> np.ndarray:
        """Per lamp (10, 4), how much later than the frame's time its rows are exposed, s."""
        return np.asarray(row_time_offset_s(self.rows, float(readout_s), self.height), dtype=float)


def thousandths_table(phase_ms, delta_ms: np.ndarray, exposure_ms: float) -> np.ndarray:
    """Lit milliseconds of each thousandths lamp for frames at given phases.

    Lamp ``d`` is lit on ``[d, d + 1)`` ms of every 10 ms and exposed over
    ``phase + δ[d] ± E / 2``: its lit time is that window's overlap with
    its millisecond (modulo 10 ms).

    Parameters
    ----------
    phase_ms : array_like of shape (...)
        The reference row's mid-exposure past the 10 ms boundary, ms.
    delta_ms : ndarray of shape (10,)
        The thousandths lamps' row time offsets, ms.
    exposure_ms : float
        Exposure, ms (under 10).

    Returns
    -------
    ndarray of shape (..., 10)
        Lit ms, each in [0, min(1, E)].
    """
    start = np.mod(np.asarray(phase_ms, dtype=float)[..., None] - exposure_ms / 2.0 + delta_ms
                   - np.arange(N_ROWS), 10.0)
    end = start + exposure_ms
    # the lamp's millisecond [0, 1) and its next one [10, 11) on this lamp's own clock
    return (np.maximum(np.minimum(end, 1.0) - np.maximum(start, 0.0), 0.0)
            + np.maximum(np.minimum(end, 11.0) - np.maximum(start, 10.0), 0.0))


def fit_phase(lit: np.ndarray, weight: np.ndarray, delta_ms: np.ndarray, exposure_ms: float,
              scaled: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame, the phase whose lit milliseconds match the observed thousandths lamps best.

    Parameters
    ----------
    lit : ndarray of shape (F, 10)
        Observed lit ms per lamp (``scaled``: in any unit, a frame's own scale).
    weight : ndarray of shape (F, 10)
        Least-squares weight per lamp (0 for lamps not to use).
    delta_ms : ndarray of shape (10,)
    exposure_ms : float
    scaled : bool
        Fit a scale per frame too (lamp brightness unknown).

    Returns
    -------
    phase_ms : ndarray of shape (F,)
        In [0, 10).
    residual : ndarray of shape (F,)
        Weighted RMS residual, ms of lit time (after the scale).
    scale : ndarray of shape (F,)
        Observed units per lit ms (1 unless ``scaled``).
    """
    grid = np.arange(0.0, 10.0, _COARSE_STEP_MS)
    table = thousandths_table(grid, delta_ms, exposure_ms)  # (G, 10)
    best = _best(lit, weight, table, scaled)[0]
    fine = grid[best][:, None] + np.arange(-1.5 * _COARSE_STEP_MS, 1.5 * _COARSE_STEP_MS, _FINE_STEP_MS)[None]
    fine_table = thousandths_table(fine, delta_ms, exposure_ms)  # (F, K, 10)
    index, residual, scale = _best(lit, weight, fine_table, scaled)
    phase = np.mod(fine[np.arange(len(fine)), index], 10.0)
    return phase, residual, scale


def _best(lit, weight, table, scaled: bool):
    """Best row of ``table`` per frame: index (F,), weighted RMS residual (F,), scale (F,).

    ``table`` is (K, 10), shared by the frames, or (F, K, 10), one per frame.
    """
    wl = weight * lit
    if table.ndim == 2:  # einsum, not BLAS: these products are small, and a shared machine's BLAS threads cost more
        cross = np.einsum("fd,kd->fk", wl, table)
        power = np.einsum("fd,kd->fk", weight, table**2)
    else:
        cross = np.einsum("fd,fkd->fk", wl, table)
        power = np.einsum("fd,fkd->fk", weight, table**2)
    total = (wl * lit).sum(axis=1)[:, None]
    with np.errstate(all="ignore"):
        scale = np.where(power > 0, cross / power, 0.0) if scaled else np.ones_like(cross)
    residual = total - 2.0 * scale * cross + scale**2 * power
    index = np.argmin(residual, axis=1)
    rows = np.arange(lit.shape[0])
    n = np.maximum(weight.sum(axis=1), 1e-12)
    return index, np.sqrt(np.maximum(residual[rows, index], 0.0) / n), scale[rows, index]


def decode_rolling_stack(levels: np.ndarray, offsets_s: np.ndarray, exposure_s: float, *,
                         calibration: LampCalibration | None = None) -> list[LightReading]:
    """Decode many frames' lamp levels, each lamp at its own rows' time.

    Parameters
    ----------
    levels : ndarray of shape (F, 10, 4)
        Mean grey level per lamp and frame.
    offsets_s : ndarray of shape (10, 4)
        Each lamp's row time offset from the frame's reference row, s
        (:meth:`LampRows.offsets_s`).
    exposure_s : float
        The camera's exposure, s (a rolling shutter's is found with its
        readout, :mod:`tracker.lights.readout`).
    calibration : LampCalibration, optional
        The camera's learned lamps: lit fractions are then absolute;
        without it each frame's brightness scale is fitted.

    Returns
    -------
    list of F LightReading
        Times (modulo 10 s) of the frame's reference row, its middle image row.
    """
    levels = np.asarray(levels, dtype=float)
    if levels.ndim != 3 or levels.shape[1:] != (N_ROWS, N_COLUMNS):
        raise InputError(f"lamp levels must have shape (F, 10, 4), got {levels.shape}")
    if levels.shape[0] == 0:
        return []
    if not (np.isfinite(exposure_s) and exposure_s > 0):
        raise InputError(f"decode_rolling_stack needs the camera's exposure, got {exposure_s!r}")
    e_ms = 1000.0 * float(exposure_s)
    offsets_ms = 1000.0 * np.asarray(offsets_s, dtype=float)
    fractions, saturated, absolute = _lit_fractions(levels, calibration, with_saturation=True)
    thou = fractions[:, :, 3]
    weight = np.where(saturated[:, :, 3], 0.0, 1.0)
    phase, residual, scale = fit_phase(thou * e_ms, weight, offsets_ms[:, 3], e_ms, scaled=not absolute)
    n_lit = (thou > 0).sum(axis=1)
    time, placed = _place_phase(fractions, phase, offsets_ms)  # each coarse column at its lamp's rows
    readable = (n_lit >= 1) & placed
    time = np.where(readable, time, np.nan)
    column_misfit = _misfit(fractions, saturated, absolute, time, e_ms, offsets_ms)
    column_misfit[:, 3] = np.maximum(column_misfit[:, 3], residual / e_ms)
    misfit = column_misfit.max(axis=1)
    confidence = np.where(readable, np.exp(-((misfit / 0.1) ** 2)), 0.0)
    ones = np.ones(len(phase), dtype=int)
    thousandths = Thousandths(phase, np.full(len(phase), e_ms), np.full(len(phase), np.nan), n_lit,
                              np.where(n_lit > 0, ones, 0), np.zeros(len(phase), dtype=bool))
    reasons = _reasons(readable, thousandths, confidence, column_misfit)
    return [
        LightReading(float(time[i]), float(confidence[i]), reasons[i], levels[i], fractions[i],
                     float(exposure_s) if readable[i] else float("nan"), float("nan"),
                     float(misfit[i]) if readable[i] else float("nan"), 0.0)
        for i in range(levels.shape[0])
    ]


def _misfit(fractions, saturated, absolute: bool, time, e_ms: float, offsets_ms) -> np.ndarray:
    """Per frame and column (F, 4), the largest |observed − exact| lamp fraction, each lamp over its own window.

    Unsaturated lamps are compared as they were read: absolute (a lamp
    calibration) or, without one, a column by its sum (the exact fractions
    normalised the same way). A saturated lamp only tells it was lit most of
    its window: it misfits by how far the exact fraction falls short of that.
    """
    half = e_ms / 2000.0
    centre = finite_or_zero(time)[:, None, None] + offsets_ms[None] / 1000.0
    model = own_lamp_fractions(centre - half, centre + half)  # (F, 10, 4)
    if not absolute:
        with np.errstate(all="ignore"):
            model = finite_or_zero(model / model.sum(axis=1, keepdims=True))
    plain = np.where(saturated, 0.0, np.abs(fractions - model))
    short = np.where(saturated, np.maximum(_SATURATED_FRACTION - model, 0.0), 0.0)
    misfit = np.maximum(plain, short).max(axis=1)
    # a column read by its sum with a saturated lamp has no scale to compare with
    unscaled = ~absolute & saturated.any(axis=1)
    misfit = np.where(unscaled, short.max(axis=1), misfit)
    misfit[:, 3] = np.where(absolute, misfit[:, 3], 0.0)  # the phase fit's residual stands for it
    return misfit
