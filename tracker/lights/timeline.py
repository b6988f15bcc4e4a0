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
   (:func:`tracker.lights.learn_lamp_calibration`, twice: unlit and full level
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
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from solver.robust import MAD_TO_SIGMA
from tracker.artefacts import SegmentFit, Timeline
from tracker.errors import TimingError
from tracker.lights.calibrate import learn_lamp_calibration
from tracker.lights.decode import LightReading, decode_level_stack, redecode

__all__ = ["SegmentFit", "Timeline", "build_timeline"]

logger = logging.getLogger(__name__)

_NOISE_S = 0.05e-3
"""Typical noise of a reading's time, s (for weighting quantised readings)."""
_BACKWARD_S = 0.5
"""How far before the last accepted time a reading may be and still count as
near it (noise, duplicates); anything earlier is taken as forward by the wrap."""


class _OpenSegment:
    """A segment being grown: accepted (frame, slot, time) with running LS sums."""

    def __init__(self, period: float, t_ref: float):
        self.period0 = period
        self.t_ref = t_ref
        self.frames: list[int] = []
        self.slots: list[int] = []
        self.times: list[float] = []
        self.weights: list[float] = []
        self._sums = np.zeros(5)  # weighted n, Σk, Σk², Σt, Σkt  (t relative to t_ref)

    def add(self, frame: int, slot: int, time: float, weight: float = 1.0) -> None:
        self.frames.append(frame)
        self.slots.append(slot)
        self.times.append(time)
        self.weights.append(weight)
        dt = time - self.t_ref
        self._sums += weight * np.array([1.0, slot, slot * slot, dt, slot * dt])

    def line(self) -> tuple[float, float]:
        """(time of slot 0, period) of the least-squares line so far."""
        n, sk, skk, st, skt = self._sums
        det = n * skk - sk * sk
        if len(self.slots) >= 2 and det > 1e-12 * max(n * skk, 1.0):
            period = (n * skt - sk * st) / det
            intercept = (st - period * sk) / n
            if period > 0:
                return self.t_ref + intercept, period
        return self.times[-1] - self.slots[-1] * self.period0, self.period0

    def predict(self, frame: int, reading: float, tolerance: float, max_dropped: int):
        """Slot and unwrapped time if the reading fits this segment, else None."""
        offset, period = self.line()
        last_t = self.times[-1]
        delta = np.mod(reading - last_t + _BACKWARD_S, 10.0) - _BACKWARD_S
        time = last_t + delta
        slot = int(np.round((time - offset) / period))
        residual = time - (offset + slot * period)
        frame_gap = frame - self.frames[-1]
        slot_gap = slot - self.slots[-1]
        if abs(residual) < tolerance and 0 <= slot_gap <= frame_gap + max_dropped:
            return slot, time
        return None


def _signed_forward(delta: np.ndarray) -> np.ndarray:
    """Clock differences mod 10 s into [-_BACKWARD_S, 10 - _BACKWARD_S)."""
    return np.mod(delta + _BACKWARD_S, 10.0) - _BACKWARD_S


def _frame_period(frames: np.ndarray, raw: np.ndarray, nominal_fps: float | None) -> float:
    """Frame interval from readings one frame apart (median), else 1 / nominal_fps."""
    steps = np.diff(frames) == 1
    d = _signed_forward(np.diff(raw))[steps]
    d = d[(d > 0) & (d < 1.0)]
    if d.size >= 3:
        period = float(np.median(d))
        if nominal_fps is not None and abs(period * nominal_fps - 1.0) > 0.2:
            logger.warning(
                "frame interval read from the lights (%.3f ms) disagrees with the nominal %.3f frames/s",
                1000 * period,
                nominal_fps,
            )
        return period
    if nominal_fps is not None and nominal_fps > 0:
        return 1.0 / float(nominal_fps)
    raise TimingError(
        f"cannot tell the frame rate: only {d.size} pairs of consecutive frames read their "
        "timing lights; check the panel is in view or pass nominal_fps"
    )


def _confirm(
    pending: list, raw: dict, spread: dict, period: float, tolerance: float, confirm: int, max_dropped: int
):
    """The waiting readings that agree with the latest one on a grid, if enough do."""
    ref = pending[-1]
    agree = [ref]
    for frame in reversed(pending[:-1]):
        delta = float(_signed_forward(np.array(raw[ref] - raw[frame])))
        n = int(np.round(delta / period))
        allowed = tolerance + spread[ref] + spread[frame]
        if abs(delta - n * period) < allowed and 0 <= n <= (ref - frame) + max_dropped:
            agree.append(frame)
    if len(agree) < confirm:
        return None
    return sorted(agree)


def build_timeline(
    readings: Sequence[LightReading],
    *,
    nominal_fps: float | None = None,
    tolerance_s: float = 0.3e-3,
    min_confidence: float = 0.5,
    confirm: int = 3,
    max_dropped: int = 25,
    duplicate_ratio: float = 0.35,
    recalibrate: bool = True,
) -> Timeline:
    """Fit a camera's frame times from its timing-light readings.

    Parameters
    ----------
    readings : sequence of LightReading, length F
        One reading per frame, in the order the decoder delivered the frames.
    nominal_fps : float, optional
        The container's frame rate, a hint only (used when too few
        consecutive frames are readable to measure the rate).
    tolerance_s : float
        Largest disagreement between a reading and the fitted line for the
        reading to count, s. Readings further off are flagged ``misread``.
    min_confidence : float
        Readings below this confidence do not take part in the fit.
    confirm : int
        Agreeing readings needed to start a segment.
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

    Returns
    -------
    Timeline

    Raises
    ------
    TimingError
        If no segment can be fitted (the lights are unreadable): the message
        says how many frames were readable and what to check.
    """
    timeline = _build_timeline(
        list(readings),
        nominal_fps=nominal_fps,
        tolerance_s=tolerance_s,
        min_confidence=min_confidence,
        confirm=confirm,
        max_dropped=max_dropped,
        duplicate_ratio=duplicate_ratio,
        recalibrate=recalibrate,
    )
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


def _build_timeline(
    readings: list,
    *,
    nominal_fps,
    tolerance_s,
    min_confidence,
    confirm,
    max_dropped,
    duplicate_ratio,
    recalibrate,
) -> Timeline:
    """:func:`build_timeline` without its logging (also run inside the exposure search)."""
    if len(readings) == 0:
        raise TimingError("no frames to time: the video gave no timing-light readings")
    options = dict(
        nominal_fps=nominal_fps,
        tolerance_s=tolerance_s,
        min_confidence=min_confidence,
        confirm=confirm,
        max_dropped=max_dropped,
        duplicate_ratio=duplicate_ratio,
    )
    calibration = None
    if recalibrate:
        try:
            calibration = learn_lamp_calibration(readings, min_confidence=min_confidence)
        except TimingError:
            calibration = None
    if calibration is None:
        return _fit_readings(readings, float("nan"), **options)
    decoded = redecode(readings, calibration)
    # Learn once more from the better decoding (exposure, per-lamp levels).
    try:
        calibration = learn_lamp_calibration(decoded, min_confidence=min_confidence)
        decoded = redecode(readings, calibration)
    except TimingError:
        pass
    timeline = _fit_readings(decoded, calibration.exposure_s, **options)
    if np.isfinite(calibration.exposure_s):
        return timeline
    # No frame lit three thousandths lamps (exposure under ~1 ms): find the
    # exposure that best explains the two-lamp frames given the fitted grid.
    exposure = _search_exposure(readings, calibration, options)
    if not np.isfinite(exposure):
        return timeline
    calibration = replace(calibration, exposure_s=exposure)
    return _fit_readings(redecode(readings, calibration), exposure, **options)


def _search_exposure(readings, calibration, options) -> float:
    """Exposure (s) under which the two-lamp readings fit their frame grid best.

    For each candidate the readings are decoded and the timeline fitted
    again; the score is the RMS residual of the readings known to better than
    a millisecond (two or more thousandths lamps), flagged ones counted at the
    tolerance. Grid 0.05–2 ms, then ±0.05 ms around the best; NaN if the
    score does not depend on it.
    """
    levels = np.stack([r.levels for r in readings])
    tolerance_ms = 1000.0 * options["tolerance_s"]

    def misfit(exposure: float) -> float:
        decoded = decode_level_stack(levels, exposure_s=exposure, calibration=calibration)
        try:
            timeline = _fit_readings(decoded, exposure, **options)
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


def _fit_readings(
    readings,
    exposure: float,
    *,
    nominal_fps,
    tolerance_s,
    min_confidence,
    confirm,
    max_dropped,
    duplicate_ratio,
) -> Timeline:
    """The forward pass (segments, misreads) and the final fits for decoded readings."""
    n_frames = len(readings)
    raw_all = np.array([r.time for r in readings], dtype=float)
    conf_all = np.array([r.confidence for r in readings], dtype=float)
    usable = np.isfinite(raw_all) & (conf_all >= min_confidence)
    frames = np.nonzero(usable)[0]
    if frames.size < confirm:
        raise TimingError(
            f"timing lights readable in only {frames.size} of {n_frames} frames; check that "
            "the panel is in view and found (PanelLocation.from_corners overrides it)"
        )
    if not np.isfinite(exposure):
        used = np.array([r.exposure_s for r in readings])[usable]
        exposure = float(np.median(used[np.isfinite(used)])) if np.isfinite(used).any() else float("nan")
    period = _frame_period(frames, raw_all[frames], nominal_fps)
    raw = {int(f): float(raw_all[f]) for f in frames}
    spread_all = np.array([r.uncertainty_s for r in readings], dtype=float)
    spread = {int(f): float(spread_all[f]) for f in frames}
    # Least-squares weight: a reading known only to a 1 ms lamp counts as a
    # uniform error of that half-width against ~0.05 ms of noise.
    weight = {f: 1.0 / (1.0 + (spread[f] / _NOISE_S) ** 2 / 3.0) for f in spread}

    segments: list[_OpenSegment] = []
    rejected: list[int] = []
    pending: list[int] = []
    last_time: float | None = None
    # A reading that implies dropped frames is held until the next reading
    # confirms it: a misread that lands ahead on the grid would otherwise
    # push every later reading "behind" it.
    tentative: tuple | None = None
    levels = np.stack([r.levels for r in readings])
    duplicate_limit = duplicate_ratio * _typical_change(levels)

    def same_image(a: int, b: int) -> bool:
        return _level_change(levels[a], levels[b]) <= duplicate_limit

    for frame in frames.tolist():
        if segments:
            seg = segments[-1]
            fit = seg.predict(frame, raw[frame], tolerance_s + spread[frame], max_dropped)
            if fit is not None and tentative is not None:
                held, tentative = tentative, None
                # Confirmed if the next reading is later on the grid, or on the
                # same slot as a true duplicate (the same image).
                if fit[0] > held[1] or (fit[0] == held[1] and same_image(held[0], frame)):
                    seg.add(*held, weight[held[0]])
                else:
                    rejected.append(held[0])
                fit = seg.predict(frame, raw[frame], tolerance_s + spread[frame], max_dropped)
            if fit is not None:
                if fit[0] - seg.slots[-1] > frame - seg.frames[-1]:
                    tentative = (frame, *fit)
                else:
                    seg.add(frame, *fit, weight[frame])
                rejected += pending
                pending = []
                continue
            if tentative is not None:
                seg.add(*tentative, weight[tentative[0]])
                tentative = None
        pending.append(frame)
        start = _confirm(pending, raw, spread, period, tolerance_s, confirm, max_dropped)
        if start is None:
            continue
        rejected += [f for f in pending if f not in start]
        pending = []
        if segments:
            last_time = segments[-1].times[-1]
        first = start[0]
        if last_time is None:
            t_first = raw[first]
        else:
            t_first = last_time + float(np.mod(raw[first] - last_time, 10.0))
        segment = _OpenSegment(period, t_first)
        for f in start:
            delta = float(_signed_forward(np.array(raw[f] - raw[first])))
            segment.add(f, int(np.round(delta / period)), t_first + delta, weight[f])
        segments.append(segment)
    if tentative is not None:
        segments[-1].add(*tentative, weight[tentative[0]])
    rejected += pending
    if not segments:
        raise TimingError(
            f"no run of {confirm} timing-light readings agrees on one frame rate among "
            f"{frames.size} readable frames of {n_frames}; the lights are misread — check the "
            "panel location (PanelLocation.from_corners) and the exposure"
        )
    return _assemble(
        readings, raw_all, spread_all, segments, rejected, tolerance_s, exposure, duplicate_limit
    )


def _assemble(
    readings, raw_all, spread_all, segments, rejected, tolerance_s, exposure, duplicate_limit
) -> Timeline:
    """Final fits, slots for every frame, flags and confidences."""
    n_frames = len(readings)
    time = np.full(n_frames, np.nan)
    slot = np.full(n_frames, -1, dtype=int)
    segment_of = np.full(n_frames, -1, dtype=int)
    reading = np.full(n_frames, np.nan)
    accepted = np.zeros(n_frames, dtype=bool)
    flag = np.full(n_frames, "", dtype=object)
    conf = np.array([r.confidence for r in readings], dtype=float)
    lines = []
    for index, seg in enumerate(segments):
        f = np.array(seg.frames)
        k = np.array(seg.slots)
        t = np.array(seg.times)
        w = np.array(seg.weights)
        allowed = tolerance_s + spread_all[f]
        offset, period = _least_squares_line(k, t, w, seg.period0)
        residual = t - (offset + k * period)
        good = np.abs(residual) < allowed
        if good.sum() >= 2 and not good.all():
            offset, period = _least_squares_line(k[good], t[good], w[good], seg.period0)
            residual = t - (offset + k * period)
            good = np.abs(residual) < allowed
        lines.append((offset, period))
        segment_of[f] = index
        slot[f] = k
        reading[f] = t
        accepted[f[good]] = True
        flag[f[~good]] = "misread"
    # Readings that never fitted: misread; no reading at all: unreadable.
    for f in rejected:
        flag[f] = "misread"
    for f in range(n_frames):
        if flag[f] == "" and not accepted[f]:
            if not np.isfinite(raw_all[f]):
                flag[f] = "unreadable"
            elif segment_of[f] < 0:
                flag[f] = "low-confidence"
    # A duplicate repeats its twin's image: a frame on its predecessor's slot
    # whose lamps look different is a reading one slot off, not a duplicate.
    levels = np.stack([r.levels for r in readings])  # (F, 10, 4)
    twin = np.r_[False, accepted[1:] & accepted[:-1] & (segment_of[1:] == segment_of[:-1])]
    twin &= np.r_[False, slot[1:] == slot[:-1]]
    change = np.r_[0.0, _level_change(levels[1:], levels[:-1])]
    fake = twin & (change > duplicate_limit)
    accepted[fake] = False
    flag[fake] = "misread"
    untimed = _place_unaccepted(accepted, segment_of, slot, conf)
    offsets = np.array([line[0] for line in lines])
    periods = np.array([line[1] for line in lines])
    time = offsets[segment_of] + slot * periods[segment_of]
    time[untimed] = np.nan  # between two segments: which clock it belongs to is not known
    residual_ms = np.where(np.isfinite(reading), (reading - time) * 1000.0, np.nan)
    # Unwrap readings that did not join a segment onto the fitted time, for display.
    lonely = ~np.isfinite(reading) & np.isfinite(raw_all)
    reading[lonely] = time[lonely] + _signed_forward(raw_all[lonely] - np.mod(time[lonely], 10.0))
    residual_ms[lonely] = (reading[lonely] - time[lonely]) * 1000.0
    # Duplicates and drops among consecutive accepted frames of one segment.
    prev = np.r_[False, accepted[1:] & accepted[:-1] & (segment_of[1:] == segment_of[:-1])]
    step = np.r_[1, np.diff(slot)]
    flag[prev & (step == 0)] = "duplicate"
    flag[prev & (step > 1)] = "dropped-before"
    fits = []
    for index, (offset, period) in enumerate(lines):
        members = (segment_of == index) & accepted
        res = residual_ms[members]
        member_frames = np.nonzero(members)[0]
        steps = np.diff(slot[segment_of == index])
        fits.append(
            SegmentFit(
                index=index,
                first_frame=int(member_frames[0]) if member_frames.size else -1,
                last_frame=int(member_frames[-1]) if member_frames.size else -1,
                rate=float(1.0 / period),
                offset=float(offset),
                rms_ms=float(np.sqrt(np.mean(res**2))) if res.size else float("nan"),
                max_ms=float(np.abs(res).max()) if res.size else float("nan"),
                n_readings=int(members.sum()),
                n_dropped=int(np.clip(steps - 1, 0, None).sum()),
                n_duplicated=int((steps == 0).sum()),
                exposure_s=float(exposure),
            )
        )
    return Timeline(
        time=time,
        confidence=conf,
        segment=segment_of,
        flag=flag.astype(str),
        slot=slot,
        reading=reading,
        residual_ms=residual_ms,
        segments=tuple(fits),
        exposure_s=float(exposure),
    )


def _level_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Robust size of the difference of lamp levels (..., 10, 4): ``MAD_TO_SIGMA`` × median |a - b|.

    The median over the 40 lamps ignores the few lamps whose state changed,
    so for two exposures of one scene it measures the noise (about √2 times
    a lamp's noise), and for a repeated image it is 0.
    """
    diff = np.abs(np.asarray(a) - np.asarray(b)).reshape(*np.shape(a)[:-2], -1)
    return MAD_TO_SIGMA * np.median(diff, axis=-1)


def _typical_change(levels: np.ndarray) -> float:
    """Median frame-to-frame lamp-level change over a video (F, 10, 4), grey levels."""
    if levels.shape[0] < 2:
        return 0.0
    change = _level_change(levels[1:], levels[:-1])
    change = change[change > 0]  # repeated images do not count
    return float(np.median(change)) if change.size else 0.0


def _least_squares_line(
    k: np.ndarray, t: np.ndarray, w: np.ndarray, period0: float
) -> tuple[float, float]:
    """(time of slot 0, period) fitted to slots k, times t, weights w; period0 if one slot."""
    if np.ptp(k) == 0:
        return float(np.average(t - k * period0, weights=w)), float(period0)
    t_ref = t[0]
    period, intercept = np.polyfit(k.astype(float), t - t_ref, 1, w=np.sqrt(w))
    return float(t_ref + intercept), float(period)


def _place_unaccepted(accepted, segment_of, slot, conf) -> np.ndarray:
    """Give frames without an accepted reading a segment and slot from their neighbours (in place).

    Between two accepted frames of one segment whose slot gap equals their
    frame gap, a frame takes the slot its position implies (confidence 0.5);
    otherwise the slot is interpolated and rounded (0.3), or extrapolated from
    the nearest accepted frame by frame count (0.2). A frame between the
    last accepted frame of one segment and the first of the next is placed
    in the nearer one but gets no time: the break may lie before or after it,
    and a time borrowed from the wrong segment is off by the clock's jump.

    Returns
    -------
    ndarray of shape (F,), bool
        The frames between two segments (confidence 0), whose time is NaN.
    """
    n_frames = accepted.size
    idx = np.arange(n_frames)
    acc = np.nonzero(accepted)[0]
    if acc.size == 0:
        raise TimingError("no timing-light reading fits a frame grid; check the panel location and exposure")
    missing = ~accepted
    untimed = np.zeros(n_frames, dtype=bool)
    if not missing.any():
        return untimed
    before = np.searchsorted(acc, idx, side="right") - 1  # index into acc of previous accepted
    after = before + 1
    m = idx[missing]
    b = before[missing]
    a = after[missing]
    has_b = b >= 0
    has_a = a < acc.size
    fb = np.where(has_b, acc[np.clip(b, 0, acc.size - 1)], -1)
    fa = np.where(has_a, acc[np.clip(a, 0, acc.size - 1)], -1)
    sb = np.where(has_b, segment_of[np.maximum(fb, 0)], -1)
    sa = np.where(has_a, segment_of[np.maximum(fa, 0)], -1)
    kb = slot[np.maximum(fb, 0)]
    ka = slot[np.maximum(fa, 0)]
    same = has_b & has_a & (sb == sa)
    with np.errstate(all="ignore"):
        ratio = np.where(same, (ka - kb) / np.maximum(fa - fb, 1), 1.0)
    exact = same & ((ka - kb) == (fa - fb))
    interp_slot = kb + np.rint((m - fb) * ratio).astype(int)
    use_before = has_b & (~has_a | ((m - fb) <= (fa - m)))
    extrap_slot = np.where(use_before, kb + (m - fb), ka - (fa - m))
    extrap_seg = np.where(use_before, sb, sa)
    slot[m] = np.where(same, interp_slot, extrap_slot)
    segment_of[m] = np.where(same, sb, extrap_seg)
    between = has_b & has_a & (sb != sa)
    conf[m] = np.where(exact, 0.5, np.where(same, 0.3, np.where(between, 0.0, 0.2)))
    untimed[m[between]] = True
    return untimed
