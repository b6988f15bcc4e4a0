"""The frame-by-frame Kalman linker of one camera's targets: ``link_iter`` and ``link``.

Shape (after trackpy's ``link_iter`` / ``link``): :func:`link_iter` is the
online core — a generator that takes one frame's detections at a time and
yields that frame's assignments; :func:`link` builds the :class:`Tracks2D`
table from it (:mod:`tracker.tracking.table`) and never mutates its input.

:class:`_Linker` holds a run's state; its :meth:`~_Linker.step` takes one
frame through five phases, in order:

1. **manual** — the frame's placed points (``ManualPoint``) re-seed the
   track of that name (or name the nearest program-named track within
   ``manual_match_px``, or start a new confirmed track) as hard
   measurements, emitted with source ``manual``; the detection each
   replaces is consumed. A "not visible" point takes its target's
   detection away (the detection is consumed, the track coasts).
2. **confirmed** — confirmed tracks, predicted to the frame's time, are
   assigned to the detections (:mod:`tracker.tracking.assign`); a detection
   that is two targets' images merged is withheld
   (:mod:`tracker.tracking.merged`).
3. **tentative** — tentative tracks are assigned to what is left.
4. **births** — every detection left starts a tentative track; with blob
   sizes, one brighter than ``merge_brightness`` × a close confirmed
   track's reference is born merged.
5. **update** — tracks with a detection are updated (a tentative track is
   confirmed after ``confirm_hits`` consecutive hits, its earlier rows
   yielded with the confirming frame; a tentative track that misses is
   dropped); confirmed tracks without one coast (source ``predicted``) and
   end when unseen for more than ``max_coast_s``.

Names yielded by :func:`link_iter` are provisional for program-named
tracks (:func:`link` renumbers them ``T1``, ``T2``, …); a program-named
track a manual point names carries that name for its whole life. The
reasons and figures behind these rules are in ``docs/tracking.md``.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from tracker.artefacts import Tracks2D
from tracker.errors import InputError

from .assign import _assign, _brightness_penalty, _untaken
from .kalman import _Track, _transition
from .merged import _born_merged, _merged, _still_merged
from .params import Assignment, FrameDetections, ManualPoint, TrackingParams, _detections, _normalise_manual
from .table import tracks_table

__all__ = ["link_iter", "link"]

log = logging.getLogger(__name__)


@dataclass(slots=True)
class _Frame:
    """One frame's working state while :meth:`_Linker.step` takes it through its phases.

    Attributes
    ----------
    frame : int
    time : float
        Mid-exposure time, s.
    previous_time : float
        The previous frame's time, s (-inf at the first frame).
    dets : ndarray of shape (N, 2)
        The frame's finite detections, px.
    brightness : list of float, or None
        ``peak × diameter²`` per row of ``dets``; None without blob sizes.
    free : list of int
        Rows of ``dets`` no track has taken yet, in order.
    rows : list of Assignment
        What the frame yields, in the order made.
    fixed : set of int
        Numbers of the tracks a manual point placed.
    hidden : set of str
        Targets a manual point says are not visible.
    hits : dict
        {track number: row of ``dets``} the tracks take.
    merged : set of int
        Numbers of the tracks that coast for a merged blob.
    singles : dict
        {row of ``dets``: one target's brightness near it} for the births.
    born_merged : set of int
        Rows of ``dets`` whose new track is born on a merged blob.
    born : list of _Track
        The tentative tracks this frame starts.
    """

    frame: int
    time: float
    previous_time: float
    dets: np.ndarray
    brightness: list[float] | None
    free: list[int]
    rows: list[Assignment] = field(default_factory=list)
    fixed: set[int] = field(default_factory=set)
    hidden: set[str] = field(default_factory=set)
    hits: dict[int, int] = field(default_factory=dict)
    merged: set[int] = field(default_factory=set)
    singles: dict[int, float] = field(default_factory=dict)
    born_merged: set[int] = field(default_factory=set)
    born: list[_Track] = field(default_factory=list)


class _Linker:
    """One run of the linker: its tracks, and what it remembers from frame to frame.

    Parameters
    ----------
    params : TrackingParams
    by_frame : dict
        {frame: list of ManualPoint} (``_normalise_manual``).
    """

    def __init__(self, params: TrackingParams, by_frame: dict[int, list[ManualPoint]]) -> None:
        self.params = params
        self.by_frame = by_frame
        reserved = {p.target for pts in by_frame.values() for p in pts}
        self.program_names = (f"T{k}" for k in itertools.count(1) if f"T{k}" not in reserved)
        self.numbers = itertools.count()
        self.gate = float(chi2.ppf(params.gate_probability, df=2))
        self.tracks: list[_Track] = []
        self.steps: dict = {}  # (F, Q) by time step (_transition)
        self.last_time = -np.inf
        self.seen_frames: set[int] = set()
        self.ended: list[tuple[float, float, float, float]] = []  # (time, u, v, brightness reference)

    def step(self, fd: FrameDetections) -> list[Assignment]:
        """Take one frame: manual → confirmed → tentative → births → update; its rows.

        Raises
        ------
        InputError
            If the frame's time is not after the previous frame's, or its
            detections are not (N, 2).
        """
        f = self._begin(fd)
        self._manual(f)
        self._confirmed(f)
        self._tentative(f)
        self._births(f)
        self._update(f)
        return f.rows

    def warn_unapplied(self) -> None:
        """Log the manual points of frames the run never saw."""
        unused = sorted(set(self.by_frame) - self.seen_frames)
        if unused:
            log.warning("manual points for frames %s were not applied: those frames have no detections", unused)

    def _begin(self, fd: FrameDetections) -> _Frame:
        """Check the frame's time, read its detections and predict every track to it."""
        t, frame = float(fd.time), int(fd.frame)
        if not math.isfinite(t) or t <= self.last_time:
            raise InputError(
                f"frame {frame} has time {t} s, not after the previous frame's {self.last_time} s; "
                "pass frames in increasing time."
            )
        previous_time = self.last_time
        step, self.last_time = t - self.last_time, t
        self.seen_frames.add(frame)
        dets, brightness = _detections(fd, frame)
        if self.tracks:
            # Every track was moved to, or started at, the previous frame's
            # time, so all take the same step.
            F, Q = _transition(step, self.params, self.steps)
            for tr in self.tracks:
                tr.predict(F, Q)
        return _Frame(frame, t, previous_time, dets, brightness, list(range(dets.shape[0])))

    def _manual(self, f: _Frame) -> None:
        """Phase 1: the frame's manual points re-seed, name or start tracks and consume their detections."""
        params = self.params
        for p in self.by_frame.get(f.frame, []):
            if not p.visible:
                f.hidden.add(p.target)
                continue
            uv = np.asarray(p.uv, float)
            tr = _track_for_manual(self.tracks, p.target, uv, params)
            if tr is None:
                tr = _Track(next(self.numbers), p.target, True, uv, f.time, params, params.manual_sigma_px)
                self.tracks.append(tr)
            else:
                tr.name, tr.manual, tr.confirmed = p.target, True, True
                tr.backlog = []
                tr.seed(uv, params.manual_sigma_px, params, keep_motion=True)
            tr.last_seen = f.time
            f.fixed.add(tr.number)
            if f.free:
                d = np.hypot(*(f.dets[f.free] - uv).T)
                if d.min() <= params.manual_match_px:
                    del f.free[int(np.argmin(d))]
            f.rows.append(Assignment(f.frame, f.time, tr.number, tr.name, float(uv[0]), float(uv[1]), "manual"))

    def _confirmed(self, f: _Frame) -> None:
        """Phase 2: confirmed tracks take detections; merged blobs are withheld."""
        params = self.params
        confirmed = [tr for tr in self.tracks if tr.confirmed and tr.number not in f.fixed]
        # A seeded track that missed the last frame returns only close to its prediction.
        returning = np.array([params.max_return_px if tr.manual and tr.last_seen < f.previous_time else np.inf
                              for tr in confirmed])
        penalty = None if f.brightness is None else _brightness_penalty(confirmed, f.brightness, f.free, params)
        pairs, in_gate = _assign(confirmed, f.dets[f.free], self.gate, params.min_gate_px, returning, penalty)
        withheld, partners = _merged(confirmed, dict(pairs), in_gate, f.dets, f.free, f.brightness, params)
        # A target a manual point hides takes no detection (the detection is still consumed).
        f.hits = {confirmed[a].number: f.free[b] for a, b in pairs
                  if a not in withheld and confirmed[a].name not in f.hidden}
        f.merged = {confirmed[a].number for a in withheld | partners}
        f.free = _untaken(f.free, pairs)

    def _tentative(self, f: _Frame) -> None:
        """Phase 3: tentative tracks take what the confirmed ones left."""
        tentative = [tr for tr in self.tracks if not tr.confirmed]
        if tentative:
            pairs, _ = _assign(tentative, f.dets[f.free], self.gate, self.params.min_gate_px)
            f.hits.update((tentative[a].number, f.free[b]) for a, b in pairs if tentative[a].name not in f.hidden)
            f.free = _untaken(f.free, pairs)

    def _births(self, f: _Frame) -> None:
        """Phase 4: every detection left starts a tentative track, born merged if two targets' bright."""
        params = self.params
        if f.brightness is not None and f.free:
            if self.ended:
                self.ended = [e for e in self.ended if f.time - e[0] <= params.max_coast_s]
            f.singles, f.born_merged, partners = _born_merged(f.dets, f.free, f.brightness, self.tracks,
                                                              self.ended, f.hits, params)
            f.merged.update(partners)
        if f.merged:
            log.debug("frame %d: tracks %s coast for a merged blob", f.frame, sorted(f.merged))
        for j in f.free:
            tr = _Track(next(self.numbers), "", False, f.dets[j], f.time, params, params.measurement_sigma_px)
            tr.inherited, tr.born_merged = f.singles.get(j), j in f.born_merged
            if f.brightness is not None and not tr.born_merged:
                tr.brightness.append(f.brightness[j])
            source = "predicted" if tr.born_merged else "detected"
            tr.backlog.append(Assignment(f.frame, f.time, tr.number, "", float(f.dets[j, 0]), float(f.dets[j, 1]),
                                         source, tr.born_merged))
            f.born.append(tr)

    def _update(self, f: _Frame) -> None:
        """Phase 5: update, confirm, coast or end every track; the births join them."""
        survivors: list[_Track] = []
        for tr in self.tracks:
            if tr.number in f.fixed:
                survivors.append(tr)
            elif tr.number in f.hits:
                self._measured(tr, f)
                survivors.append(tr)
            elif tr.confirmed and self._coasted(tr, f):
                survivors.append(tr)
            # an unconfirmed track that misses is dropped
        for tr in f.born:
            if self.params.confirm_hits <= 1:
                self._confirm(tr, f)
            survivors.append(tr)
        self.tracks = survivors

    def _measured(self, tr: _Track, f: _Frame) -> None:
        """Update ``tr`` with its detection and emit (or hold back, while tentative) its row."""
        j = f.hits[tr.number]
        uv = f.dets[j]
        # With H given, filterpy takes z as the column it is and skips reshaping it.
        tr.kf.update(uv.reshape(2, 1), H=tr.kf.H)
        tr.last_seen = f.time
        tr.hits += 1
        if f.brightness is not None and _still_merged(tr, f.brightness[j], f.time, self.params):
            # Born on a merged blob and still as bright: followed, not trusted.
            uv = tr.uv
            row = Assignment(f.frame, f.time, tr.number, tr.name, float(uv[0]), float(uv[1]), "predicted", True)
        else:
            if f.brightness is not None:
                tr.brightness.append(f.brightness[j])
            row = Assignment(f.frame, f.time, tr.number, tr.name, float(uv[0]), float(uv[1]), "detected")
        if tr.confirmed:
            f.rows.append(row)
        else:
            tr.backlog.append(row)
            if tr.hits >= self.params.confirm_hits:
                self._confirm(tr, f)

    def _coasted(self, tr: _Track, f: _Frame) -> bool:
        """Emit the prediction of a confirmed track without a detection; False when it ends instead."""
        if f.time - tr.last_seen > self.params.max_coast_s:
            log.debug("track %s ends at frame %d (unseen %.3f s)", tr.name, f.frame, f.time - tr.last_seen)
            reference = tr.reference_brightness()
            if reference is not None:
                self.ended.append((f.time, *tr.uv.tolist(), reference))
            return False
        uv = tr.uv
        f.rows.append(Assignment(f.frame, f.time, tr.number, tr.name, float(uv[0]), float(uv[1]), "predicted",
                                 tr.number in f.merged and tr.name not in f.hidden))
        return True

    def _confirm(self, tr: _Track, f: _Frame) -> None:
        """Confirm a tentative track: a program name, and its held-back rows emitted under it."""
        tr.confirmed = True
        tr.name = next(self.program_names)
        f.rows.extend(Assignment(r.frame, r.time, r.track, tr.name, r.u, r.v, r.source, r.merged)
                      for r in tr.backlog)
        tr.backlog = []


def link_iter(
    frames: Iterable[FrameDetections],
    params: TrackingParams = TrackingParams(),
    manual: Mapping | Sequence[ManualPoint] | None = None,
) -> Iterator[list[Assignment]]:
    """Track targets frame by frame; yield each frame's assignments.

    Parameters
    ----------
    frames : iterable of FrameDetections
        One camera's frames in increasing time (frames may be missing).
    params : TrackingParams
        Tracking options.
    manual : sequence of ManualPoint, or mapping whose values are ManualPoints
        or sequences of them, optional
        Corrections; they always win over the automation.

    Yields
    ------
    list of Assignment
        This frame's rows: one per confirmed track (``detected``,
        ``predicted`` or ``manual``; ``merged`` on the ``predicted`` rows of
        a merged blob), plus the earlier rows of a track confirmed in this
        frame.

    Raises
    ------
    InputError
        If frame times do not increase or detections are not (N, 2).
    """
    linker = _Linker(params, _normalise_manual(manual))
    for fd in frames:
        yield linker.step(fd)
    linker.warn_unapplied()


def _track_for_manual(tracks: list[_Track], name: str, uv: np.ndarray, params: TrackingParams) -> _Track | None:
    """The track a manual point re-seeds: its namesake, else the nearest program track."""
    for tr in tracks:
        if tr.name == name:
            return tr
    best, best_d = None, params.manual_match_px
    for tr in tracks:
        if tr.manual:
            continue
        d = float(np.hypot(*(tr.uv - uv)))
        if d <= best_d:
            best, best_d = tr, d
    return best


def link(
    frames: Iterable[FrameDetections],
    params: TrackingParams = TrackingParams(),
    manual: Mapping | Sequence[ManualPoint] | None = None,
) -> Tracks2D:
    """Track one camera's targets and build the table (the input is not changed).

    Parameters
    ----------
    frames : iterable of FrameDetections
        One camera's frames in increasing time.
    params : TrackingParams
        Tracking options.
    manual : sequence of ManualPoint, or mapping of them, optional
        Corrections (see :func:`link_iter`).

    Returns
    -------
    Tracks2D
        Rows sorted by frame then target; static spots dropped (when
        ``params.drop_static``) and listed in ``static_spots``; ``merged``
        marks the rows withheld as merged blobs (see
        :mod:`tracker.tracking.table`).
    """
    rows = [r for frame_rows in link_iter(frames, params, manual) for r in frame_rows]
    reserved = {str(p.target) for pts in _normalise_manual(manual).values() for p in pts} if rows else set()
    return tracks_table(rows, params, reserved)
