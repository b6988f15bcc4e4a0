"""A camera's frame times as a measurement: robust line fit, segments, unwrap, flags.

Within a recording segment a camera's frames are exposed on a regular grid:
frame slot ``k`` (an integer) is at ``t = offset + k / rate``. Dropped frames
make ``k`` jump, duplicated frames repeat it, a camera stop or a clock jump
starts a new segment. :func:`build_timeline` recovers that grid from the
timing-light readings alone — frame identity comes from the time read, never
from the frame index — and gives every frame the fitted time of its slot.

Method
------
1. The readings are decoded again with the camera's own lamp calibration
   (:func:`tracker.lights.calibrate.learn_lamp_calibration`, twice: unlit and full level
   per lamp, exposure). If no frame lit three thousandths lamps (exposure
   under ~1 ms) the exposure is searched for as the value under which the
   readings fit their frame grid best.
2. The frame interval ``P`` is first estimated as the median difference of
   consecutive readings one frame apart (``nominal_fps`` is the fallback).
3. One forward pass walks the readable frames. A reading joins the open
   segment if, unwrapped forward from the segment's last time, it lies within
   ``tolerance_s`` of a slot of the segment's least-squares line (fitted so far,
   with running sums) and the slot is not behind the last one. Otherwise it
   waits; when ``confirm`` waiting readings agree among themselves on one grid
   (and not with the open segment), they start a new segment — a break. Waiting
   readings that neither join nor start a segment are misreadings. A reading
   that implies dropped frames is held until the next reading confirms it.
   This is a sequential RANSAC: the line's support decides, never a single
   reading. Readings known only to within a millisecond (one thousandths lamp
   lit) get a wider gate and a small weight.
4. Each segment is refitted by least squares on its members, and every
   member whose residual exceeds the tolerance is flagged ``misread``. A
   frame on its predecessor's slot is a ``duplicate`` only if its lamp levels
   repeat the predecessor's; otherwise it is a reading one slot off.
5. Frames without an accepted reading get a slot from their accepted
   neighbours in frame order (the frame index is used only here, to place a
   frame that has no time of its own) and the fitted time of that slot.

The clock shows time modulo 10 s; times are unwrapped forward from the first
reading, so a camera stop longer than 10 s is seen modulo 10 s.

A rolling-shutter camera (``TimelineOptions.readout_s`` not 0) is decoded
each lamp at its own rows' time (:class:`Decoder`, :mod:`tracker.lights.rolling`),
its readout given or estimated (:func:`_estimated_readout`); its times are
its middle image row's.

Owns :func:`build_timeline` and its options (:class:`TimelineOptions`), the
two decodings, the exposure search and the choice of a readout (steps 1–2);
the forward pass is :mod:`tracker.lights.segments`, the final fits
:mod:`tracker.lights.assemble`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from tracker.artefacts import Timeline
from tracker.errors import ConfigError, TimingError
from tracker.lights.assemble import assemble_timeline, level_change, typical_change
from tracker.lights.calibrate import learn_lamp_calibration
from tracker.lights.decode import LampCalibration, LightReading, decode_level_stack, redecode
from tracker.lights.readout import EVIDENCE_RATIO, estimate_exposure, estimate_readout, grid_misfit, shape_score
from tracker.lights.rolling import LampRows, decode_rolling_stack
from tracker.lights.segments import Readable, find_segments, frame_period

__all__ = ["TimelineOptions", "build_timeline"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TimelineOptions:
    """How :func:`build_timeline` fits a camera's frame grid; checked when made.

    Attributes
    ----------
    nominal_fps : float or None
        The container's frame rate, a hint only (used when too few
        consecutive frames are readable to measure the rate), frames/s.
    tolerance_s : float
        Largest disagreement between a reading and the fitted line for the
        reading to count, s. Readings further off are flagged ``misread``.
    min_confidence : float
        Readings below this confidence (0–1) do not take part in the fit.
    confirm : int
        Agreeing readings needed to start a segment (at least 1).
    max_dropped : int
        Most frame slots that may be missing between two consecutive frames
        of one segment; a larger gap with the grid's phase kept is still one
        segment only up to this many slots.
    duplicate_ratio : float
        A frame on its predecessor's slot is a duplicate only if its lamp
        levels differ from the predecessor's by at most this fraction of the
        typical frame-to-frame difference of the lamp levels (noise):
        duplicates repeat the image. Otherwise it is a reading one slot off
        (e.g. a misread hundredths lamp, or a frame from elsewhere) and is
        flagged ``misread``.
    recalibrate : bool
        Learn the camera's lamp calibration from these readings and decode
        them again with it before fitting.
    readout_s : float or None
        The camera's rolling-shutter readout, s (start of image row 0's
        exposure to row ``H``'s): 0, the default, for a global shutter
        (today's model, nothing looked for); a positive value as given;
        None to estimate it from the panel (:mod:`tracker.lights.readout`;
        a camera showing no rolling shutter gets 0). Anything but 0 needs
        the panel's lamp rows (``build_timeline(..., lamp_rows=...)``).

    Raises
    ------
    ConfigError
        If a value is out of its range; the message names the field.
    """

    nominal_fps: float | None = None
    tolerance_s: float = 0.3e-3
    min_confidence: float = 0.5
    confirm: int = 3
    max_dropped: int = 25
    duplicate_ratio: float = 0.35
    recalibrate: bool = True
    readout_s: float | None = 0.0

    def __post_init__(self):
        if self.nominal_fps is not None and not _number_above(self.nominal_fps, 0.0):
            self._reject("nominal_fps", "a positive number of frames/s, or None")
        if not _number_above(self.tolerance_s, 0.0):
            self._reject("tolerance_s", "a positive number of seconds")
        if not _number_above(self.min_confidence, -math.inf) or not 0.0 <= self.min_confidence <= 1.0:
            self._reject("min_confidence", "a number from 0 to 1")
        if not _whole(self.confirm) or self.confirm < 1:
            self._reject("confirm", "a whole number of readings, at least 1")
        if not _whole(self.max_dropped) or self.max_dropped < 0:
            self._reject("max_dropped", "a whole number of frame slots, at least 0")
        if not _number_above(self.duplicate_ratio, -math.inf) or self.duplicate_ratio < 0.0:
            self._reject("duplicate_ratio", "a number of 0 or more")
        if not isinstance(self.recalibrate, bool):
            self._reject("recalibrate", "True or False")
        if self.readout_s is not None and not (_number_above(self.readout_s, -math.inf) and self.readout_s >= 0):
            self._reject("readout_s", "a readout of 0 or more seconds (0: global shutter), or None to estimate it")

    def _reject(self, name: str, what: str):
        raise ConfigError(f"TimelineOptions.{name} is {getattr(self, name)!r}; give {what}.")


def _number_above(value, low: float) -> bool:
    """A finite real number (not a bool) above ``low``."""
    return (
        not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) and value > low
    )


def _whole(value) -> bool:
    """A whole number (int or integral numpy integer), not a bool."""
    return not isinstance(value, bool) and isinstance(value, (int, np.integer))


def build_timeline(readings: Sequence[LightReading], options: TimelineOptions | None = None, *,
                   lamp_rows: LampRows | None = None) -> Timeline:
    """Fit a camera's frame times from its timing-light readings.

    Parameters
    ----------
    readings : sequence of LightReading, length F
        One reading per frame, in the order the decoder delivered the frames.
    options : TimelineOptions, optional
        How to fit; the defaults suit lab cameras (a global shutter).
    lamp_rows : LampRows, optional
        The panel's lamp rows and the image height
        (:meth:`tracker.lights.reader.LightReader.lamp_rows`); needed for a
        rolling shutter (``options.readout_s`` not 0).

    Returns
    -------
    Timeline
        Times of each frame's reference row (the middle image row, for a
        rolling shutter), with ``readout_s``, ``image_height`` and
        ``readout_source`` saying which shutter the times are for.

    Raises
    ------
    TimingError
        If no segment can be fitted (the lights are unreadable): the message
        says how many frames were readable and what to check.
    ConfigError
        A rolling shutter without ``lamp_rows``, or a given readout not under
        the fitted frame interval.
    """
    options = options or TimelineOptions()
    readings = list(readings)
    if options.readout_s == 0.0:
        timeline = _build_timeline(readings, options)
    else:
        if lamp_rows is None:
            raise ConfigError("a rolling-shutter readout needs the panel's lamp rows (LightReader.lamp_rows())")
        timeline = _rolling_timeline(readings, options, lamp_rows)
    for fit in timeline.segments:
        logger.debug(
            "timeline segment %d: frames %d-%d, %.4f frames/s, RMS %.3f ms, %d dropped, %d duplicated",
            fit.index,
            fit.first_frame,
            fit.last_frame,
            fit.rate,
            fit.rms_ms,
            fit.n_dropped,
            fit.n_duplicated,
        )
    n_flagged = int(np.isin(timeline.flag, ["misread", "unreadable", "low-confidence"]).sum())
    if n_flagged:  # the caller, which knows the camera, reports them
        logger.debug(
            "timeline: %d of %d frames timed from their neighbours (misread or unreadable lights)",
            n_flagged,
            timeline.flag.size,
        )
    return timeline


@dataclass(frozen=True)
class Decoder:
    """How a camera's lamp levels are decoded: a global shutter, or each lamp at its own row's time.

    Attributes
    ----------
    offsets_s : ndarray of shape (10, 4), or None
        Each lamp's row time offset from the frame's reference row, s (a
        rolling shutter, :mod:`tracker.lights.rolling`); None for a global
        shutter (:mod:`tracker.lights.decode`).
    exposure_s : float
        A rolling shutter's exposure, s (found with its readout).
    """

    offsets_s: np.ndarray | None = None
    exposure_s: float = float("nan")

    def stack(self, levels: np.ndarray, exposure_s=None, calibration=None) -> list[LightReading]:
        """Decode lamp levels (F, 10, 4)."""
        if self.offsets_s is None:
            return decode_level_stack(levels, exposure_s=exposure_s, calibration=calibration)
        return decode_rolling_stack(levels, self.offsets_s, self.exposure_s if exposure_s is None else exposure_s,
                                    calibration=calibration)

    def redecode(self, readings, calibration: LampCalibration) -> list[LightReading]:
        """Decode readings again with a learned calibration."""
        if self.offsets_s is None:
            return redecode(readings, calibration)
        return self.stack(np.stack([r.levels for r in readings]), calibration=calibration)

    def learn(self, readings, min_confidence: float) -> LampCalibration:
        """Learn the camera's lamps from decoded readings."""
        if self.offsets_s is None:
            return learn_lamp_calibration(readings, min_confidence=min_confidence)
        return learn_lamp_calibration(readings, min_confidence=min_confidence, offsets_s=self.offsets_s,
                                      exposure_s=self.exposure_s)


GLOBAL_SHUTTER = Decoder()

#: Most refinements of a readout estimate with the lamps learned (each moves it at most 0.12 frame intervals).
_READOUT_ROUNDS = 4
#: Readouts tried across the frame interval when estimating one (besides none and the lamps' own estimate).
_READOUT_CANDIDATES = 7
#: A global shutter's frame grid fitting this well (RMS over frames, ms) is no sign of a rolling shutter.
_GLOBAL_FITS_MS = 0.05
#: Readouts whose frame grids fit within this of the best (ms) are told apart by the lamps' patterns.
_GRID_TIE_MS = 0.01


def _rolling_timeline(readings: list, options: TimelineOptions, rows: LampRows) -> Timeline:
    """The timeline of a camera with a rolling shutter: readout given, or estimated (0 if none is seen)."""
    levels = np.stack([r.levels for r in readings])
    if options.readout_s is None:
        readout, exposure = _estimated_readout(readings, options, rows, levels)
        source = "estimated"
    else:
        readout, source = float(options.readout_s), "given"
        exposure = estimate_exposure(levels, rows, readout) if readout else float("nan")
        if readout and not np.isfinite(exposure):
            raise TimingError("no frame lights two thousandths lamps: the exposure of this rolling-shutter "
                              "camera cannot be told; check the panel is in view")
        if readout:  # again, with each lamp's brightness learned under the first estimate
            _, _, calibration = _learned(readings, options, Decoder(rows.offsets_s(readout), exposure))
            exposure = estimate_exposure(levels, rows, readout, calibration) if calibration else exposure
    if readout == 0.0:
        timeline = _build_timeline(readings, options)
    else:
        timeline = _build_timeline(readings, options, Decoder(rows.offsets_s(readout), exposure))
        period = 1.0 / max(fit.rate for fit in timeline.segments)
        if readout >= period:
            raise ConfigError(f"rolling-shutter readout {readout:g} s is not under the frame interval "
                              f"{period:.6g} s; give a readout in [0, {period:.6g}) s")
    return replace(timeline, readout_s=readout, image_height=rows.height, readout_source=source)


def _estimated_readout(readings: list, options: TimelineOptions, rows: LampRows, levels: np.ndarray):
    """The readout and exposure (s, s) of a camera estimated from its panel; readout 0 when none shows.

    The lamps' patterns alone (:func:`estimate_readout`) tell the readout
    when the frames' phases vary, but can be fooled by unlike lamps when the
    rate divides the clock (every frame the same phase). So candidates over
    the frame interval are each decoded and fitted, and the frame grid
    decides (:func:`grid_misfit`): the best candidate, refined with the
    lamps learned, must fit clearly better than a global shutter.
    """
    period = _frame_interval(readings, options)
    tolerance_ms = 1000.0 * options.tolerance_s

    def misfit(readout: float, exposure: float) -> float:
        decoder = Decoder(rows.offsets_s(readout), exposure) if readout else GLOBAL_SHUTTER
        try:
            return grid_misfit(_build_timeline(readings, options, decoder), tolerance_ms)
        except TimingError:
            return np.inf

    shape = estimate_readout(levels, rows, period, evidence=False)
    candidates = sorted({0.0, shape[0], *np.linspace(0.05, 0.95, _READOUT_CANDIDATES) * period})
    scored = []
    for readout in candidates:
        exposure = shape[1] if readout == shape[0] else estimate_exposure(levels, rows, readout)
        if readout == 0.0 or np.isfinite(exposure):
            scored.append((misfit(readout, exposure), readout, exposure))
    none = next(score for score, readout, _ in scored if readout == 0.0)
    best = min(score for score, _, _ in scored)
    if none < _GLOBAL_FITS_MS or not best < EVIDENCE_RATIO * none:
        return 0.0, float("nan")
    # Readouts the grid cannot tell apart (a rate dividing the clock: every
    # frame at one phase) are told by the lamps' patterns.
    ties = [(r, e) for score, r, e in scored if r and score <= best + _GRID_TIE_MS]
    readout, exposure = min(ties, key=lambda pair: shape_score(levels, rows, *pair))
    for _ in range(_READOUT_ROUNDS):  # refined, each lamp's brightness learned under the last estimate
        _, _, calibration = _learned(readings, options, Decoder(rows.offsets_s(readout), exposure))
        refined = estimate_readout(levels, rows, period, calibration=calibration, around=(readout, exposure))
        score = misfit(*refined)
        if score > 1.1 * best + 1e-3:  # the frame grid disagrees: keep what it chose
            break
        moved = abs(refined[0] - readout)
        (readout, exposure), best = refined, min(best, score)
        if moved < 0.01 * period:
            break
    return readout, exposure


def _frame_interval(readings, options: TimelineOptions) -> float:
    """The frame interval, s: the container's, else the median step of consecutive readings, else 1/24 s."""
    if options.nominal_fps is not None:
        return 1.0 / float(options.nominal_fps)
    raw = np.array([r.time for r in readings], dtype=float)
    frames = np.nonzero(np.isfinite(raw))[0]
    try:
        return frame_period(frames, raw[frames], None)
    except TimingError:
        return 1.0 / 24.0


def _learned(readings: list, options: TimelineOptions, decoder: Decoder) -> tuple[list, list, LampCalibration | None]:
    """The readings as the decoder reads them, decoded again with the lamps learned, and the lamps learned.

    Returns ``(readings, decoded, calibration)``; ``decoded`` is ``readings``
    and ``calibration`` None when nothing could be learned.
    """
    if decoder.offsets_s is not None:  # the readings came decoded as a global shutter's
        readings = decoder.stack(np.stack([r.levels for r in readings]))
    calibration = None
    if options.recalibrate:
        try:
            calibration = decoder.learn(readings, options.min_confidence)
        except TimingError:
            calibration = None
    if calibration is None:
        return readings, readings, None
    decoded = decoder.redecode(readings, calibration)
    # Learn once more from the better decoding (exposure, per-lamp levels).
    try:
        calibration = decoder.learn(decoded, options.min_confidence)
        decoded = decoder.redecode(readings, calibration)
    except TimingError:
        pass
    return readings, decoded, calibration


def _build_timeline(readings: list, options: TimelineOptions, decoder: Decoder = GLOBAL_SHUTTER) -> Timeline:
    """:func:`build_timeline` without its logging, for one way of decoding."""
    if len(readings) == 0:
        raise TimingError("no frames to time: the video gave no timing-light readings")
    readings, decoded, calibration = _learned(readings, options, decoder)
    if calibration is None:
        return _fit_readings(readings, float("nan"), options)
    timeline = _fit_readings(decoded, calibration.exposure_s, options)
    if np.isfinite(calibration.exposure_s):
        return timeline
    # No frame lit three thousandths lamps (exposure under ~1 ms): find the
    # exposure that best explains the two-lamp frames given the fitted grid.
    exposure = _search_exposure(readings, calibration, options, decoder)
    if not np.isfinite(exposure):
        return timeline
    calibration = replace(calibration, exposure_s=exposure)
    return _fit_readings(decoder.redecode(readings, calibration), exposure, options)


def _search_exposure(readings, calibration: LampCalibration, options: TimelineOptions,
                     decoder: Decoder = GLOBAL_SHUTTER) -> float:
    """Exposure (s) under which the two-lamp readings fit their frame grid best.

    For each candidate the readings are decoded and the timeline fitted
    again; the score is the RMS residual of the readings known to better than
    a millisecond (two or more thousandths lamps), flagged ones counted at the
    tolerance. Grid 0.05–2 ms, then ±0.05 ms around the best; NaN if the
    score does not depend on it.
    """
    levels = np.stack([r.levels for r in readings])
    tolerance_ms = 1000.0 * options.tolerance_s

    def misfit(exposure: float) -> float:
        decoded = decoder.stack(levels, exposure_s=exposure, calibration=calibration)
        try:
            timeline = _fit_readings(decoded, exposure, options)
        except TimingError:
            return np.inf
        sharp = np.array([r.uncertainty_s == 0 and np.isfinite(r.time) for r in decoded])
        residual = np.where(timeline.flag == "", timeline.residual_ms, tolerance_ms)[sharp]
        residual = np.minimum(np.abs(residual[np.isfinite(residual)]), tolerance_ms)
        return float(np.sqrt(np.mean(residual**2))) if residual.size else np.inf

    coarse = np.linspace(0.05e-3, 2.0e-3, 40)
    scores = np.array([misfit(e) for e in coarse])
    finite = scores[np.isfinite(scores)]
    if finite.size == 0 or np.ptp(finite) < 0.5 * finite.min() + 2e-3:
        # Every frame at the same phase (rate a divisor of the clock): the
        # exposure does not matter to the times and cannot be told.
        logger.info("exposure cannot be told from the frame grid; times do not depend on it")
        return float("nan")
    best = coarse[int(np.nanargmin(scores))]
    fine = np.linspace(max(best - 0.05e-3, 1e-6), best + 0.05e-3, 11)
    exposure = float(fine[int(np.argmin([misfit(e) for e in fine]))])
    logger.info("exposure fitted to the frame grid: %.3f ms", 1000 * exposure)
    return exposure


def _fit_readings(readings, exposure: float, options: TimelineOptions) -> Timeline:
    """The forward pass (segments, misreads) and the final fits for decoded readings.

    ``exposure`` (s) is the one they were decoded with; NaN takes the median
    of the readings' own.
    """
    readable = Readable.from_readings(
        readings, min_confidence=options.min_confidence, confirm=options.confirm, nominal_fps=options.nominal_fps
    )
    if not np.isfinite(exposure):
        used = np.array([r.exposure_s for r in readings])[readable.frames]
        exposure = float(np.median(used[np.isfinite(used)])) if np.isfinite(used).any() else float("nan")
    levels = np.stack([r.levels for r in readings])
    duplicate_limit = options.duplicate_ratio * typical_change(levels)

    def same_image(a: int, b: int) -> bool:
        return level_change(levels[a], levels[b]) <= duplicate_limit

    segments, rejected = find_segments(
        readable, same_image, tolerance_s=options.tolerance_s, confirm=options.confirm,
        max_dropped=options.max_dropped,
    )
    return assemble_timeline(
        readings, segments, rejected, tolerance_s=options.tolerance_s, exposure=exposure,
        duplicate_limit=duplicate_limit,
    )
