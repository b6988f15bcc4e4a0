"""The :class:`Tracks2D` table of one camera, built from the rows the linker yields.

The decisions that need a track's whole life are made here, not by the
online linker:

- a track with at least ``static_min_rows`` measured rows of which
  ``static_fraction`` stay within ``static_max_px`` of their median is a
  static spot (a reflection, a bead, a lamp), not a target: dropped and
  listed in ``Tracks2D.static_spots`` (when ``drop_static``); manually named
  tracks are never dropped;
- a track left with no measured row (born on a merged blob that never
  split) is dropped;
- a track's final name holds for its whole life; program-chosen names are
  ``T1``, ``T2``, … in order of first appearance (ties: by ``u``, then
  ``v``), skipping the names manual points use.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence

import numpy as np

from tracker.artefacts import Tracks2D

from .params import Assignment, TrackingParams

log = logging.getLogger(__name__)


def tracks_table(rows: Sequence[Assignment], params: TrackingParams, reserved: set[str]) -> Tracks2D:
    """One camera's table from every row :func:`tracker.tracking.linker.link_iter` yielded.

    Parameters
    ----------
    rows : sequence of Assignment
        All rows of a run, in the order yielded.
    params : TrackingParams
        Tracking options (the static-spot test).
    reserved : set of str
        Target names the manual points use: no program name takes one.

    Returns
    -------
    Tracks2D
        Rows sorted by frame then target (see the module notes).
    """
    if not rows:
        empty = np.zeros(0)
        return Tracks2D(empty.astype(int), empty, empty.astype(str), empty, empty, empty.astype(str))
    track = np.array([r.track for r in rows])
    frame = np.array([r.frame for r in rows], dtype=np.int64)
    time = np.array([r.time for r in rows])
    u = np.array([r.u for r in rows])
    v = np.array([r.v for r in rows])
    source = np.array([r.source for r in rows])
    merged = np.array([r.merged for r in rows], dtype=bool)
    names = np.array([r.target for r in rows], dtype=object)

    # A track's final name holds for its whole life (a manual point may have
    # named a program track part-way).
    numbers, inverse = np.unique(track, return_inverse=True)
    last = np.zeros(numbers.size, dtype=np.int64)
    np.maximum.at(last, inverse, np.arange(track.size))
    track_name = names[last].astype(str)
    manual_named = np.zeros(numbers.size, bool)
    manual_named[inverse[source == "manual"]] = True

    measured = source != "predicted"
    keep_track, static = _kept_tracks(inverse, numbers.size, manual_named, measured, frame, u, v, params)
    keep = keep_track[inverse]
    target = _targets(inverse, keep_track & ~manual_named, track_name, frame, u, v, reserved)

    order = np.lexsort((target[keep].astype(str), frame[keep]))
    sel = np.flatnonzero(keep)[order]
    tracks = Tracks2D(
        frame=frame[sel],
        time=time[sel],
        target=target[sel].astype(str),
        u=u[sel],
        v=v[sel],
        source=source[sel],
        static_spots=np.array(static).reshape(-1, 2),
        merged=merged[sel],
    )
    withheld = tracks.merged_frames()
    if withheld:
        log.debug("link: merged blobs withheld (the targets coast, rows 'predicted'): %s",
                  "; ".join(f"{name} frames {_frame_runs(f)}" for name, f in withheld.items()))
    return tracks


def _kept_tracks(inverse: np.ndarray, n_tracks: int, manual_named: np.ndarray, measured: np.ndarray,
                 frame: np.ndarray, u: np.ndarray, v: np.ndarray, params: TrackingParams
                 ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Which tracks are kept, and the static spots dropped.

    Parameters
    ----------
    inverse : ndarray of shape (R,), int
        Track index of each row.
    n_tracks : int
    manual_named : ndarray of shape (n_tracks,), bool
        Tracks with a manual row (never dropped as static).
    measured : ndarray of shape (R,), bool
        Rows not ``predicted``.
    frame, u, v : ndarray of shape (R,)
        Rows' frames and positions, px.
    params : TrackingParams

    Returns
    -------
    keep_track : ndarray of shape (n_tracks,), bool
    static : list of ndarray of shape (2,)
        Median position of each static track dropped, px.
    """
    keep_track = np.ones(n_tracks, bool)
    static = []
    if params.drop_static:
        for k in range(n_tracks):
            if manual_named[k]:
                continue
            sel = (inverse == k) & measured
            if sel.sum() < params.static_min_rows:
                continue
            pts = np.stack([u[sel], v[sel]], axis=1)
            centre = np.median(pts, axis=0)
            if np.mean(np.hypot(*(pts - centre).T) <= params.static_max_px) >= params.static_fraction:
                keep_track[k] = False
                static.append(centre)
    if static:
        log.debug("link: %d static spot(s) dropped at %s", len(static), np.round(static, 1).tolist())
    # A track born on a merged blob that never split has no measured row: it
    # tells nothing of any one target.
    unmeasured = np.bincount(inverse[measured], minlength=n_tracks) == 0
    if unmeasured.any():
        log.debug("link: %d track(s) of merged blobs only dropped (frames %s)", int(unmeasured.sum()),
                  "; ".join(_frame_runs(np.sort(frame[inverse == k])) for k in np.flatnonzero(unmeasured)))
        keep_track &= ~unmeasured
    return keep_track, static


def _targets(inverse: np.ndarray, program: np.ndarray, track_name: np.ndarray, frame: np.ndarray,
             u: np.ndarray, v: np.ndarray, reserved: set[str]) -> np.ndarray:
    """Each row's final target name (R,), object: program names ``T1``, ``T2``, … by first appearance.

    ``program`` (T,), bool, marks the kept tracks no manual point named; the
    others keep ``track_name``, their last name.
    """
    first = np.full(program.size, np.iinfo(np.int64).max)
    np.minimum.at(first, inverse, np.arange(inverse.size))
    chosen = [k for k in np.argsort(first, kind="stable") if program[k]]
    fresh = (f"T{n}" for n in itertools.count(1) if f"T{n}" not in reserved)
    # Ties (tracks born in the same frame) go by position, so the names do not
    # depend on the order of the detections within a frame.
    rename = {k: next(fresh) for k in sorted(chosen, key=lambda k: (frame[first[k]], u[first[k]], v[first[k]]))}
    target_of = np.array([rename.get(k, track_name[k]) for k in range(program.size)], dtype=object)
    return target_of[inverse]


def _frame_runs(frames: np.ndarray) -> str:
    """Sorted frame numbers as runs: ``"26-36, 40"``."""
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    runs = np.split(frames, breaks)
    return ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)
