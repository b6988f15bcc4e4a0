"""Which of one camera's tracks behave like markers on a moving body.

A room gives a camera many bright spots that are not markers: posters,
shelf items, the parked calibration structure, specks of noise. The tracker
follows whatever it is given, so a spot that comes and goes, or a cluster of
spots a few pixels apart, becomes a track that sits still, flickers or hops
from one spot to the next. :func:`filter_tracks` judges every track on its
whole life and drops those that do not move like a marker:

- ``short``: fewer than ``min_rows`` measured rows, or measured over less
  than ``min_duration_s``;
- ``intermittent``: measured in fewer than ``min_detected_fraction`` of its
  rows (the rest coasting), as a spot flickering at the detection threshold;
- ``hopping``: at least ``min_hops`` jumps — a frame-to-frame step of
  ``hop_px`` (or ``hop_noise_factor`` × its noise) or more between two
  steps under a quarter of it: from one spot to another, where a body can
  at most stop or start in a frame;
- ``static``: its measured positions stay within ``static_extent_px`` (or
  ``static_noise_factor`` × its own noise, when that is larger) of their
  median for ``static_fraction`` of its rows — a still spot whose centroid
  jitters more than the tracker's 0.5 px static test allows;
- ``inconsistent brightness``: the median change of ``peak × diameter²``
  from one measured row to the next exceeds ``max_brightness_change`` (a
  factor) — a track stepping between different spots.

The noise of a track is read off the same second differences: for a smooth
path sampled with white noise σ, ``x_k − (x_{k−1} + x_{k+1}) / 2`` has a
standard deviation of σ √1.5 per axis, so the lower quartile of its length
(Rayleigh) estimates σ whatever the path, and whatever share of it hops.

Tracks with a manual row are never dropped: a person said they are targets.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from tracker.artefacts import Tracks2D
from tracker.errors import ConfigError, check_positive_fields

log = logging.getLogger(__name__)

__all__ = ["MarkerTestParams", "REASONS", "filter_tracks", "without_tracks", "track_behaviour", "verdicts",
           "background_rows", "split_tracks"]

#: Rows each side of a possible change of brightness level.
_LEVEL_ROWS = 5

#: Why a track is not a marker, in the order the tests are made.
REASONS = ("short", "intermittent", "hopping", "static", "inconsistent brightness")


@dataclass(frozen=True)
class MarkerTestParams:
    """Thresholds of :func:`filter_tracks` (see the module notes).

    Attributes
    ----------
    min_rows : int
        Fewest measured rows of a marker's track.
    min_duration_s : float
        Shortest time from a marker track's first measured row to its last, s.
    min_detected_fraction : float
        Least share of a track's rows that are measured (not coasted).
    static_extent_px : float
        A track whose measured rows stay this close to their median is
        static, px.
    static_noise_factor : float
        ... or within this many times its own noise.
    static_fraction : float
        Share of the measured rows that must stay that close.
    hop_px : float
        A step this long between two short ones is a jump, px.
    hop_noise_factor : float
        ... when it is also this many times the track's noise.
    min_hops : int
        Jumps that make a track hopping.
    max_brightness_change : float
        Largest median ratio of consecutive measured brightnesses (> 1).
    split_level_change : float
        A track whose brightness level (median of ``_LEVEL_ROWS`` measured
        rows) before a row and after it differ by this factor or more is
        two objects: it is split there (:func:`split_tracks`).
    split_jump_px : float
        A measured row this far (or ``hop_noise_factor`` × the noise) off
        the midpoint of its neighbours starts a new piece, px.
    """

    min_rows: int = 8
    min_duration_s: float = 0.07
    min_detected_fraction: float = 0.7
    static_extent_px: float = 2.0
    static_noise_factor: float = 4.0
    static_fraction: float = 0.9
    hop_px: float = 2.0
    hop_noise_factor: float = 8.0
    min_hops: int = 2
    max_brightness_change: float = 1.3
    split_level_change: float = 1.6
    split_jump_px: float = 6.0

    def __post_init__(self) -> None:
        check_positive_fields(self)
        if self.min_detected_fraction > 1 or self.static_fraction > 1:
            raise ConfigError("MarkerTestParams fractions must lie in (0, 1].")
        if self.split_level_change <= 1:
            raise ConfigError(
                f"MarkerTestParams.split_level_change is {self.split_level_change}; give a ratio above 1."
            )
        if self.max_brightness_change <= 1:
            raise ConfigError(
                f"MarkerTestParams.max_brightness_change is {self.max_brightness_change}; give a ratio above 1."
            )


def track_behaviour(frame: np.ndarray, time: np.ndarray, uv: np.ndarray, measured: np.ndarray,
                    brightness: np.ndarray | None, params: MarkerTestParams) -> str:
    """Why one track is not a marker's, or ``""`` when it behaves like one.

    Parameters
    ----------
    frame : ndarray of shape (R,), int
        The track's rows' frames, increasing.
    time : ndarray of shape (R,)
        s.
    uv : ndarray of shape (R, 2)
        px.
    measured : ndarray of shape (R,), bool
        Rows that were detected (or placed), not coasted.
    brightness : ndarray of shape (R,), or None
        ``peak × diameter²`` of the measured rows (others ignored).
    params : MarkerTestParams

    Returns
    -------
    str
        One of :data:`REASONS`, or ``""``.
    """
    n = int(measured.sum())
    t = time[measured]
    if n < params.min_rows or t[-1] - t[0] < params.min_duration_s:
        return "short"
    first, last = np.flatnonzero(measured)[[0, -1]]
    if n < params.min_detected_fraction * (last - first + 1):
        return "intermittent"
    f, p = frame[measured], uv[measured]
    noise, deviation = _noise_and_deviation(f, p)
    if _hops(f, p, max(params.hop_px, params.hop_noise_factor * noise)) >= params.min_hops:
        return "hopping"
    extent = max(params.static_extent_px, params.static_noise_factor * noise)
    if np.mean(np.hypot(*(p - np.median(p, axis=0)).T) <= extent) >= params.static_fraction:
        return "static"
    if brightness is not None:
        b = np.asarray(brightness, float)[measured]
        b = b[np.isfinite(b) & (b > 0)]
        if len(b) >= 2 and np.median(np.abs(np.diff(np.log(b)))) > math.log(params.max_brightness_change):
            return "inconsistent brightness"
    return ""


def _hops(frame: np.ndarray, uv: np.ndarray, min_jump_px: float) -> int:
    """Jumps: a frame-to-frame step over ``min_jump_px`` with both neighbouring steps under a quarter of it.

    A body stops or starts within a frame at most (a heel strike: steps
    5, 5, 0, 0 px), so one step between two still ones is a track moving
    from one spot to another, not a marker.
    """
    if len(frame) < 4:
        return 0
    consecutive = np.diff(frame) == 1
    step = np.where(consecutive, np.hypot(*np.diff(uv, axis=0).T), np.nan)
    middle, before, after = step[1:-1], step[:-2], step[2:]
    with np.errstate(invalid="ignore"):
        jump = (middle > min_jump_px) & (before < middle / 4) & (after < middle / 4)
    return int(jump.sum())


def _noise_and_deviation(frame: np.ndarray, uv: np.ndarray) -> tuple[float, np.ndarray]:
    """A track's noise σ (px) and each interior row's distance (px) from its neighbours' midpoint.

    Only rows whose neighbours are the frames just before and after count.
    """
    if len(frame) < 3:
        return 0.0, np.zeros(0)
    step = np.diff(frame)
    consecutive = (step[:-1] == 1) & (step[1:] == 1)
    deviation = np.hypot(*(uv[1:-1] - (uv[:-2] + uv[2:]) / 2)[consecutive].T)
    if deviation.size == 0:
        return 0.0, deviation
    # Per axis the deviation has std σ√1.5; its 2D length is Rayleigh, whose
    # lower quartile is σ√1.5 · √(2 ln 4/3): a quartile, not the median, so
    # that a track hopping every other frame does not look noisy instead.
    noise = float(np.percentile(deviation, 25)) / (math.sqrt(1.5) * math.sqrt(2 * math.log(4 / 3)))
    return noise, deviation


def verdicts(tracks: Tracks2D, brightness: np.ndarray | None = None,
             params: MarkerTestParams = MarkerTestParams()) -> dict[str, str]:
    """``{track name: reason}`` of the tracks that are not markers' (arguments of :func:`filter_tracks`)."""
    if brightness is not None and len(brightness) != len(tracks):
        raise ValueError(f"brightness has {len(brightness)} rows for {len(tracks)} track rows")
    manual = set(np.unique(tracks.target[tracks.source == "manual"]).tolist())
    measured = tracks.source != "predicted"
    uv = tracks.uv
    out = {}
    for name, rows in _track_rows(tracks):
        if name in manual:
            continue
        reason = track_behaviour(tracks.frame[rows], tracks.time[rows], uv[rows], measured[rows],
                                 None if brightness is None else brightness[rows], params)
        if reason:
            out[name] = reason
    return out


def _track_rows(tracks: Tracks2D) -> Iterator[tuple[str, np.ndarray]]:
    """Each track's name and rows (indices, by frame; ties in table order), the tracks in order of first appearance.

    One stable sort of the whole table by (track, frame) instead of a
    comparison of every row's name per track.
    """
    names, first, code = np.unique(tracks.target, return_index=True, return_inverse=True)
    code = code.ravel()
    order = np.lexsort((tracks.frame, code))  # stable: equal frames keep the table's order
    bounds = np.searchsorted(code[order], np.arange(len(names) + 1))
    for c in np.argsort(first, kind="stable").tolist():
        yield str(names[c]), order[bounds[c]:bounds[c + 1]]


def background_rows(tracks: Tracks2D, not_markers: dict[str, str], radius_px: float = 1.0,
                    min_repeats: int = 5) -> np.ndarray:
    """Rows (indices) of ``tracks`` that are background: detections of non-marker tracks at a place that recurs.

    A detected row of a track in ``not_markers`` with at least
    ``min_repeats`` such rows, itself included, within ``radius_px``, of at
    least two different tracks, is a spot of the room that comes and goes
    (each return a new track). A marker's detection that a clutter track
    took once in passing has no such company, nor has a slow marker's
    short piece of track: they are kept.
    """
    from scipy.spatial import cKDTree

    rows = np.flatnonzero(np.isin(tracks.target, list(not_markers)) & (tracks.source == "detected"))
    if len(rows) < min_repeats:
        return np.zeros(0, dtype=np.int64)
    tree = cKDTree(tracks.uv[rows])
    owner = np.unique(tracks.target[rows], return_inverse=True)[1]
    near = tree.query_ball_point(tracks.uv[rows], radius_px)
    recurs = np.array([len(n) >= min_repeats and len(set(owner[n].tolist())) >= 2 for n in near], bool)
    return rows[recurs]


def split_tracks(tracks: Tracks2D, brightness: np.ndarray | None = None,
                 params: MarkerTestParams = MarkerTestParams()) -> Tracks2D:
    """``tracks`` with each program track cut where it passed from one object to another.

    A track is cut before a measured row that lies ``split_jump_px`` (or
    ``hop_noise_factor`` × its noise) off the midpoint of its neighbours —
    a change of velocity of twice that within a frame, which no body makes
    —, before the first row after a coast that lies as far off the path
    before it, extrapolated (the spot the track coasted past, then a
    marker passing it), and where its brightness level changes by ``split_level_change``
    (the blob of a spot of the room, then a marker's, or the reverse). The
    pieces after the first get fresh names ``T<n>`` above every name in
    use; tracks with manual rows are not cut.
    """
    manual = set(np.unique(tracks.target[tracks.source == "manual"]).tolist())
    target = tracks.target.astype(object).copy()
    numbers = [int(n[1:]) for n in np.unique(tracks.target) if n[:1] == "T" and n[1:].isdigit()]
    fresh = max(numbers, default=0)
    uv, measured = tracks.uv, tracks.source != "predicted"
    for name, rows in _track_rows(tracks):
        if name in manual:
            continue
        cuts = _cuts(tracks.frame[rows], uv[rows], measured[rows], None if brightness is None else brightness[rows],
                     params)
        for start, stop in zip(cuts, cuts[1:] + [len(rows)]):
            fresh += 1
            target[rows[start:stop]] = f"T{fresh}"
    if (target == tracks.target).all():
        return tracks
    log.debug("split_tracks: %d track(s) cut into %d", len(tracks.targets), len(np.unique(target)))
    return dataclasses.replace(tracks, target=target.astype(str))


def _cuts(frame: np.ndarray, uv: np.ndarray, measured: np.ndarray, brightness: np.ndarray | None,
          params: MarkerTestParams) -> list[int]:
    """Positions (into the track's rows) where a new piece of the track starts (none: []).

    ``frame`` (R,), ``uv`` (R, 2) px, ``measured`` (R,) bool and
    ``brightness`` (R,) are the track's rows in frame order.
    """
    measured = np.flatnonzero(measured)
    if len(measured) < 2 * _LEVEL_ROWS:
        return []
    f, p = frame[measured], uv[measured]
    noise, _ = _noise_and_deviation(f, p)
    starts = set()
    step = np.diff(f)
    consecutive = (step[:-1] == 1) & (step[1:] == 1)
    deviation = np.hypot(*(p[1:-1] - (p[:-2] + p[2:]) / 2).T)
    limit = max(params.split_jump_px, params.hop_noise_factor * noise)
    jump = consecutive & (deviation > limit)
    starts.update((np.flatnonzero(jump) + 1).tolist())
    # After a coast: the first row back against the path before it, extrapolated.
    for k in np.flatnonzero(step > 1) + 1:
        if k >= 2 and f[k - 1] - f[k - 2] == 1:
            ahead = p[k - 1] + (p[k - 1] - p[k - 2]) * (f[k] - f[k - 1])
            if np.hypot(*(p[k] - ahead)) > limit:
                starts.add(int(k))
    if brightness is not None:
        level = np.log(np.maximum(brightness[measured], 1e-9))
        # The level before row k is window k - L's median, after it window k's
        # (k = L .. n - L); a median along the windows' axis is the one each
        # window gives alone (one of its values, L being odd, or NaN).
        window = np.median(np.lib.stride_tricks.sliding_window_view(level, _LEVEL_ROWS), axis=1)
        change = np.abs(window[_LEVEL_ROWS:] - window[:-_LEVEL_ROWS]) >= math.log(params.split_level_change)
        if change.any():  # one cut at a level change per pass: the rest are judged on their own
            starts.add(_LEVEL_ROWS + int(np.argmax(change)))
    # A cut starts at the measured row; coasted rows before it stay with the piece they follow.
    return sorted(int(measured[k]) for k in starts if 0 < k < len(measured))


def filter_tracks(tracks: Tracks2D, brightness: np.ndarray | None = None,
                  params: MarkerTestParams = MarkerTestParams()) -> Tracks2D:
    """``tracks`` without the tracks that do not behave like markers.

    Parameters
    ----------
    tracks : Tracks2D
        One camera's tracks.
    brightness : ndarray of shape (R,), optional
        ``peak × diameter²`` per row of ``tracks`` (NaN on coasted rows);
        without it the brightness test is not made.
    params : MarkerTestParams

    Returns
    -------
    Tracks2D
        The kept rows (order unchanged); ``dropped`` counts the dropped
        tracks by reason (added to those already counted).
    """
    return without_tracks(tracks, verdicts(tracks, brightness, params))


def without_tracks(tracks: Tracks2D, not_markers: dict[str, str]) -> Tracks2D:
    """``tracks`` without the tracks ``not_markers`` names (``{name: reason}``, :func:`verdicts`).

    The kept rows keep their order; ``dropped`` counts the dropped tracks by
    reason (added to those already counted).
    """
    dropped: dict[str, list[str]] = {}
    for name, reason in not_markers.items():
        dropped.setdefault(reason, []).append(name)
    keep = ~np.isin(tracks.target, [n for names in dropped.values() for n in names])
    if not keep.all():
        log.debug("filter_tracks: not markers: %s", "; ".join(f"{r} {', '.join(n)}" for r, n in dropped.items()))
    counts = dict(tracks.dropped)
    for reason, names in dropped.items():
        counts[reason] = counts.get(reason, 0) + len(names)
    sel = np.flatnonzero(keep)
    return dataclasses.replace(
        tracks, frame=tracks.frame[sel], time=tracks.time[sel], target=tracks.target[sel], u=tracks.u[sel],
        v=tracks.v[sel], source=tracks.source[sel], merged=tracks.merged[sel],
        dropped=counts,
    )
