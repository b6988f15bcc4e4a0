"""The forward pass that finds a camera's recording segments on its frame grid.

Owns the sequential RANSAC of :func:`tracker.lights.timeline.build_timeline`
(step 3 there): readings walked in frame order join the open segment's
running least-squares line, or wait until ``confirm`` of them agree on a
grid of their own and start a new segment. Readings in, segments (frame,
slot, unwrapped time, weight) and the rejected frames out; the final fits
are :mod:`tracker.lights.assemble`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from tracker.errors import TimingError

__all__ = ["BACKWARD_S", "OpenSegment", "Readable", "find_segments", "frame_period", "signed_forward"]

logger = logging.getLogger(__name__)

_NOISE_S = 0.05e-3
"""Typical noise of a reading's time, s (for weighting quantised readings)."""
BACKWARD_S = 0.5
"""How far before the last accepted time a reading may be and still count as
near it (noise, duplicates); anything earlier is taken as forward by the wrap."""


class OpenSegment:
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
        delta = np.mod(reading - last_t + BACKWARD_S, 10.0) - BACKWARD_S
        time = last_t + delta
        slot = int(np.round((time - offset) / period))
        residual = time - (offset + slot * period)
        frame_gap = frame - self.frames[-1]
        slot_gap = slot - self.slots[-1]
        if abs(residual) < tolerance and 0 <= slot_gap <= frame_gap + max_dropped:
            return slot, time
        return None


def signed_forward(delta: np.ndarray) -> np.ndarray:
    """Clock differences mod 10 s into [-BACKWARD_S, 10 - BACKWARD_S)."""
    return np.mod(delta + BACKWARD_S, 10.0) - BACKWARD_S


def frame_period(frames: np.ndarray, raw: np.ndarray, nominal_fps: float | None) -> float:
    """Frame interval from readings one frame apart (median), else 1 / nominal_fps."""
    steps = np.diff(frames) == 1
    d = signed_forward(np.diff(raw))[steps]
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
        delta = float(signed_forward(np.array(raw[ref] - raw[frame])))
        n = int(np.round(delta / period))
        allowed = tolerance + spread[ref] + spread[frame]
        if abs(delta - n * period) < allowed and 0 <= n <= (ref - frame) + max_dropped:
            agree.append(frame)
    if len(agree) < confirm:
        return None
    return sorted(agree)


@dataclass(frozen=True)
class Readable:
    """The readings that take part in the fit, keyed by frame.

    Attributes
    ----------
    frames : ndarray of shape (R,), int
        Frames with a finite reading of enough confidence, in order.
    raw : dict of int to float
        Each such frame's reading, s modulo 10.
    spread : dict of int to float
        Its ``uncertainty_s`` (half-width of a one-lamp reading's interval), s.
    weight : dict of int to float
        Its least-squares weight: a reading known only to a 1 ms lamp counts
        as a uniform error of that half-width against ~0.05 ms of noise.
    period : float
        Frame interval, s (:func:`frame_period`).
    n_frames : int
        Frames in the video, readable or not.
    """

    frames: np.ndarray
    raw: dict
    spread: dict
    weight: dict
    period: float
    n_frames: int

    @classmethod
    def from_readings(cls, readings, *, min_confidence: float, confirm: int, nominal_fps) -> "Readable":
        """The usable readings of a camera and its frame interval.

        Raises
        ------
        TimingError
            If fewer than ``confirm`` readings are usable, or the frame rate
            cannot be told.
        """
        raw_all = np.array([r.time for r in readings], dtype=float)
        conf_all = np.array([r.confidence for r in readings], dtype=float)
        usable = np.isfinite(raw_all) & (conf_all >= min_confidence)
        frames = np.nonzero(usable)[0]
        if frames.size < confirm:
            raise TimingError(
                f"timing lights readable in only {frames.size} of {len(readings)} frames; check that "
                "the panel is in view and found (PanelLocation.from_corners overrides it)"
            )
        period = frame_period(frames, raw_all[frames], nominal_fps)
        raw = {int(f): float(raw_all[f]) for f in frames}
        spread_all = np.array([r.uncertainty_s for r in readings], dtype=float)
        spread = {int(f): float(spread_all[f]) for f in frames}
        weight = {f: 1.0 / (1.0 + (spread[f] / _NOISE_S) ** 2 / 3.0) for f in spread}
        return cls(frames, raw, spread, weight, period, len(readings))


def find_segments(
    readable: Readable, same_image, *, tolerance_s: float, confirm: int, max_dropped: int
) -> tuple[list[OpenSegment], list[int]]:
    """Walk the readable frames once: the segments they make and the frames rejected.

    Parameters
    ----------
    readable : Readable
    same_image : callable (int, int) -> bool
        Whether two frames' lamp levels repeat one image (a true duplicate).
    tolerance_s : float
        Gate around a segment's line, s (widened by each reading's spread).
    confirm : int
        Agreeing waiting readings that start a segment.
    max_dropped : int
        Most missing slots between two consecutive frames of a segment.

    Returns
    -------
    segments : list of OpenSegment
        In order; every accepted (frame, slot, unwrapped time, weight).
    rejected : list of int
        Frames whose reading joined no segment.

    Raises
    ------
    TimingError
        If no ``confirm`` readings agree on one frame grid.
    """
    walk = _ForwardPass(readable, same_image, tolerance_s, confirm, max_dropped)
    for frame in readable.frames.tolist():
        if not walk.join(frame):
            walk.wait(frame)
    return walk.finish()


class _ForwardPass:
    """The state of :func:`find_segments`: open segments, waiting and rejected readings."""

    def __init__(self, readable: Readable, same_image, tolerance_s: float, confirm: int, max_dropped: int):
        self.readable = readable
        self.same_image = same_image
        self.tolerance_s = tolerance_s
        self.confirm = confirm
        self.max_dropped = max_dropped
        self.segments: list[OpenSegment] = []
        self.rejected: list[int] = []
        self.pending: list[int] = []
        # A reading that implies dropped frames is held until the next reading
        # confirms it: a misread that lands ahead on the grid would otherwise
        # push every later reading "behind" it.
        self.tentative: tuple | None = None

    def _predict(self, seg: OpenSegment, frame: int):
        gate = self.tolerance_s + self.readable.spread[frame]
        return seg.predict(frame, self.readable.raw[frame], gate, self.max_dropped)

    def join(self, frame: int) -> bool:
        """Add the frame to the open segment if it fits there (True), settling a held reading."""
        if not self.segments:
            return False
        seg = self.segments[-1]
        weight = self.readable.weight
        fit = self._predict(seg, frame)
        if fit is not None and self.tentative is not None:
            held, self.tentative = self.tentative, None
            # Confirmed if the next reading is later on the grid, or on the
            # same slot as a true duplicate (the same image).
            if fit[0] > held[1] or (fit[0] == held[1] and self.same_image(held[0], frame)):
                seg.add(*held, weight[held[0]])
            else:
                self.rejected.append(held[0])
            fit = self._predict(seg, frame)
        if fit is not None:
            if fit[0] - seg.slots[-1] > frame - seg.frames[-1]:
                self.tentative = (frame, *fit)
            else:
                seg.add(frame, *fit, weight[frame])
            self.rejected += self.pending
            self.pending = []
            return True
        if self.tentative is not None:
            seg.add(*self.tentative, weight[self.tentative[0]])
            self.tentative = None
        return False

    def wait(self, frame: int) -> None:
        """Hold the frame among the waiting readings; start a segment if enough agree."""
        r = self.readable
        self.pending.append(frame)
        start = _confirm(self.pending, r.raw, r.spread, r.period, self.tolerance_s, self.confirm, self.max_dropped)
        if start is None:
            return
        self.rejected += [f for f in self.pending if f not in start]
        self.pending = []
        first = start[0]
        if not self.segments:
            t_first = r.raw[first]
        else:
            last_time = self.segments[-1].times[-1]
            t_first = last_time + float(np.mod(r.raw[first] - last_time, 10.0))
        segment = OpenSegment(r.period, t_first)
        for f in start:
            delta = float(signed_forward(np.array(r.raw[f] - r.raw[first])))
            segment.add(f, int(np.round(delta / r.period)), t_first + delta, r.weight[f])
        self.segments.append(segment)

    def finish(self) -> tuple[list[OpenSegment], list[int]]:
        """The segments and rejected frames once every frame is walked."""
        if self.tentative is not None:
            self.segments[-1].add(*self.tentative, self.readable.weight[self.tentative[0]])
        self.rejected += self.pending
        if not self.segments:
            r = self.readable
            raise TimingError(
                f"no run of {self.confirm} timing-light readings agrees on one frame rate among "
                f"{r.frames.size} readable frames of {r.n_frames}; the lights are misread — check the "
                "panel location (PanelLocation.from_corners) and the exposure"
            )
        return self.segments, self.rejected
