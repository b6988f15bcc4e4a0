"""Learning a camera's lamps over a video: unlit and full level per lamp, exposure.

Owns :func:`learn_lamp_calibration`: from one camera's first decoding of
every frame (:mod:`tracker.lights.decode`) it learns the
:class:`~tracker.lights.decode.LampCalibration` that the second decoding
uses (:func:`tracker.lights.decode.redecode`; :func:`tracker.lights.timeline.build_timeline`
does both). Lamps differ, each its own brightness, and nothing here assumes
them alike.
"""

from __future__ import annotations

import logging

import numpy as np

from tracker.errors import TimingError
from tracker.lights.decode import SATURATION_LEVEL, LampCalibration, decode_level_stack
from tracker.lights.layout import N_COLUMNS, lamp_fractions, own_lamp_fractions

__all__ = ["learn_lamp_calibration"]

logger = logging.getLogger(__name__)


def learn_lamp_calibration(readings, *, min_confidence: float = 0.5, offsets_s=None,
                           exposure_s: float | None = None) -> LampCalibration:
    """Learn a camera's unlit lamp levels, full levels and exposure from many frames.

    Lamps differ (each its own brightness), and at a steady 100 frames/s the
    same thousandths lamps are the run's ends in every frame, so nothing here
    assumes lamps alike. From the good frames' decoded times:

    1. ``unlit`` per lamp: the median level over the frames whose decoded
       exposure, widened by 0.5 ms either side, leaves the lamp off.
    2. Relative brightness of each thousandths lamp: its median excess over
       unlit in the frames where it is interior (lit exactly 1 ms, whatever
       the small error of the first decoding).
    3. ``exposure_s``: per frame, the thousandths excesses divided by those
       relative brightnesses and normalised to sum 1 are the true fractions;
       interior lamps have ``1 ms / E``. Median over frames.
    4. ``full`` per lamp: interior excess x E / 1 ms. Lamps that never were
       interior (and lamps never unlit) take the level proportional to their
       other level with the ratio the measured lamps show — exact for lamps
       whose unlit glow and lit light scale alike.
    5. ``floor`` per column: how far above ``unlit`` the lamps of step 1 read
       at most (compression residue; :func:`_unlit_floor`).

    Parameters
    ----------
    readings : sequence of LightReading
        One camera's readings (each with its ``levels``).
    min_confidence : float
        Readings below this are not used.
    offsets_s : ndarray of shape (10, 4), optional
        A rolling shutter: each lamp's row time offset from the frame's
        reference row, s (:meth:`tracker.lights.rolling.LampRows.offsets_s`);
        each lamp is then modelled over its own window. None: a global
        shutter.
    exposure_s : float, optional
        The exposure, s, when known already (a rolling shutter's, found with
        its readout): kept as it is.

    Returns
    -------
    LampCalibration

    Raises
    ------
    TimingError
        If no reading is good enough to learn from.
    """
    good = [r for r in readings if np.isfinite(r.time) and r.confidence >= min_confidence]
    if not good:
        raise TimingError(
            f"no timing-light reading among {len(readings)} frames is readable; check the panel "
            "location (PanelLocation.from_corners overrides it) and that the lamps are in view"
        )
    levels = np.stack([r.levels for r in good])  # (G, 10, 4)
    times = np.array([r.time for r in good])
    estimates = np.array([r.exposure_estimate_s for r in good])
    estimates = estimates[np.isfinite(estimates)]
    exposure = float(np.median(estimates)) if estimates.size else float("nan")
    if exposure_s is not None:
        exposure = float(exposure_s)
    if np.isfinite(exposure):
        half = np.full(len(good), exposure / 2.0)
    else:
        half = np.nan_to_num(np.array([r.exposure_s for r in good])) / 2.0
    model = _model(times, half, offsets_s)  # (G, 10, 4)
    off = _model(times, half, offsets_s, 0.5e-3) <= 0.0
    unlit = _learn_unlit(levels, off)
    floor = _unlit_floor(levels, unlit, off)
    unsaturated = levels < SATURATION_LEVEL
    if np.isfinite(exposure) and exposure > 0:
        unlit, full, exposure = _learn_from_interior_lamps(
            levels, unlit, model, off, unsaturated, times, half, exposure, offsets_s
        )
    else:
        full = np.full(unlit.shape, np.nan)
        lit = (model > 0.2) & unsaturated
        if lit.any():
            ratio = np.median(((levels - unlit[None]) / np.where(lit, model, 1.0))[lit])
            full = np.full(unlit.shape, float(ratio))
    full = _fill_proportional(full, unlit)
    if not np.isfinite(exposure) and np.all(np.isfinite(full)):
        exposure = _exposure_by_complement(readings, LampCalibration(unlit, full, float("nan"), floor), min_confidence)
    logger.debug(
        "lamp calibration from %d frames: exposure %.4f ms, mean full level %.1f",
        len(good),
        1000 * exposure,
        float(np.mean(full)),
    )
    return LampCalibration(unlit=unlit, full=full, exposure_s=exposure, floor=floor)


def _model(times: np.ndarray, half: np.ndarray, offsets_s, widen: float = 0.0) -> np.ndarray:
    """Exact fractions (G, 10, 4) of exposures ``times ± (half + widen)`` (G,) s; each lamp at its own row with ``offsets_s``."""
    if offsets_s is None:
        if widen:
            return lamp_fractions(times - half - widen, times + half + widen)
        return lamp_fractions(times - half, times + half)
    centre = times[:, None, None] + np.asarray(offsets_s, dtype=float)[None]
    half = np.maximum(half + widen, 1e-9)[:, None, None]
    return own_lamp_fractions(centre - half, centre + half)


def _learn_from_interior_lamps(levels, unlit, model, off, unsaturated, times, half, exposure, offsets_s=None):
    """Steps 2–4 of :func:`learn_lamp_calibration`, where a first exposure is known.

    Parameters
    ----------
    levels : ndarray of shape (G, 10, 4)
        The good frames' lamp levels.
    unlit : ndarray of shape (10, 4)
        Unlit level per lamp (step 1).
    model : ndarray of shape (G, 10, 4)
        Exact fractions of the first decoding's times and exposure.
    off : ndarray of shape (G, 10, 4), bool
        Lamps surely unlit in each frame.
    unsaturated : ndarray of shape (G, 10, 4), bool
        Lamps under ``SATURATION_LEVEL``.
    times, half : ndarray of shape (G,)
        Decoded mid-exposure times and half exposures, s.
    exposure : float
        The first decoding's exposure, s.
    offsets_s : ndarray of shape (10, 4), optional
        Each lamp's row time offset (a rolling shutter), s.

    Returns
    -------
    unlit : ndarray of shape (10, 4)
        Unlit levels, those of lamps never unlit now split from their lit level.
    full : ndarray of shape (10, 4)
        Full level per lamp, grey levels; NaN for lamps never interior.
    exposure : float
        Exposure from the brightness-corrected fractions, s.
    """
    never_off = off.sum(axis=0) < 3
    interior = np.isclose(model, 1e-3 / exposure, rtol=1e-6) & unsaturated
    interior[..., :3] = False
    counts = interior.sum(axis=0)
    samples = np.where(interior, levels, np.nan)
    interior_level = np.nanmedian(np.where(counts[None] > 0, samples, 0.0), axis=0)
    interior_level = np.where(counts >= 3, interior_level, np.nan)
    interior_excess = interior_level - unlit
    # A lamp lit all video long has no unlit frames: split its interior
    # level in the unlit : excess ratio of the lamps that show both.
    both = np.isfinite(interior_excess) & ~never_off
    if both.any():
        a = float(np.median(unlit[both] / interior_excess[both]))
        guess = never_off & np.isfinite(interior_level)
        unlit = np.where(guess, interior_level * a / (1.0 + a), unlit)
        interior_excess = interior_level - unlit
    brightness = _fill_proportional(interior_excess, unlit)
    if offsets_s is None:  # a rolling shutter's exposure comes with its readout
        near = _model(times, half, offsets_s, 0.3e-3) > 0.0
        exposure = _exposure_from_brightness(levels, unlit, brightness, model, near, exposure)
    return unlit, interior_excess * (1000.0 * exposure), exposure


def _exposure_by_complement(readings, calibration: LampCalibration, min_confidence: float) -> float:
    """Exposure (s) of every frame decoded again with the full levels known; NaN if none tells it.

    Short exposures saturate the interior thousandths lamps; with the full
    levels known they read by complement and give the exposure.
    """
    every = np.stack([r.levels for r in readings])
    again = decode_level_stack(every, calibration=calibration)
    estimates = np.array([r.exposure_estimate_s for r in again if r.confidence >= min_confidence])
    estimates = estimates[np.isfinite(estimates)]
    return float(np.median(estimates)) if estimates.size else float("nan")


def _unlit_floor(levels: np.ndarray, unlit: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Per column (4,), how high unlit lamps read over their unlit level, grey levels.

    Per frame of ``levels`` (G, 10, 4), the largest excess over ``unlit``
    (10, 4) of the column's lamps surely unlit (``off`` (G, 10, 4)); the
    floor is 1.25 x the 99th percentile of that over the frames, the margin
    cutting the top of the tail too. Frames, not lamps, are the samples: a
    frame gone wrong as a whole (a panel from elsewhere read with confidence)
    is then one outlier, not forty. Columns with fewer than 100 such frames
    get 0.
    """
    excess = np.where(off, levels - unlit[None], -np.inf).max(axis=1)  # (G, 4)
    floor = np.zeros(N_COLUMNS)
    for column in range(N_COLUMNS):
        samples = excess[:, column][np.isfinite(excess[:, column])]
        if samples.size >= 100:
            floor[column] = max(1.25 * float(np.percentile(samples, 99.0)), 0.0)
    return floor


def _learn_unlit(levels: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Per-lamp unlit level (10, 4): median of levels (G, 10, 4) where ``off`` (G, 10, 4).

    A lamp off in fewer than three frames (lit all video long) gets the
    unlit level of the lamps of its column scaled by nothing better: the
    column's median unlit level.
    """
    counts = off.sum(axis=0)
    unlit = np.nanmedian(np.where(off | (counts < 3)[None], levels, np.nan), axis=0)
    column = np.array(
        [np.median(unlit[counts[:, c] >= 3, c]) if (counts[:, c] >= 3).any() else np.median(levels[..., c])
         for c in range(N_COLUMNS)]
    )
    return np.where(counts >= 3, unlit, column[None, :])


def _fill_proportional(values: np.ndarray, unlit: np.ndarray) -> np.ndarray:
    """Fill NaN entries of per-lamp ``values`` (10, 4) as ``ratio * unlit``, ratio from the rest."""
    known = np.isfinite(values) & (unlit > 0)
    if not known.any():
        return values
    ratio = float(np.median(values[known] / unlit[known]))
    return np.where(np.isfinite(values), values, ratio * unlit)


def _exposure_from_brightness(levels, unlit, brightness, model, near, exposure_guess) -> float:
    """Exposure (s) from thousandths fractions corrected for each lamp's brightness.

    Per good frame, the lamps lit by the first decoding's exposure widened by
    0.3 ms either side (``near`` (G, 10, 4)) are the run — so a faint end lamp
    below the detection threshold still counts, with its raw (zero-mean noise)
    excess; their excesses divided by ``brightness`` and normalised to sum 1
    are the fractions, and the lamps lit exactly 1 ms (``model`` (G, 10, 4))
    give ``E = n_interior / sum of their fractions``. Median over frames.
    """
    excess = levels[..., 3] - unlit[None, :, 3]  # (G, 10)
    relative = np.where(near[..., 3], excess / brightness[None, :, 3], 0.0)
    total = relative.sum(axis=1)
    interior = np.isclose(model[..., 3], 1e-3 / exposure_guess, rtol=1e-6)
    n_interior = interior.sum(axis=1)
    with np.errstate(all="ignore"):
        per_frame = n_interior * total / np.where(interior, relative, 0.0).sum(axis=1)
    per_frame = per_frame[(n_interior > 0) & np.isfinite(per_frame) & (total > 0)]
    if per_frame.size == 0:
        return exposure_guess
    return float(np.median(per_frame)) / 1000.0
