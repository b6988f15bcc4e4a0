"""Decoding lamp levels into a frame's time: the arithmetic of SPEC.md §1's clock.

Owns :class:`LightReading` (what one frame's panel says), :class:`LampCalibration`
(a camera's learned lamp levels and exposure, :mod:`tracker.lights.calibrate`)
and the decoders :func:`decode_level_stack` (many frames at once, vectorised),
:func:`decode_levels` (one frame) and :func:`redecode`. Levels in,
readings out; no pixels (:mod:`tracker.lights.reader` samples them).

Contract: each lamp's excess over its unlit level, divided by the column's
total excess (every column's lit fractions sum to 1) — or, once the camera's
lamps are learned, by the lamp's own full level — is the fraction of the
exposure it was lit; a saturated lamp takes 1 minus the others'. The
thousandths column shows a consecutive run of lamps ``k0 … kn`` (mod 10):
with exposure ``E`` ms, mid-exposure is ``(k0 + 1 + kn) / 2 + E (fn - f0) / 2``
ms past the 10 ms boundary, and interior lamps have fraction ``1 / E``, which
estimates ``E``. The coarser columns' fraction-weighted centroids place that
phase. The decoded time's exact fractions
(:func:`tracker.lights.layout.lamp_fractions`) are compared with the observed
ones; the worst misfit sets the confidence ``exp(-(misfit / 0.1)^2)``.
Compression residue and clipped lamps that read short of white are allowed
for (``NEAR_SATURATION_LEVEL``, :func:`tracker.lights.thousandths.thousandths_run`,
:attr:`LampCalibration.floor`); docs/timing-lights.md gives the figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.robust import MAD_TO_SIGMA
from tracker.errors import InputError
from tracker.lights.layout import N_COLUMNS, N_ROWS, lamp_fractions
from tracker.lights.thousandths import Thousandths, finite_or_zero, read_thousandths

__all__ = [
    "COLUMN_NAMES",
    "SATURATION_LEVEL",
    "NEAR_SATURATION_LEVEL",
    "LightReading",
    "LampCalibration",
    "decode_level_stack",
    "decode_levels",
    "redecode",
]

COLUMN_NAMES = ("seconds", "tenths", "hundredths", "thousandths")
SATURATION_LEVEL = 250.0
"""A lamp whose mean level reaches this is clipped (8-bit video)."""
NEAR_SATURATION_LEVEL = 235.0
"""A lamp whose mean level reaches this may be clipped, and is read by complement
where a full level is known. In compressed video a lamp that has just lit is
coded as a large residual over its unlit image in the previous frame, and the
quantised residual may fall short of white: the whole disc reads 244-250, not
255 (x264 CRF 18, yuv420p; 248 for lamps of 10 px radius). Read by its level,
such a lamp would seem lit ~65 % of the exposure. An unclipped lamp read by
complement gets its own fraction (a column's fractions sum to 1), so nothing
is lost but that one lamp's check."""


@dataclass(frozen=True)
class LightReading:
    """What one frame's panel says.

    Attributes
    ----------
    time : float
        Mid-exposure clock time modulo 10 s, seconds; NaN if unreadable.
    confidence : float
        0 (no trust) to 1: how well one clock time explains all lamp levels.
    reason : str
        Why the confidence is low ('' when it is not).
    levels : ndarray of shape (10, 4)
        Mean grey level of each lamp's inner disc.
    fractions : ndarray of shape (10, 4)
        Observed lit fraction of the exposure per lamp.
    exposure_s : float
        Exposure duration used (given or estimated from this frame), seconds;
        NaN if unknown.
    exposure_estimate_s : float
        This frame's own estimate from the interior thousandths lamps, seconds;
        NaN if fewer than three thousandths lamps were lit.
    misfit : float
        Largest difference between observed and decoded lamp fractions.
    uncertainty_s : float
        Half-width of the interval the mid-exposure may lie in beyond noise, s:
        ``(1 ms - E) / 2`` when a single thousandths lamp was lit (the whole
        exposure inside one millisecond), else 0.
    """

    time: float
    confidence: float
    reason: str
    levels: np.ndarray
    fractions: np.ndarray
    exposure_s: float = float("nan")
    exposure_estimate_s: float = float("nan")
    misfit: float = float("nan")
    uncertainty_s: float = 0.0


@dataclass(frozen=True)
class LampCalibration:
    """A camera's lamp brightness and exposure, learned over many frames.

    Attributes
    ----------
    unlit : ndarray of shape (10, 4)
        Grey level of each lamp while unlit.
    full : ndarray of shape (10, 4)
        Per lamp, the excess over unlit of the lamp lit for a whole exposure,
        grey levels (as if unclipped); NaN if it could not be learned.
    exposure_s : float
        Exposure duration, seconds; NaN if it could not be learned.
    floor : ndarray of shape (4,)
        Per column, how far above its unlit level an unlit lamp reads at most
        in this video (1.25 x the 99th percentile over frames of the
        largest), grey levels: lamps no brighter than this read as off. A
        few σ for noise alone, under the per-frame threshold; larger in
        compressed video, where unlit lamps keep part of a neighbouring
        frame's light. Zero where fewer than 100 frames show it.
    """

    unlit: np.ndarray
    full: np.ndarray
    exposure_s: float
    floor: np.ndarray = field(default_factory=lambda: np.zeros(N_COLUMNS))


def decode_level_stack(
    levels: np.ndarray,
    *,
    exposure_s: float | None = None,
    calibration: LampCalibration | None = None,
) -> list[LightReading]:
    """Decode many frames' lamp levels at once, vectorised over the frames.

    Parameters
    ----------
    levels : ndarray of shape (F, 10, 4)
        Mean grey level per lamp and frame (:func:`tracker.lights.reader.sample_lamp_levels`).
    exposure_s : float, optional
        Exposure duration, seconds; overrides the calibration's.
    calibration : LampCalibration, optional
        Unlit level per lamp, full level and exposure learned for the camera.
        Without it the unlit level is the frame's median over the three coarse
        columns (at most six of their 30 lamps are lit) and the full level
        comes from the frame's unsaturated columns.

    Returns
    -------
    list of F LightReading
    """
    levels = np.asarray(levels, dtype=float)
    levels = np.asarray(levels, dtype=float)
    if levels.ndim != 3 or levels.shape[1:] != (N_ROWS, N_COLUMNS):
        raise InputError(f"lamp levels must have shape (F, 10, 4), got {levels.shape}")
    if levels.shape[0] == 0:
        return []
    out = _decode_stack(levels, exposure_s, calibration)
    return [
        LightReading(
            float(out.time[i]),
            float(out.confidence[i]),
            out.reason[i],
            levels[i],
            out.fractions[i],
            float(out.exposure_s[i]),
            float(out.estimate_s[i]),
            float(out.misfit[i]),
            float(out.uncertainty_s[i]),
        )
        for i in range(levels.shape[0])
    ]


def decode_levels(
    levels: np.ndarray,
    *,
    exposure_s: float | None = None,
    calibration: LampCalibration | None = None,
) -> LightReading:
    """Decode one frame's mid-exposure time from its lamp levels.

    Parameters
    ----------
    levels : ndarray of shape (10, 4)
        Mean grey level per lamp (:func:`tracker.lights.reader.sample_lamp_levels`).
    exposure_s, calibration
        As for :func:`decode_level_stack`.

    Returns
    -------
    LightReading
    """
    levels = np.asarray(levels, dtype=float)
    if levels.shape != (N_ROWS, N_COLUMNS):
        raise InputError(f"lamp levels must have shape (10, 4), got {levels.shape}")
    return decode_level_stack(levels[None], exposure_s=exposure_s, calibration=calibration)[0]


def redecode(readings, calibration: LampCalibration) -> list[LightReading]:
    """Decode every reading again with a camera's learned calibration.

    Parameters
    ----------
    readings : sequence of LightReading
    calibration : LampCalibration

    Returns
    -------
    list of LightReading
    """
    if len(readings) == 0:
        return []
    return decode_level_stack(np.stack([r.levels for r in readings]), calibration=calibration)


@dataclass(frozen=True)
class _Decoded:
    """Per-frame results of :func:`_decode_stack` for F frames.

    Attributes
    ----------
    time : ndarray of shape (F,)
        Mid-exposure time modulo 10 s, s; NaN if unreadable.
    confidence : ndarray of shape (F,)
        0 to 1.
    reason : list of F str
        Why the confidence is low ('' when it is not).
    fractions : ndarray of shape (F, 10, 4)
        Observed lit fraction per lamp.
    exposure_s : ndarray of shape (F,)
        Exposure used, s; NaN if unreadable.
    estimate_s : ndarray of shape (F,)
        The frame's own exposure estimate, s; NaN under three thousandths lamps.
    misfit : ndarray of shape (F,)
        Largest observed − decoded lamp fraction; NaN if unreadable.
    uncertainty_s : ndarray of shape (F,)
        Half-width of the interval a one-lamp reading may lie in, s.
    """

    time: np.ndarray
    confidence: np.ndarray
    reason: list
    fractions: np.ndarray
    exposure_s: np.ndarray
    estimate_s: np.ndarray
    misfit: np.ndarray
    uncertainty_s: np.ndarray


def _decode_stack(levels: np.ndarray, exposure_s, calibration: LampCalibration | None) -> _Decoded:
    """Decode many frames' lamp levels (F, 10, 4) at once; see the module docstring.

    ``exposure_s`` (float or None) overrides the calibration's exposure.
    """
    n_frames = levels.shape[0]
    if calibration is not None and exposure_s is None and np.isfinite(calibration.exposure_s):
        exposure_s = calibration.exposure_s
    fractions = _lit_fractions(levels, calibration)
    if exposure_s is None:
        given_ms = np.full(n_frames, np.nan)
    else:
        given_ms = np.broadcast_to(1000.0 * np.asarray(exposure_s, dtype=float), (n_frames,))
    thousandths = read_thousandths(fractions[:, :, 3], given_ms)
    readable = (thousandths.n_lit >= 1) & (thousandths.n_starts == 1)
    time, placed = _place_phase(fractions, thousandths.phase_ms)
    readable &= placed
    time = np.where(readable, time, np.nan)
    used_ms = thousandths.used_ms
    uncertainty = np.where(
        thousandths.n_lit == 1, np.maximum(1.0 - finite_or_zero(used_ms), 0.0) / 2000.0, 0.0
    )
    column_misfit = _column_misfit(fractions, time, used_ms)
    misfit = column_misfit.max(axis=1)
    confidence = np.exp(-((misfit / 0.1) ** 2))
    confidence = np.where(readable, confidence, 0.0)
    confidence = np.where(thousandths.guessed, np.minimum(confidence, 0.5), confidence)
    return _Decoded(
        time=time,
        confidence=confidence,
        reason=_reasons(readable, thousandths, confidence, column_misfit),
        fractions=fractions,
        exposure_s=np.where(readable, used_ms / 1000.0, np.nan),
        estimate_s=thousandths.estimate_ms / 1000.0,
        misfit=np.where(readable, misfit, np.nan),
        uncertainty_s=uncertainty,
    )


def _lit_fractions(levels: np.ndarray, calibration: LampCalibration | None, with_saturation: bool = False,
                   frame_full: np.ndarray | None = None):
    """Observed lit fraction of the exposure per lamp, (F, 10, 4), from levels (F, 10, 4).

    With ``with_saturation``, also the lamps read by complement (F, 10, 4)
    bool and whether the fractions are absolute (by a full level, not by the
    column's sum). ``frame_full`` (F,), without a calibration: each frame's
    full level, grey levels, for absolute fractions (the rolling-shutter
    decoder's, whose columns need not sum to 1).

    Each lamp's excess over its unlit level (the calibration's, else the
    frame's median over the three coarse columns, where at most six of 30
    lamps are lit), below a detection threshold read as 0, divided by the
    column's total excess or by the full level (:func:`_column_fractions`).
    """
    n_frames = levels.shape[0]
    if calibration is not None:
        unlit = np.broadcast_to(calibration.unlit, levels.shape)
    else:
        unlit = np.broadcast_to(
            _row_median(levels[:, :, :3].reshape(n_frames, -1))[:, None, None], levels.shape
        )
    excess = levels - unlit
    calibrated = calibration is not None and bool(np.all(np.isfinite(calibration.full)))
    # Lamps near the top are read by complement wherever a full level is
    # known: the camera's, or that of a frame column free of them. A frame
    # with no such column (no calibration) reads only the surely clipped ones
    # so, and the lamps between NEAR_SATURATION_LEVEL and SATURATION_LEVEL by
    # their level.
    saturated = levels >= NEAR_SATURATION_LEVEL
    if not calibrated:
        no_clean = saturated.any(axis=1).all(axis=1)
        saturated = np.where(no_clean[:, None, None], levels >= SATURATION_LEVEL, saturated)
    coarse = excess[:, :, :3].reshape(n_frames, -1)
    noise = MAD_TO_SIGMA * _row_median(np.abs(coarse - _row_median(coarse)[:, None]))
    if calibrated:
        full_lamp = np.broadcast_to(np.asarray(calibration.full, dtype=float), levels.shape)
        full = np.full(n_frames, float(np.mean(calibration.full)))
    elif frame_full is not None:
        full = np.asarray(frame_full, dtype=float)
        full_lamp = np.broadcast_to(full[:, None, None], levels.shape)
        calibrated = True  # absolute fractions
    else:
        full = _frame_full_level(excess, saturated)
        full_lamp = np.broadcast_to(full[:, None, None], levels.shape)
    threshold = np.maximum(np.maximum(5.0 * noise, 0.01 * finite_or_zero(full)), 1.0)[:, None, None]
    if calibration is not None:
        threshold = np.maximum(threshold, np.asarray(calibration.floor, dtype=float))
    excess = np.where(excess > threshold, excess, 0.0)
    fractions = _column_fractions(excess, saturated, full_lamp, calibrated)
    return (fractions, saturated, calibrated) if with_saturation else fractions


def _frame_full_level(excess: np.ndarray, saturated: np.ndarray) -> np.ndarray:
    """Per frame (F,), the median of the unsaturated columns' total excess; NaN if every column saturates.

    A column's lit fractions sum to 1, so its total excess is the full level.
    """
    n_frames = excess.shape[0]
    frames = np.arange(n_frames)
    sums = excess.sum(axis=1)  # (F, 4)
    clean = ~saturated.any(axis=1) & (sums > 0)
    n_clean = clean.sum(axis=1)
    ordered = np.sort(np.where(clean, sums, np.inf), axis=1)
    lo = ordered[frames, np.maximum(n_clean - 1, 0) // 2]
    hi = ordered[frames, np.minimum(n_clean // 2, N_COLUMNS - 1)]
    return np.where(n_clean > 0, 0.5 * (lo + hi), np.nan)


def _column_fractions(
    excess: np.ndarray, saturated: np.ndarray, full_lamp: np.ndarray, calibrated: bool
) -> np.ndarray:
    """Lit fractions (F, 10, 4) from thresholded excesses (F, 10, 4).

    By the column's sum, or, with a saturated lamp, by the full level with the
    saturated lamp taking the complement. With each lamp's own full level
    learned (lamps differ), every fraction is by it: absolute, and unaffected
    by a faint lamp lost below the threshold.
    """
    n_sat = saturated.sum(axis=1)  # (F, 4)
    with np.errstate(all="ignore"):
        by_full = excess / full_lamp
        by_sum = excess / excess.sum(axis=1)[:, None, :]
        rest = np.where(saturated, 0.0, by_full).sum(axis=1)
        complement = np.clip(1.0 - rest, 0.0, 1.0) / np.maximum(n_sat, 1)
    if calibrated:
        by_sum = by_full
    with_sat = np.where(saturated, complement[:, None, :], by_full)
    fractions = np.where((n_sat > 0)[:, None, :], with_sat, by_sum)
    return finite_or_zero(fractions)


def _place_phase(fractions: np.ndarray, phase_ms: np.ndarray, offsets_ms: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Clock time modulo 10 s (F,) from the thousandths phase and the coarse columns.

    Each coarse column's fraction-weighted centroid around its brightest lamp
    is within half a digit (less half the exposure) of the true mid time, so
    the carry-consistent digit is the one whose time lies nearest it. With a
    rolling shutter's lamp offsets (``offsets_ms`` (10, 4), ms after the
    reference row) each column is compared with its brightest lamp's own time.

    Returns
    -------
    time : ndarray of shape (F,)
        Seconds modulo 10.
    placed : ndarray of shape (F,), bool
        False where a coarse column is dark (the time is then meaningless).
    """
    frames = np.arange(fractions.shape[0])
    k = np.argmax(fractions[:, :, :3], axis=1)  # (F, 3)
    cols = np.arange(3)[None, :]
    f_minus = fractions[frames[:, None], (k - 1) % 10, cols]
    f_mid = fractions[frames[:, None], k, cols]
    f_plus = fractions[frames[:, None], (k + 1) % 10, cols]
    total = f_minus + f_mid + f_plus
    placed = np.all(total > 0, axis=1)
    with np.errstate(all="ignore"):
        centroid = (k + 0.5 + (f_plus - f_minus) / total) % 10.0  # (F, 3) digits
    # A rolling shutter's column shows its brightest lamp's rows' time (offsets_ms (10, 4), ms).
    seen_offset = None if offsets_ms is None else offsets_ms[k, cols] / 1000.0
    t = phase_ms / 1000.0
    for column, period in ((2, 0.01), (1, 0.1), (0, 1.0)):
        seen = t if seen_offset is None else t + seen_offset[:, column]
        n = np.round((centroid[:, column] * period - seen) / period)
        t = (t + n * period) % (10.0 * period)
    return t, placed


def _column_misfit(fractions: np.ndarray, time: np.ndarray, used_ms: np.ndarray) -> np.ndarray:
    """Per frame and column (F, 4), the largest |observed − exact| lamp fraction for the decoded time."""
    half = finite_or_zero(used_ms) / 2000.0
    safe_time = finite_or_zero(time)
    model = lamp_fractions(safe_time - half, safe_time + half)  # (F, 10, 4)
    return np.abs(fractions - model).max(axis=1)


def _reasons(readable, thousandths: Thousandths, confidence, column_misfit) -> list[str]:
    """Per frame, why its confidence is low ('' when it is not)."""
    worst = np.argmax(column_misfit, axis=1)
    reasons = []
    for i in range(readable.size):
        if not readable[i]:
            if thousandths.n_lit[i] == 0:
                reasons.append("thousandths column dark")
            elif thousandths.n_starts[i] != 1:
                reasons.append("thousandths lamps lit are not consecutive")
            else:
                reasons.append("a coarse column is dark")
        elif thousandths.guessed[i]:
            reasons.append("exposure unknown: pass exposure_s (see learn_lamp_calibration)")
        elif confidence[i] < 0.5:
            reasons.append(
                f"{COLUMN_NAMES[worst[i]]} lamps do not match one clock time "
                f"(misfit {column_misfit[i, worst[i]]:.2f} of full brightness)"
            )
        else:
            reasons.append("")
    return reasons


def _row_median(x: np.ndarray) -> np.ndarray:
    """Median of each row of a small (F, n) array (faster than np.median there)."""
    ordered = np.sort(x, axis=1)
    n = x.shape[1]
    return 0.5 * (ordered[:, (n - 1) // 2] + ordered[:, n // 2])
