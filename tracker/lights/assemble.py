"""The final fits of a camera's segments: every frame's slot, time, flag and confidence.

Owns steps 4 and 5 of :func:`tracker.lights.timeline.build_timeline`: each
segment found by the forward pass (:mod:`tracker.lights.segments`) is
refitted by weighted least squares and its members off the line flagged
``misread``; a frame on its predecessor's slot is a ``duplicate`` only if its
lamp levels repeat the predecessor's; frames without an accepted reading get
a slot from their accepted neighbours. Segments in, a
:class:`~tracker.artefacts.Timeline` out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.robust import MAD_TO_SIGMA
from tracker.artefacts import SegmentFit, Timeline
from tracker.errors import TimingError
from tracker.lights.segments import OpenSegment, signed_forward

__all__ = ["assemble_timeline", "level_change", "typical_change"]


@dataclass(frozen=True)
class _Frames:
    """Per-frame state of the final fits, F frames (arrays filled in place).

    Attributes
    ----------
    segment_of : ndarray of shape (F,), int
        Segment of each frame, -1 for none.
    slot : ndarray of shape (F,), int
        Frame slot within its segment, -1 for none.
    reading : ndarray of shape (F,)
        The reading unwrapped onto its segment's time, s; NaN for none.
    accepted : ndarray of shape (F,), bool
        Whether the frame's reading is on its segment's line.
    flag : ndarray of shape (F,), object
        '' or the flag's name.
    lines : list of (float, float)
        Per segment, time of slot 0 (s) and period (s).
    """

    segment_of: np.ndarray
    slot: np.ndarray
    reading: np.ndarray
    accepted: np.ndarray
    flag: np.ndarray
    lines: list


def assemble_timeline(
    readings, segments: list[OpenSegment], rejected: list[int], *, tolerance_s: float, exposure: float,
    duplicate_limit: float,
) -> Timeline:
    """Final fits, slots for every frame, flags and confidences.

    Parameters
    ----------
    readings : sequence of LightReading, length F
        The decoded readings the segments were found in.
    segments : list of OpenSegment
        The forward pass's segments (:func:`tracker.lights.segments.find_segments`).
    rejected : list of int
        Frames whose reading joined no segment (flagged ``misread``).
    tolerance_s : float
        Largest residual of an accepted reading, s (widened by its spread).
    exposure : float
        Exposure the readings were decoded with, s (NaN if unknown).
    duplicate_limit : float
        Largest robust lamp-level change of a duplicate from its twin, grey levels.

    Returns
    -------
    Timeline
    """
    raw_all = np.array([r.time for r in readings], dtype=float)
    spread_all = np.array([r.uncertainty_s for r in readings], dtype=float)
    conf = np.array([r.confidence for r in readings], dtype=float)
    frames = _fit_segments(segments, spread_all, tolerance_s, len(readings))
    _flag_unaccepted(frames, rejected, raw_all)
    levels = np.stack([r.levels for r in readings])  # (F, 10, 4)
    _flag_false_duplicates(frames, levels, duplicate_limit)
    untimed = _place_unaccepted(frames.accepted, frames.segment_of, frames.slot, conf)
    time, reading, residual_ms = _fitted_times(frames, raw_all, untimed)
    _flag_steps(frames)
    fits = _segment_fits(frames, residual_ms, exposure)
    return Timeline(
        time=time,
        confidence=conf,
        segment=frames.segment_of,
        flag=frames.flag.astype(str),
        slot=frames.slot,
        reading=reading,
        residual_ms=residual_ms,
        segments=tuple(fits),
        exposure_s=float(exposure),
    )


def _fit_segments(segments, spread_all: np.ndarray, tolerance_s: float, n_frames: int) -> _Frames:
    """Refit each segment by weighted least squares (once more without its outliers)."""
    frames = _Frames(
        segment_of=np.full(n_frames, -1, dtype=int),
        slot=np.full(n_frames, -1, dtype=int),
        reading=np.full(n_frames, np.nan),
        accepted=np.zeros(n_frames, dtype=bool),
        flag=np.full(n_frames, "", dtype=object),
        lines=[],
    )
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
        frames.lines.append((offset, period))
        frames.segment_of[f] = index
        frames.slot[f] = k
        frames.reading[f] = t
        frames.accepted[f[good]] = True
        frames.flag[f[~good]] = "misread"
    return frames


def _flag_unaccepted(frames: _Frames, rejected: list[int], raw_all: np.ndarray) -> None:
    """Readings that never fitted: misread; no reading at all: unreadable; too unsure: low-confidence."""
    flag = frames.flag
    for f in rejected:
        flag[f] = "misread"
    for f in range(flag.size):
        if flag[f] == "" and not frames.accepted[f]:
            if not np.isfinite(raw_all[f]):
                flag[f] = "unreadable"
            elif frames.segment_of[f] < 0:
                flag[f] = "low-confidence"


def _same_segment_as_previous(frames: _Frames) -> np.ndarray:
    """(F,) bool: accepted, and so is the previous frame, in the same segment."""
    accepted, segment_of = frames.accepted, frames.segment_of
    return np.r_[False, accepted[1:] & accepted[:-1] & (segment_of[1:] == segment_of[:-1])]


def _flag_false_duplicates(frames: _Frames, levels: np.ndarray, duplicate_limit: float) -> None:
    """A duplicate repeats its twin's image: a frame on its predecessor's slot
    whose lamps look different is a reading one slot off (``misread``), not a duplicate."""
    slot = frames.slot
    twin = _same_segment_as_previous(frames) & np.r_[False, slot[1:] == slot[:-1]]
    change = np.r_[0.0, level_change(levels[1:], levels[:-1])]
    fake = twin & (change > duplicate_limit)
    frames.accepted[fake] = False
    frames.flag[fake] = "misread"


def _fitted_times(frames: _Frames, raw_all: np.ndarray, untimed: np.ndarray):
    """Every frame's fitted time (F,), its reading unwrapped onto it (F,) and the residual (F,), ms.

    Readings that did not join a segment are unwrapped onto the fitted time,
    for display.
    """
    offsets = np.array([line[0] for line in frames.lines])
    periods = np.array([line[1] for line in frames.lines])
    time = offsets[frames.segment_of] + frames.slot * periods[frames.segment_of]
    time[untimed] = np.nan  # between two segments: which clock it belongs to is not known
    reading = frames.reading
    residual_ms = np.where(np.isfinite(reading), (reading - time) * 1000.0, np.nan)
    lonely = ~np.isfinite(reading) & np.isfinite(raw_all)
    reading[lonely] = time[lonely] + signed_forward(raw_all[lonely] - np.mod(time[lonely], 10.0))
    residual_ms[lonely] = (reading[lonely] - time[lonely]) * 1000.0
    return time, reading, residual_ms


def _flag_steps(frames: _Frames) -> None:
    """Duplicates and drops among consecutive accepted frames of one segment."""
    prev = _same_segment_as_previous(frames)
    step = np.r_[1, np.diff(frames.slot)]
    frames.flag[prev & (step == 0)] = "duplicate"
    frames.flag[prev & (step > 1)] = "dropped-before"


def _segment_fits(frames: _Frames, residual_ms: np.ndarray, exposure: float) -> list[SegmentFit]:
    """One :class:`SegmentFit` per segment, from its accepted members."""
    fits = []
    for index, (offset, period) in enumerate(frames.lines):
        members = (frames.segment_of == index) & frames.accepted
        res = residual_ms[members]
        member_frames = np.nonzero(members)[0]
        steps = np.diff(frames.slot[frames.segment_of == index])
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
    return fits


def level_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Robust size of the difference of lamp levels (..., 10, 4): ``MAD_TO_SIGMA`` × median |a - b|.

    The median over the 40 lamps ignores the few lamps whose state changed,
    so for two exposures of one scene it measures the noise (about √2 times
    a lamp's noise), and for a repeated image it is 0.
    """
    diff = np.abs(np.asarray(a) - np.asarray(b)).reshape(*np.shape(a)[:-2], -1)
    return MAD_TO_SIGMA * np.median(diff, axis=-1)


def typical_change(levels: np.ndarray) -> float:
    """Median frame-to-frame lamp-level change over a video (F, 10, 4), grey levels."""
    if levels.shape[0] < 2:
        return 0.0
    change = level_change(levels[1:], levels[:-1])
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
