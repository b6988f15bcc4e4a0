"""One camera's part after its scan: the thesis's GO2 step, automated.

Everything here works on the camera's :class:`~tracker.artefacts.Scan`
(:mod:`tracker.scan`), never on pixels, and on one camera only:

1. the calibration frames: the leading run of frames that show the same still
   constellation of beads (within the first timeline segment), or the whole
   separate calibration video;
2. the control points: averaged over those frames and identified
   (:mod:`tracker.identify`), a person's ``CP…`` rows winning;
3. the targets: Kalman-tracked through the motion frames (:mod:`tracker.tracking`).

The identification search and the linker (scipy.spatial, filterpy, scipy.stats)
are imported where used: a run whose cameras' tracks are all cached needs neither.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.structure import Structure
from tracker.artefacts import Scan, Tracks2D
from tracker.blobs import BlobParams
from tracker.errors import CalibrationError
from tracker.identify import Identification
from tracker.tracking import (FrameDetections, ManualPoint, MarkerTestParams, StaticParams, TrackingParams,
                              at_static_spots, background_rows, filter_tracks, split_tracks, static_spots, verdicts,
                              without_tracks)

log = logging.getLogger(__name__)

__all__ = ["TrackParams", "CameraResult", "CameraIdentification", "calibration_split", "identify_structure",
           "identify_camera", "track_targets", "track_detections", "track_camera", "control_point_rows"]


@dataclass(frozen=True)
class TrackParams:
    """Options of one camera's tracking.

    Attributes
    ----------
    blobs : BlobParams
        Detection options.
    tracking : TrackingParams
        Kalman tracking options.
    markers : MarkerTestParams
        What a marker's track must look like (:mod:`tracker.tracking.markers`).
    static_tolerance_px : float
        How far (px) a bead may move between calibration frames and still
        count as standing still.
    min_calibration_frames : int
        Fewest still frames accepted as a calibration sequence (SPEC: 5).
    background : StaticParams or None
        How the spots of the room that stay put through the motion frames
        are told (:mod:`tracker.tracking.static_spots`); their detections are not
        tracked. None tracks every detection.
    """

    blobs: BlobParams = field(default_factory=BlobParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    markers: MarkerTestParams = field(default_factory=MarkerTestParams)
    static_tolerance_px: float = 1.0
    min_calibration_frames: int = 5
    background: StaticParams | None = field(default_factory=StaticParams)


@dataclass(frozen=True)
class CameraResult:
    """One camera's finished 2D part.

    Attributes
    ----------
    camera : str
    calibration : Scan
        The scan holding the calibration frames (the motion scan itself
        unless a separate calibration video was given).
    motion : Scan
    calibration_frames : ndarray of int
        Frame indices (of ``calibration``) averaged for the control points.
    motion_frames : ndarray of int
        Frame indices (of ``motion``) tracked for targets.
    identification : Identification
    tracks : Tracks2D
        Targets in the motion frames.
    fixed : dict or None
        Control points a person placed (corrections file): {name: (u, v)} px.
    """

    camera: str
    calibration: Scan
    motion: Scan
    calibration_frames: np.ndarray
    motion_frames: np.ndarray
    identification: Identification
    tracks: Tracks2D
    fixed: dict[str, tuple[float, float]] | None = None


@dataclass(frozen=True)
class CameraIdentification:
    """One camera's identified control points, before its targets are tracked.

    Attributes
    ----------
    scan : Scan
        The scan holding the calibration frames.
    frames : ndarray of int
        Frame indices (of ``scan``) averaged for the control points.
    identification : Identification
    fixed : dict or None
        Control points a person placed (corrections file): {name: (u, v)} px.
    """

    scan: Scan
    frames: np.ndarray
    identification: Identification
    fixed: dict[str, tuple[float, float]] | None


def calibration_split(
    scan: Scan,
    params: TrackParams,
    *,
    whole: bool = False,
    fixed: dict[str, tuple[float, float]] | None = None,
    placed_frames: Sequence[int] = (),
) -> np.ndarray:
    """Frame indices of the calibration sequence at the start of ``scan``.

    Parameters
    ----------
    scan : Scan
    params : TrackParams
    whole : bool
        True for a separate calibration video: every readable frame counts.
    fixed : dict, optional
        Control points a person placed (corrections file), {name: (u, v)} px:
        they join the still constellation the frames are tested against.
    placed_frames : sequence of int
        Frames holding those rows: the corrections file says the structure
        stands there, so the sequence runs at least through the last of them.

    Returns
    -------
    ndarray of int
        The leading still frames of the first timeline segment.

    Raises
    ------
    CalibrationError
        Fewer than ``params.min_calibration_frames`` still frames and no
        control point placed (the message says what to film or add).
    """
    good = np.flatnonzero(scan.timeline.flag == "")
    first_segment = good[scan.timeline.segment[good] == scan.timeline.segment[good[0]]] if len(good) else good
    if whole:
        return good
    from tracker.identify.static import count_static_frames
    placed = np.array([uv for uv in (fixed or {}).values() if np.isfinite(uv).all()]).reshape(-1, 2)
    frames_uv = [scan.frame_uv(i) for i in first_segment]
    n_still = count_static_frames(
        frames_uv, tolerance_px=params.static_tolerance_px, min_frames=params.min_calibration_frames,
        reference=placed,
    )
    named = np.flatnonzero(np.isin(first_segment, np.asarray(placed_frames, dtype=int)))
    if len(named):
        n_still = max(n_still, int(named[-1]) + 1)
    if n_still < 1 or (n_still < params.min_calibration_frames and not len(named)):
        first = int(first_segment[0]) if len(first_segment) else 0
        raise CalibrationError(
            f"{scan.path}: the calibration structure was not seen standing still in the first "
            f"{params.min_calibration_frames} frames; film it still for at least "
            f"{params.min_calibration_frames} frames at the start, give the calibration as "
            f"--calibration-videos, or place its beads in the corrections file (rows such as "
            f"'{scan.camera},{first},CP1,u,v')"
        )
    return first_segment[:n_still]


def identify_structure(
    scan: Scan,
    frames: np.ndarray,
    structure: Structure,
    fixed: dict[str, tuple[float, float]] | None,
    params: TrackParams,
    lens=None,
) -> Identification:
    """Average the still frames and decide which blob is which control point.

    Every point seen at one place in more than 30 % of the frames is a
    candidate, scored by how bead-like it is (its presence, a size shared with the other beads,
    brightness: :func:`tracker.identify.candidates.bead_likeness`) so that in a cluttered room the
    least bead-like are set aside first.
    """
    from tracker.identify.candidates import bead_likeness
    from tracker.identify.identify import identify_control_points
    from tracker.identify.static import static_constellation
    rows = [slice(scan.offsets[i], scan.offsets[i + 1]) for i in frames]
    # A bead hidden by a poster's glare in most frames is still a candidate;
    # its low presence only ranks it lower.
    constellation = static_constellation(
        [scan.uv[r] for r in rows], tolerance_px=params.static_tolerance_px, min_fraction=0.3,
        attributes=[np.column_stack([scan.diameter[r], scan.peak[r]]) for r in rows],
    )
    priority = bead_likeness(constellation, len(frames), n_beads=len(structure.names))
    if lens is not None:  # a lens file's camera (process --lens): identified on ideal pixels
        from tracker.lens.identify import identify_through_lens

        return identify_through_lens(constellation.uv, structure, lens=lens, fixed=fixed, camera_name=scan.camera,
                                     frame=int(frames[0]), priority=priority)
    return identify_control_points(
        constellation.uv, structure, fixed=fixed, camera_name=scan.camera, frame=int(frames[0]),
        priority=priority,
    )


def _fixed_control_points(
    manual: Sequence[ManualPoint], structure: Structure, frames: np.ndarray
) -> tuple[dict[str, tuple[float, float]] | None, list[int]]:
    """A person's control-point placements in ``frames``: ({name: (u, v)}, frames used).

    Several rows for one point (different frames) are averaged; a row with
    empty ``u,v`` (the point not visible) is ``(nan, nan)`` unless the point
    is placed in another frame.
    """
    frame_set = {int(f) for f in frames}
    placed: dict[str, list] = {}
    hidden: set[str] = set()
    used: set[int] = set()
    for m in manual:
        if m.target not in structure.names or m.frame not in frame_set:
            continue
        used.add(int(m.frame))
        if not m.visible:
            hidden.add(m.target)
        else:
            placed.setdefault(m.target, []).append(np.asarray(m.uv, float))
    fixed = {k: tuple(np.mean(v, axis=0)) for k, v in placed.items()}
    fixed.update({k: (np.nan, np.nan) for k in hidden - set(placed)})
    return fixed or None, sorted(used)


def identify_camera(
    motion: Scan,
    calibration: Scan | None,
    structure: Structure,
    manual: Sequence[ManualPoint],
    params: TrackParams,
    lens=None,
) -> CameraIdentification:
    """One camera's calibration frames and identified control points.

    The corrections file's ``CP…`` rows are read first: they join the
    still-frames test, extend the calibration sequence to their frames, and
    win over the identification (six or more placed: no search at all).

    Parameters
    ----------
    motion : Scan
        The camera's motion video.
    calibration : Scan or None
        Its separate calibration video (every readable frame a calibration
        frame); None when the calibration frames lead the motion video.
    structure : Structure
    manual : sequence of ManualPoint
        The corrections file's rows for this camera.
    params : TrackParams
    lens : BoardLens, optional
        The camera's lens file (``process --lens``): identified on ideal pixels
        (:func:`tracker.lens.identify.identify_through_lens`).

    Raises
    ------
    CalibrationError
        No still calibration sequence, or the control points cannot be
        identified (the camera named, and the rows to add).
    """
    separate = calibration is not None
    cal_scan = calibration if separate else motion
    good = np.flatnonzero(cal_scan.timeline.flag == "")
    segment = good if separate or not len(good) else \
        good[cal_scan.timeline.segment[good] == cal_scan.timeline.segment[good[0]]]
    fixed, placed_frames = _fixed_control_points(manual, structure, segment)
    frames = calibration_split(cal_scan, params, whole=separate, fixed=fixed,
                               placed_frames=placed_frames)
    identification = identify_structure(cal_scan, frames, structure, fixed, params, lens)
    return CameraIdentification(cal_scan, np.asarray(frames), identification, fixed)


def track_camera(
    motion: Scan,
    calibrated: CameraIdentification,
    structure: Structure,
    manual: Sequence[ManualPoint],
    params: TrackParams,
) -> CameraResult:
    """Kalman-track one camera's targets through its motion frames.

    The motion frames are those after the calibration sequence (every frame
    of a motion video with its own calibration video), less the frames the
    timeline flags ``duplicate``. The corrections' rows naming control
    points are left out.
    """
    if calibrated.scan is motion:
        frames = np.arange(int(calibrated.frames[-1]) + 1, motion.n_frames)
    else:
        frames = np.arange(motion.n_frames)
    frames = frames[motion.timeline.flag[frames] != "duplicate"]
    targets = [m for m in manual if m.target not in structure.names]
    tracks = track_targets(motion, frames, targets, params)
    log.info("%s: %d targets tracked through %d frames; %d static spot(s) dropped; not markers: %s",
             motion.camera, len(tracks.targets), len(frames), len(tracks.static_spots),
             ", ".join(f"{n} {r}" for r, n in tracks.dropped.items()) or "none")
    return CameraResult(
        motion.camera, calibrated.scan, motion, calibrated.frames, frames,
        calibrated.identification, tracks, calibrated.fixed,
    )


def track_targets(
    scan: Scan,
    frames: np.ndarray,
    manual: Sequence[ManualPoint],
    params: TrackParams,
    exclude: np.ndarray | None = None,
    exclude_radius_px: float = 3.0,
) -> Tracks2D:
    """Kalman-track the blobs of ``frames`` (:func:`track_detections`).

    Detections on the room's static spots, learned over ``frames``
    (``params.background``, :mod:`tracker.tracking.static_spots`), are not tracked;
    the spots are listed with the tracker's own in ``static_spots``.
    ``exclude`` (n, 2) px are positions of still things known not to be
    targets (e.g. the control points when a calibration frame is tracked).
    """
    timeline = scan.timeline
    clock = _tracking_clock(timeline.time)
    frame_set = {int(i) for i in frames}
    manual = [m for m in manual if m.frame in frame_set]
    frames_uv = [scan.frame_uv(int(i)) for i in frames]
    spots, at_spot = _static_background(frames_uv, clock[frames], manual, params.background)
    detections = []
    for k, i in enumerate(frames):
        rows = slice(scan.offsets[i], scan.offsets[i + 1])
        uv, diameter, peak = scan.uv[rows], scan.diameter[rows], scan.peak[rows]
        keep = ~at_spot[k]
        if exclude is not None and len(uv) and len(exclude):
            keep &= np.linalg.norm(uv[:, None, :] - exclude[None, :, :], axis=2).min(axis=1) > exclude_radius_px
        if not keep.all():
            uv, diameter, peak = uv[keep], diameter[keep], peak[keep]
        # The blobs' sizes let the tracker tell two targets' images merged into one.
        detections.append(FrameDetections(frame=int(i), time=float(clock[i]), uv=uv,
                                          diameter=diameter, peak=peak))
    tracks = track_detections(detections, manual, params)
    if len(spots):
        tracks = dataclasses.replace(tracks, static_spots=np.vstack([spots, tracks.static_spots]))
    # Positions in untimed frames are kept (a person reads them in tracks2d.csv), without a time.
    untimed = ~np.isfinite(timeline.time[tracks.frame]) if len(tracks) else np.zeros(0, bool)
    if untimed.any():
        tracks = dataclasses.replace(tracks, time=np.where(untimed, np.nan, tracks.time))
    return tracks


def track_detections(detections: list[FrameDetections], manual: Sequence[ManualPoint], params: TrackParams
                     ) -> Tracks2D:
    """Kalman-track one camera's detections and keep the tracks that behave like markers.

    A track that passed from one object to another is cut there first
    (:func:`tracker.tracking.markers.split_tracks`); naming joins a marker's
    pieces again.

    The tracks left out are counted in the result's ``dropped`` (:func:`~tracker.tracking.markers.verdicts`).
    When some of them were spots of the room that came and went (not the
    tracker's always-there static spots), their recurring detections are
    taken out and the frames tracked again, so that no marker's track is
    drawn aside by them; the counts are those of both passes.
    """
    from tracker.tracking.linker import link
    tracks = link(detections, params.tracking, manual=manual)
    brightness = _row_brightness(tracks, detections)
    tracks = split_tracks(tracks, brightness, params.markers)
    not_markers = verdicts(tracks, brightness, params.markers)
    background = background_rows(tracks, not_markers)
    first = without_tracks(tracks, not_markers)
    if len(background) == 0:
        return first
    detections = _without(detections, tracks, background)
    tracks = link(detections, params.tracking, manual=manual)
    brightness = _row_brightness(tracks, detections)
    second = filter_tracks(split_tracks(tracks, brightness, params.markers), brightness, params.markers)
    counts = dict(first.dropped)
    for reason, n in second.dropped.items():
        counts[reason] = counts.get(reason, 0) + n
    log.debug("%d background detections taken out; tracked again", len(background))
    return dataclasses.replace(second, dropped=counts)


def _without(detections: list[FrameDetections], tracks: Tracks2D, rows: np.ndarray) -> list[FrameDetections]:
    """``detections`` less the blobs that ``rows`` of ``tracks`` were."""
    drop: dict[int, list[tuple[float, float]]] = {}
    for r in rows.tolist():
        drop.setdefault(int(tracks.frame[r]), []).append((tracks.u[r], tracks.v[r]))
    out = []
    for d in detections:
        if d.frame not in drop:
            out.append(d)
            continue
        gone = np.zeros(len(d.uv), bool)
        for u, v in drop[d.frame]:
            gone |= (d.uv[:, 0] == u) & (d.uv[:, 1] == v)
        keep = ~gone
        out.append(FrameDetections(d.frame, d.time, d.uv[keep], diameter=d.diameter[keep], peak=d.peak[keep]))
    return out


def _row_brightness(tracks: Tracks2D, detections: Sequence[FrameDetections]) -> np.ndarray:
    """``peak × diameter²`` of the blob each detected row is (NaN on other rows), (R,)."""
    # A detected row carries its blob's exact centroid: frame and position find it.
    blob = {}
    for d in detections:
        if d.peak is None or d.diameter is None:
            continue
        light = (np.asarray(d.peak, float) * np.asarray(d.diameter, float) ** 2).tolist()
        blob.update(zip(zip(itertools.repeat(d.frame), d.uv[:, 0].tolist(), d.uv[:, 1].tolist()), light))
    rows = np.flatnonzero(tracks.source == "detected")
    keys = zip(tracks.frame[rows].tolist(), tracks.u[rows].tolist(), tracks.v[rows].tolist())
    out = np.full(len(tracks), np.nan)
    out[rows] = [blob.get(k, np.nan) for k in keys]
    return out


def _tracking_clock(time: np.ndarray) -> np.ndarray:
    """Frame times for the tracker's steps: the timeline's, and for an untimed frame one interpolated by frame number.

    The tracker needs a step between frames; a frame whose time is not
    established (between two segments) gets one from its neighbours for
    that use only — its rows leave the tracker without a time.
    """
    known = np.isfinite(time)
    if known.all() or not known.any():
        return time
    frames = np.arange(len(time))
    return np.where(known, time, np.interp(frames, frames[known], time[known]))


def _static_background(
    frames_uv: list[np.ndarray], times: np.ndarray, manual: Sequence[ManualPoint], params: StaticParams | None
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The static spots (K, 2) px of these frames and, per frame, which detections lie on one.

    Spots where a person placed a target are not static (:func:`tracker.tracking.static_spots.static_spots`).
    """
    if params is None:
        return np.zeros((0, 2)), [np.zeros(len(uv), bool) for uv in frames_uv]
    placed = np.array([m.uv for m in manual if m.uv is not None and np.all(np.isfinite(m.uv))], float)
    spots = static_spots(frames_uv, times, params, keep_near=placed.reshape(-1, 2))
    return spots, at_static_spots(frames_uv, spots, params.radius_px)


def control_point_rows(
    scan: Scan,
    frames: np.ndarray,
    identification: Identification,
    structure: Structure,
    fixed: dict[str, tuple[float, float]] | None,
    tolerance_px: float = 2.0,
) -> list[tuple[int, float, str, float, float, str]]:
    """tracks2d rows of the control points in each calibration frame.

    Each identified point's blob in every still frame (nearest within
    ``tolerance_px`` of its averaged position) as ``detected``; points a
    person placed as ``manual``.

    Returns
    -------
    list of (frame, time, name, u, v, source)
    """
    rows = []
    fixed = fixed or {}
    for i in frames:
        uv = scan.frame_uv(int(i))
        t = float(scan.timeline.time[i])
        for m, name in enumerate(structure.names):
            if name in fixed and np.isfinite(fixed[name]).all():
                rows.append((int(i), t, name, float(fixed[name][0]), float(fixed[name][1]), "manual"))
                continue
            target = identification.uv[m]
            if not np.all(np.isfinite(target)) or len(uv) == 0:
                continue
            d = np.linalg.norm(uv - target, axis=1)
            j = int(np.argmin(d))
            if d[j] <= tolerance_px:
                rows.append((int(i), t, name, float(uv[j, 0]), float(uv[j, 1]), "detected"))
    return rows
