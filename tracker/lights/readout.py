"""Estimating a camera's rolling-shutter readout (and exposure) from its own timing-light panel.

The thousandths lamps lie on different image rows. With a rolling shutter
each is read at its own time, ``δ[d] = (v[d] − (H − 1) / 2) · readout / H``
after the frame's reference row: lamp ``d``'s window slides down the column
by ``δ[d + 1] − δ[d]`` per lamp while the lit lamp moves 1 ms per lamp, so
one edge of the exposure crosses several lamps, each lit for a different
part of its millisecond — a pattern that tells the readout within a single
frame, and the exposure with it (:func:`tracker.lights.rolling.thousandths_table`).

Owns the lamps' side of the estimate: :func:`estimate_readout` (over a
sample of frames, the readout and exposure whose patterns match the
thousandths lamps' lit fractions best, each frame at its own best phase and
brightness scale, :func:`tracker.lights.rolling.fit_phase`: a grid over
readouts in ``[0, 0.95)`` frame intervals and exposures of 0.2–9.8 ms, then
halving steps around the best), :func:`estimate_exposure` (for a given
readout), :func:`shape_score` and :func:`grid_misfit` (how well a decoded
camera's frames fit their grid). :func:`tracker.lights.timeline.build_timeline`
combines them: the frame grid decides between candidate readouts, the
patterns between those the grid cannot tell apart, and the patterns again,
with the lamps learned, refine the choice.

Limit: at a rate that divides the clock's 10 ms (100 frames/s on a
perfect clock) every frame shows the lamps at one phase, so neither the
grid nor unlike lamps' patterns tell the readout well (docs/timing-lights.md):
give it (``TimelineOptions.readout_s``).
"""

from __future__ import annotations

import logging

import numpy as np

from tracker.lights.decode import LampCalibration, _lit_fractions
from tracker.lights.rolling import LampRows, _best, thousandths_table

__all__ = ["EVIDENCE_RATIO", "MIN_READOUT_FRAMES", "estimate_readout", "estimate_exposure", "grid_misfit",
           "shape_score"]

logger = logging.getLogger(__name__)

EVIDENCE_RATIO = 0.6
"""A rolling shutter is seen when its best score is under this fraction of a global shutter's."""
MIN_READOUT_FRAMES = 0.02
"""Readouts under this many frame intervals are taken as a global shutter."""
_READOUTS = 16
_ZOOMS = 4
_EXPOSURES_MS = np.arange(0.2, 9.81, 0.4)


def estimate_readout(levels: np.ndarray, rows: LampRows, period_s: float, *,
                     calibration: LampCalibration | None = None, around=None,
                     evidence: bool = True) -> tuple[float, float]:
    """The readout and exposure (s, s) that explain a camera's thousandths lamps best; readout 0 if none shows.

    Parameters
    ----------
    levels : ndarray of shape (F, 10, 4)
        The camera's lamp levels, frame by frame.
    rows : LampRows
        The panel's lamp rows and the image height.
    period_s : float
        The frame interval, s (the readout is under it).
    calibration : LampCalibration, optional
        The camera's lamps learned under a first estimate: their unlike
        brightness then no longer biases the fit (±8 % lamps move a first
        estimate by a tenth of a frame interval).
    around : tuple (readout_s, exposure_s), optional
        A first estimate: only its neighbourhood is searched.
    evidence : bool
        Return 0 for a readout that fits no better than none (the test of
        the module docstring); False: the best readout whatever.

    Returns
    -------
    readout_s : float
        0 (no rolling shutter seen) or in ``[MIN_READOUT_FRAMES, 0.95)`` frame intervals.
    exposure_s : float
        The exposure that goes with it, s (NaN when the readout is 0: the
        global decoder finds its own).
    """
    # the first, wide search on fewer frames and a coarser phase grid; the refinements finer
    sample = _Sample.of(levels, rows, calibration, *((60, 0.04) if around is None else (100, 0.02)))
    if sample is None:
        return 0.0, float("nan")
    top = 0.95 * period_s
    exposures = _EXPOSURES_MS[_EXPOSURES_MS < 1000.0 * period_s]
    if around is None:
        readouts = np.linspace(0.0, top, _READOUTS)
    else:
        readouts = np.clip(around[0] + np.linspace(-0.12, 0.12, 9) * period_s, 0.0, top)
        exposures = np.clip(1000.0 * around[1] + np.arange(-0.4, 0.41, 0.1), 0.05, None)
    scores = np.array([[sample.score(r, e) for e in exposures] for r in readouts])  # (R, E)
    i, j = np.unravel_index(np.argmin(scores), scores.shape)
    readout, exposure_ms, best = float(readouts[i]), float(exposures[j]), float(scores[i, j])
    r_step = np.ptp(readouts) / max(len(readouts) - 1, 1)
    e_step = float(exposures[1] - exposures[0])
    for _ in range(_ZOOMS):  # halve the steps around the best so far
        r_step, e_step = r_step / 2.0, e_step / 2.0
        fine_r = np.clip(readout + r_step * np.arange(-2, 3), 0.0, top)
        fine_e = np.maximum(exposure_ms + e_step * np.arange(-2, 3), 0.05)
        fine = np.array([[sample.score(r, e) for e in fine_e] for r in fine_r])
        a, b = np.unravel_index(np.argmin(fine), fine.shape)
        readout, exposure_ms, best = float(fine_r[a]), float(fine_e[b]), float(fine[a, b])
    exposure = exposure_ms / 1000.0
    logger.debug("readout estimate %.3f ms, exposure %.3f ms (score %.4f)", 1000 * readout, 1000 * exposure, best)
    if around is not None or not evidence:  # whether a rolling shutter shows is decided elsewhere
        return readout, exposure
    none = float(scores[0].min())
    if readout < MIN_READOUT_FRAMES * period_s or not best < EVIDENCE_RATIO * none:
        logger.debug("no rolling shutter: score %.4f against %.4f for a global shutter", best, none)
        return 0.0, float("nan")
    return readout, exposure


def estimate_exposure(levels: np.ndarray, rows: LampRows, readout_s: float,
                      calibration: LampCalibration | None = None) -> float:
    """The exposure (s) that explains the thousandths lamps best for a given readout; NaN if no frame tells.

    ``calibration``: the camera's lamps learned under a first estimate (their
    unlike brightness then no longer biases it).
    """
    sample = _Sample.of(levels, rows, calibration, 120, 0.02)
    if sample is None:
        return float("nan")
    scores = np.array([sample.score(readout_s, e) for e in _EXPOSURES_MS])
    exposure, step = float(_EXPOSURES_MS[int(np.argmin(scores))]), 0.4
    for _ in range(_ZOOMS):  # halve the step around the best so far
        step /= 2.0
        trial = np.maximum(exposure + step * np.arange(-2, 3), 0.05)
        exposure = float(trial[int(np.argmin([sample.score(readout_s, e) for e in trial]))])
    return exposure / 1000.0


class _Sample:
    """Some frames' thousandths fractions, evenly spread, to score readouts and exposures on."""

    def __init__(self, lit: np.ndarray, weight: np.ndarray, rows: LampRows, step_ms: float):
        self.lit, self.weight, self.rows = lit, weight, rows
        self.size = np.sqrt((weight * lit**2).sum(axis=1) / np.maximum(weight.sum(axis=1), 1e-12))
        self.grid = np.arange(0.0, 10.0, step_ms)

    @classmethod
    def of(cls, levels: np.ndarray, rows: LampRows, calibration: LampCalibration | None = None,
           size: int = 60, step_ms: float = 0.04) -> "_Sample | None":
        """At most ``size`` frames lighting two thousandths lamps or more, phases on a ``step_ms`` grid."""
        levels = np.asarray(levels, dtype=float)
        fractions, saturated, _ = _lit_fractions(levels, calibration, with_saturation=True)
        thou = fractions[:, :, 3]
        usable = np.nonzero((thou > 0).sum(axis=1) >= 2)[0]
        if usable.size == 0:
            return None
        pick = usable[np.unique(np.linspace(0, usable.size - 1, min(size, usable.size)).astype(int))]
        return cls(thou[pick], np.where(saturated[pick, :, 3], 0.0, 1.0), rows, step_ms)

    def score(self, readout_s: float, exposure_ms: float) -> float:
        """Mean over the frames of the best phase's residual relative to the lamps' size (scale fitted)."""
        delta = 1000.0 * self.rows.offsets_s(readout_s)[:, 3]
        table = thousandths_table(self.grid, delta, exposure_ms)
        _, residual, _ = _best(self.lit, self.weight, table, True)
        return float(np.mean(residual / np.maximum(self.size, 1e-12)))


def shape_score(levels: np.ndarray, rows: LampRows, readout_s: float, exposure_s: float) -> float:
    """How well a readout and exposure explain the thousandths lamps' patterns (lower is better; see :class:`_Sample`)."""
    sample = _Sample.of(levels, rows, None, 100, 0.02)
    return float("inf") if sample is None else sample.score(readout_s, 1000.0 * exposure_s)


def grid_misfit(timeline, tolerance_ms: float) -> float:
    """RMS over every frame of its reading's residual about the fitted grid, ms; a frame without an accepted one at the tolerance."""
    residual = np.where(timeline.flag == "", timeline.residual_ms, tolerance_ms)
    residual = np.minimum(np.abs(np.where(np.isfinite(residual), residual, tolerance_ms)), tolerance_ms)
    return float(np.sqrt(np.mean(residual**2)))
