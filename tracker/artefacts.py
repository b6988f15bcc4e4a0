"""The typed values the stages hand each other and the output files hold.

One type per artefact: a camera's frame times (:class:`Timeline`), what one
decoding pass found (:class:`Scan`), a camera's 2D tracks (:class:`Tracks2D`),
the 3D trajectories (:class:`Points3D`) and the ankle angles
(:class:`AnglesResult`). Producers build them, :mod:`tracker.formats` writes
and reads them, and nothing here imports anything of the pipeline: this module
sits below every other part of :mod:`tracker` but :mod:`tracker.errors`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from solver.jca import AnkleAngles
from solver.rolling_shutter import row_time_offset_s

__all__ = ["SOURCES", "AnglesResult", "Points3D", "Scan", "SegmentFit", "Timeline", "Tracks2D"]

SOURCES: tuple[str, str, str] = ("detected", "predicted", "manual")
"""Where a 2D position came from (``tracks2d.csv``'s ``source`` column, SPEC §5)."""

@dataclass(frozen=True)
class SegmentFit:
    """One recording segment's frame grid.

    Attributes
    ----------
    index : int
        Segment number, from 0.
    first_frame, last_frame : int
        First and last frame index of the segment (accepted readings).
    rate : float
        Fitted frame rate, frames per second.
    offset : float
        Fitted time of slot 0 (the segment's first accepted frame's slot), s.
    rms_ms : float
        RMS residual of the accepted readings about the fitted line, ms.
    max_ms : float
        Largest absolute residual of the accepted readings, ms.
    n_readings : int
        Accepted readings.
    n_dropped : int
        Frame slots missing between accepted frames (dropped frames).
    n_duplicated : int
        Frames that repeat the previous frame's slot.
    exposure_s : float
        The camera's exposure duration, s (NaN if unknown).
    """

    index: int
    first_frame: int
    last_frame: int
    rate: float
    offset: float
    rms_ms: float
    max_ms: float
    n_readings: int
    n_dropped: int
    n_duplicated: int
    exposure_s: float


@dataclass(frozen=True)
class Timeline:
    """Every frame's time for one camera.

    Attributes
    ----------
    time : ndarray of shape (F,)
        Fitted mid-exposure time per frame, s, unwrapped forward from the
        first reading; NaN for a frame between two segments whose own
        reading was not accepted (it may belong to either clock).
    confidence : ndarray of shape (F,)
        0–1: the reading's confidence for frames whose reading fits; lower for
        frames timed from their neighbours.
    segment : ndarray of shape (F,) int
        Segment of each frame.
    flag : ndarray of shape (F,) str
        '' for a good reading; else ``duplicate`` (repeats the previous
        frame's slot), ``dropped-before`` (slots missing before it),
        ``misread`` (the reading disagrees with the fit), ``low-confidence``
        (the reading was doubtful), ``unreadable`` (no reading).
    slot : ndarray of shape (F,) int, or None
        Frame slot ``k`` within its segment.
    reading : ndarray of shape (F,), or None
        The reading itself, unwrapped onto the fitted time, s (NaN where there
        is none).
    residual_ms : ndarray of shape (F,), or None
        Reading minus fitted time, ms (NaN where there is no reading).
    segments : tuple of SegmentFit, or None
    exposure_s : float
        The camera's exposure duration, s (NaN if unknown).
    readout_s : float
        The camera's rolling-shutter readout: start of image row 0's exposure
        to start of row ``H``'s, s; 0 for a global shutter. Each row starts
        ``readout_s / H`` after the one above it.
    image_height : int or None
        Image height ``H``, px (None when unknown; needed only when
        ``readout_s`` is not 0).
    readout_source : str
        Where ``readout_s`` comes from: ``""`` (a global shutter assumed,
        nothing looked for), ``"given"`` (by the user) or ``"estimated"``
        (from the panel; 0 when no rolling shutter was seen).

    Times are those of the frame's reference row, its middle image row
    ``(H - 1) / 2`` (SPEC.md §2); :meth:`row_times` gives the time of any
    other row (:func:`solver.rolling_shutter.row_time_offset_s`). For a
    global shutter every row is at the frame's time.

    ``timestamps.csv`` holds ``time``, ``confidence``, ``segment`` and
    ``flag`` only: a timeline read from it
    (:func:`tracker.formats.timestamps_csv.read_timestamps_csv`) has None for
    the fields the file does not hold (and for ``segment`` and ``flag`` when
    the file lacks those columns) and NaN ``exposure_s``.
    """

    time: np.ndarray
    confidence: np.ndarray
    segment: np.ndarray | None
    flag: np.ndarray | None
    slot: np.ndarray | None
    reading: np.ndarray | None
    residual_ms: np.ndarray | None
    segments: tuple | None
    exposure_s: float
    readout_s: float = 0.0
    image_height: int | None = None
    readout_source: str = ""

    def row_times(self, frame, v) -> np.ndarray:
        """Time of image row ``v`` of frame ``frame``, s.

        Parameters
        ----------
        frame : int or array_like of int
            Frame index(es).
        v : float or array_like
            Image row coordinate(s), px (SPEC.md §2), broadcast with
            ``frame``.

        Returns
        -------
        ndarray
            ``time[frame] + (v - (H - 1) / 2) * readout_s / H``, s (NaN where
            the frame's time or ``v`` is NaN).
        """
        offset = row_time_offset_s(v, self.readout_s, self.image_height)
        return np.asarray(self.time, dtype=float)[np.asarray(frame)] + offset


@dataclass(frozen=True)
class Scan:
    """What one decoding pass over a video found, frame by frame.

    Attributes
    ----------
    camera : str
        Camera name (the video's file stem).
    path : str
        The video file.
    shape : tuple of int
        Frame (height, width), pixels.
    panel_corners : ndarray of shape (4, 2)
        The timing-light board's corners, px.
    timeline : Timeline
        Every frame's time, confidence, segment and flag.
    offsets : ndarray of shape (F + 1,)
        Blobs of frame ``i`` are rows ``offsets[i]:offsets[i+1]`` of the arrays below.
    uv : ndarray of shape (B, 2)
        Blob centroids, px.
    diameter : ndarray of shape (B,)
        Blob diameters, px.
    peak : ndarray of shape (B,)
        Background-subtracted peak grey level.
    """

    camera: str
    path: str
    shape: tuple[int, int]
    panel_corners: np.ndarray
    timeline: Timeline
    offsets: np.ndarray
    uv: np.ndarray
    diameter: np.ndarray
    peak: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.offsets) - 1

    def frame_uv(self, frame: int) -> np.ndarray:
        """Blob centroids (n, 2) of one frame."""
        return self.uv[self.offsets[frame] : self.offsets[frame + 1]]


@dataclass(frozen=True)
class Tracks2D:
    """One camera's tracks as columns, one row per target and frame.

    Rows come as their producer orders them (:func:`tracker.tracking.link`:
    by frame, then target).

    Attributes
    ----------
    frame : ndarray of shape (R,), int
    time : ndarray of shape (R,), float
        s; NaN where the frame has no time.
    target : ndarray of shape (R,), str
        Target name, or a structure point's name (``CP1``…) in the
        calibration frames of the rows written to ``tracks2d.csv``.
    u, v : ndarray of shape (R,), float
        px (SPEC §2 convention); NaN where not visible.
    source : ndarray of shape (R,), str
        One of :data:`SOURCES`.
    static_spots : ndarray of shape (K, 2), or None
        Median positions of tracks dropped as static spots, px.
    merged : ndarray of shape (R,), bool, or None
        True on the ``predicted`` rows where the target coasted because its
        detection was withheld as a merged blob (two images in one); None
        when constructing gives all False.
    dropped : mapping of str to int, or None
        Tracks left out because they do not behave like markers, counted
        by reason (:func:`tracker.tracking.markers.filter_tracks`); empty from
        :func:`link`.

    Tracks known only by their rows (:meth:`from_rows`, e.g. read from
    ``tracks2d.csv``, which holds none of them) have None for
    ``static_spots``, ``merged`` and ``dropped``.
    """

    frame: np.ndarray
    time: np.ndarray
    target: np.ndarray
    u: np.ndarray
    v: np.ndarray
    source: np.ndarray
    static_spots: np.ndarray | None = field(default_factory=lambda: np.zeros((0, 2)))
    merged: np.ndarray | None = None
    dropped: Mapping[str, int] | None = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.merged is None:
            object.__setattr__(self, "merged", np.zeros(len(self.frame), bool))

    @classmethod
    def from_rows(cls, frame, time, target, u, v, source) -> Tracks2D:
        """Tracks known only by their rows: ``static_spots``, ``merged`` and ``dropped`` None (not known)."""
        tracks = cls(frame, time, target, u, v, source)
        for name in ("static_spots", "merged", "dropped"):
            object.__setattr__(tracks, name, None)
        return tracks

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def merged_frames(self) -> dict[str, np.ndarray]:
        """Frames (int, sorted) withheld as merged blobs, per target that has any."""
        if self.merged is None:
            raise ValueError("these tracks do not say which rows were merged (read from tracks2d.csv)")
        return {str(name): np.sort(self.frame[self.merged & (self.target == name)])
                for name in np.unique(self.target[self.merged])}

    @property
    def targets(self) -> tuple[str, ...]:
        """Target names in order of first appearance."""
        names, first = np.unique(self.target, return_index=True)
        return tuple(str(n) for n in names[np.argsort(first, kind="stable")])

    def rows(self, selection: np.ndarray) -> Tracks2D:
        """The rows ``selection`` (bool mask or indices) as new tracks; this value is unchanged.

        ``static_spots`` and ``dropped`` are kept whole, ``merged`` is selected
        with the rows (None stays None).
        """
        tracks = Tracks2D(self.frame[selection], self.time[selection], self.target[selection],
                          self.u[selection], self.v[selection], self.source[selection],
                          self.static_spots, None if self.merged is None else self.merged[selection],
                          self.dropped)
        if self.merged is None:
            object.__setattr__(tracks, "merged", None)
        return tracks

    def for_target(self, name: str) -> Tracks2D:
        """The rows of one target (a new value; this one is unchanged)."""
        return self.rows(self.target == name)

    @property
    def uv(self) -> np.ndarray:
        """Positions as an (R, 2) array, px."""
        return np.stack([self.u, self.v], axis=1)


@dataclass(frozen=True)
class Points3D:
    """3D trajectories on the common time base.

    Attributes
    ----------
    times : ndarray of shape (T,)
        Seconds on the timing-light clock.
    names : tuple of str
        Target names, P of them.
    points : ndarray of shape (T, P, 3)
        Unfiltered positions in the structure's frame and unit; NaN where
        fewer than two cameras saw the target.
    residual : ndarray of shape (T, P)
        RMS reprojection residual, pixels.
    n_cameras : ndarray of shape (T, P)
        Cameras whose rays were intersected (saw the target, ray not dropped).
    filtered : ndarray of shape (T, P, 3)
        Low-pass filtered positions (NaN where ``points`` is).
    cutoff_hz : ndarray of shape (P,), or None
        The cutoff used per target (NaN: not filtered; None: not known).
    dropped : ndarray of shape (T, P, C), bool, or None
        Rays dropped as outliers, per camera in the order of ``cameras``.
    sigma : ndarray of shape (T, P, 3)
        Standard error of ``points`` along x, y, z (structure unit),
        propagated from ``noise_px``; NaN where ``points`` is.
    noise_px : ndarray of shape (C,), or None
        Each camera's pixel noise used (px, one coordinate), NaN when no
        point was intersected.
    cameras : tuple of str, or None
        The cameras' names, C of them, in the order of ``dropped`` and
        ``noise_px``.

    ``points3d.csv`` holds every field but ``cutoff_hz`` and ``noise_px``
    (None when read back, :func:`tracker.formats.points3d_csv.read_points3d_csv`);
    its ``dropped`` column names only the cameras whose rays were dropped.
    """

    times: np.ndarray
    names: tuple[str, ...]
    points: np.ndarray
    residual: np.ndarray
    n_cameras: np.ndarray
    filtered: np.ndarray
    cutoff_hz: np.ndarray | None
    dropped: np.ndarray | None = None
    sigma: np.ndarray | None = None
    noise_px: np.ndarray | None = None
    cameras: tuple[str, ...] | None = None

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.times))) if len(self.times) > 1 else float("nan")


@dataclass(frozen=True)
class AnglesResult:
    """Ankle angles on the common time base, degrees.

    Attributes
    ----------
    times : ndarray of shape (T,)
        Seconds.
    unfiltered, filtered : AnkleAngles
        From the unfiltered and the filtered trajectories.
    """

    times: np.ndarray
    unfiltered: AnkleAngles
    filtered: AnkleAngles
