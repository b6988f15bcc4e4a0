"""Every camera's 2D part as one job each, the cameras in parallel, reusing cached scans.

Scanning (decode + lights + blobs, :mod:`tracker.scan`) is the only stage
that touches pixels and the slowest one. Each camera is one job
(:func:`run_camera`) that scans its video (and its separate calibration
video, if any) and then, in the same process, identifies the control points
and tracks the targets from that scan (:mod:`tracker.camera`), so the
cameras' identification and tracking run in parallel with each other and
overlap the other cameras' decoding. :func:`tracker.parallel.map_jobs` runs
the jobs on this process and the pool's workers, the longest videos first.

A scan is cached in the trial folder under a key made of the video's content
fingerprint, the detection options and a rolling shutter's readout asked for
(:func:`scan_options`, :meth:`tracker.trial.TrialFolder.scan_cache`), so a re-run whose videos did not change reads the cache instead of decoding
again, and a cache that does not match or does not load is scanned again. A
camera's identification and tracks are cached beside its scans
(:meth:`tracker.trial.TrialFolder.tracks_cache`), keyed by everything they
are made from: a re-run after editing one camera's corrections identifies
and tracks that camera only, and a camera whose scans and tracks are all
cached is a light job that only loads them. When every camera is such a
job the run needs no worker (:func:`cameras_need_work`).

A user's error in identification or tracking is not raised in the job but
returned in the camera's :class:`CameraOutcome`, so that the caller raises
the errors in the order of the stages (every scan, then every
identification, then every tracking) and in camera order, whichever worker
finished first.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Callable, Sequence

from solver.errors import Cine3dError
from solver.structure import Structure
from tracker.artefacts import Scan
from tracker.camera import CameraIdentification, CameraResult, TrackParams, identify_camera, track_camera
from tracker.corrections import Corrections
from tracker.errors import VideoError
from tracker.formats.scan_npz import CacheMiss, ScanCache
from tracker.formats.stage_npz import CameraTracks, StageCache
from tracker.parallel import WorkerPool, map_jobs, report_progress
from tracker.pipeline.inputs import frame_size
from tracker.pipeline.options import ProcessOptions
from tracker.stages.shutter import scan_readouts
from tracker.tracking import ManualPoint
from tracker.video import VideoReader

log = logging.getLogger(__name__)

__all__ = [
    "ScanJob",
    "CameraJob",
    "CameraOutcome",
    "run_camera",
    "camera_jobs",
    "cameras_need_work",
    "run_cameras",
    "scan_options",
]


@dataclasses.dataclass(frozen=True)
class ScanJob:
    """One video to scan: its camera name, path and scan cache."""

    camera: str
    path: Path
    cache: ScanCache
    readout_s: float | None = 0.0  # the lights' shutter: 0 global, None estimated, else given (tracker.scan)


@dataclasses.dataclass(frozen=True)
class CameraJob:
    """One camera's whole 2D part: what to scan and how to identify and track.

    Attributes
    ----------
    motion : ScanJob
        The motion video.
    calibration : ScanJob or None
        A separate calibration video.
    fresh : tuple of bool
        Per video (motion, then calibration), True when its cache is up to
        date and is loaded instead of decoding.
    structure : Structure
    params : TrackParams
        Detection and tracking options.
    manual : tuple of ManualPoint
        The corrections file's rows for this camera.
    lens : BoardLens or None
        The camera's lens file (``process --lens``).
    tracks : StageCache or None
        The cache of the camera's identification and tracks (None: none kept).
    tracked : bool
        True when ``tracks`` is up to date and is loaded instead of
        identifying and tracking.
    """

    motion: ScanJob
    calibration: ScanJob | None
    fresh: tuple[bool, ...]
    structure: Structure
    params: TrackParams
    manual: tuple[ManualPoint, ...] = ()
    lens: object | None = None
    tracks: StageCache | None = None
    tracked: bool = False

    @property
    def scan_jobs(self) -> tuple[ScanJob, ...]:
        return (self.motion,) if self.calibration is None else (self.motion, self.calibration)

    @property
    def cached(self) -> bool:
        """True when every video of the camera is loaded from its cache."""
        return all(self.fresh)

    @property
    def done(self) -> bool:
        """True when the job only loads: every scan and the tracks are cached."""
        return self.cached and self.tracked


@dataclasses.dataclass(frozen=True)
class CameraOutcome:
    """What one camera's job produced.

    Attributes
    ----------
    motion : Scan
    calibration : Scan or None
    calibrated : CameraIdentification or None
        None when identification failed.
    result : CameraResult or None
        None when identification or tracking failed.
    error : Cine3dError or None
        The user's error that stopped the job, unchanged.
    phase : str
        ``"identify"`` or ``"track"``: where ``error`` was raised ("" without one).
    """

    motion: Scan
    calibration: Scan | None
    calibrated: CameraIdentification | None = None
    result: CameraResult | None = None
    error: Cine3dError | None = None
    phase: str = ""


def _load_or_scan(job: ScanJob, fresh: bool, params: TrackParams) -> Scan:
    """``job``'s scan: its cache when ``fresh`` and it loads, else the video scanned (and the cache written)."""
    if fresh:
        try:
            scan = job.cache.load()
        except CacheMiss as miss:
            log.info("%s: scanning %s again: %s", job.camera, job.path, miss)
        else:
            log.info("%s: reusing the scan of %s", job.camera, job.path)
            return scan
    from tracker.scan import scan_video  # only a job that decodes needs the pixel work

    # A global shutter's scan is asked for as it always was; a rolling one names its readout.
    rolling = {} if job.readout_s == 0.0 else {"readout_s": job.readout_s}
    scan = scan_video(job.path, job.camera, params.blobs, progress=report_progress, **rolling)
    job.cache.save(scan)
    return scan


def _cached_outcome(job: CameraJob, motion: Scan, calibration: Scan | None) -> CameraOutcome | None:
    """The camera's outcome from its tracks cache, None when the cache is not up to date or does not load."""
    if not job.tracked:
        return None
    try:
        cached = job.tracks.load(job.lens)
        if not isinstance(cached, CameraTracks):
            raise CacheMiss("the cache holds no camera's tracks")
    except CacheMiss as miss:
        log.info("%s: identifying and tracking again: %s", job.motion.camera, miss)
        return None
    log.info("%s: reusing the identification and tracks", job.motion.camera)
    cal_scan = motion if calibration is None else calibration
    calibrated = CameraIdentification(cal_scan, cached.calibration_frames, cached.identification, cached.fixed)
    result = CameraResult(job.motion.camera, cal_scan, motion, cached.calibration_frames, cached.motion_frames,
                          cached.identification, cached.tracks, cached.fixed)
    return CameraOutcome(motion, calibration, calibrated, result)


def _save_tracks(job: CameraJob, result: CameraResult) -> None:
    """Cache ``result``'s identification and tracks under the job's key."""
    if job.tracks is not None:
        job.tracks.save(CameraTracks(result.calibration_frames, result.identification, result.fixed,
                                     result.motion_frames, result.tracks), job.lens)


def run_camera(job: CameraJob) -> CameraOutcome:
    """Scan one camera's videos, then identify its control points and track its targets (one job).

    Errors of the scan (VideoError, TimingError) are raised; a Cine3dError of
    identification or tracking is returned in the outcome with its phase.
    """
    params = job.params
    scans = [_load_or_scan(j, ok, params) for j, ok in zip(job.scan_jobs, job.fresh)]
    motion, calibration = scans[0], (scans[1] if len(scans) > 1 else None)
    cached = _cached_outcome(job, motion, calibration)
    if cached is not None:
        return cached
    try:
        calibrated = identify_camera(motion, calibration, job.structure, job.manual, params, job.lens)
    except Cine3dError as error:
        return CameraOutcome(motion, calibration, error=error, phase="identify")
    try:
        result = track_camera(motion, calibrated, job.structure, job.manual, params)
    except Cine3dError as error:
        return CameraOutcome(motion, calibration, calibrated, error=error, phase="track")
    _save_tracks(job, result)
    return CameraOutcome(motion, calibration, calibrated, result)


def _frame_count(job: CameraJob) -> int | None:
    """Frames the container announces for the videos the job decodes (0 where it does not say); None: all cached."""
    if job.cached:
        return None
    total = 0
    for scan_job, fresh in zip(job.scan_jobs, job.fresh):
        if not fresh:
            with VideoReader(scan_job.path) as reader:
                total += int(reader.info.frame_count_hint)
    return total


def _manual_for(corrections: Corrections | None, camera: str, index: int) -> list[ManualPoint]:
    """The corrections file's rows for one camera (``index`` 1-based), none without a file."""
    if corrections is None:
        return []
    return corrections.for_camera(camera, index)


def scan_options(params: TrackParams, readout_s: float | None = 0.0) -> str:
    """The identity of a scan's options, its cache key's part: the detection options and a rolling shutter's readout.

    A global shutter's (``readout_s`` 0) is the detection options' alone, as
    before rolling shutters were read.
    """
    return repr(params) if readout_s == 0.0 else f"{params!r} readout_s={readout_s!r}"


def _scan_job(trial, video: Path, camera: str, kind: str, params: TrackParams,
              readout_s: float | None = 0.0) -> tuple[ScanJob, bool]:
    """One video's scan job (its cache from ``trial``, which notes the video's fingerprint) and whether the cache is fresh."""
    if not Path(video).is_file():
        raise VideoError(f"{video}: no such video file; check the path")
    cache = trial.scan_cache(camera, video, scan_options(params, readout_s), calibration=kind == "calscan")
    job = ScanJob(camera=camera, path=Path(video), cache=cache, readout_s=readout_s)
    fresh = cache.matches()
    if not fresh and cache.path.exists():
        log.info("%s: the cached scan of %s does not match it; scanning again", camera, video)
    return job, fresh


def camera_jobs(options: ProcessOptions, names: Sequence[str], trial) -> list[CameraJob]:
    """One job per camera: its videos' scan jobs and its tracks cache (``trial`` holds the caches), its corrections rows.

    Raises
    ------
    VideoError
        A video file is missing.
    """
    params = options.track
    readouts = scan_readouts(options.rolling_shutter, len(names))
    motion = [_scan_job(trial, video, name, "scan", params, r)
              for video, name, r in zip(options.videos, names, readouts)]
    separate = options.calibration_videos is not None
    calibration = [_scan_job(trial, video, name, "calscan", params, r)
                   for video, name, r in zip(options.calibration_videos, names, readouts)] if separate else []
    jobs = []
    for i, name in enumerate(names):
        scans = (motion[i], calibration[i]) if separate else (motion[i],)
        manual = tuple(_manual_for(options.corrections, name, i + 1))
        lens = options.lenses[i].lens if options.lenses and options.lenses[i] is not None else None
        tracks = trial.tracks_cache(name, [job.cache for job, _ in scans], manual=manual,
                                    structure=options.structure, params=params, lens=lens)
        jobs.append(CameraJob(motion=motion[i][0], calibration=calibration[i][0] if separate else None,
                              fresh=tuple(fresh for _, fresh in scans), structure=options.structure,
                              params=params, manual=manual, lens=lens, tracks=tracks, tracked=tracks.matches()))
    return jobs


def cameras_need_work(options: ProcessOptions, names: Sequence[str], trial) -> bool:
    """Whether any camera has more to do than load its cached scans and tracks (what a worker is for).

    Cheap when the answer is yes on a first run: a camera without a tracks
    cache file is found before any video is read for its fingerprint.
    """
    if not all(trial.has_tracks_cache(name) for name in names):
        return True
    return not all(job.done for job in camera_jobs(options, names, trial))


def run_cameras(
    options: ProcessOptions,
    names: Sequence[str],
    trial,
    *,
    pool: WorkerPool | None = None,
    then: Callable[[], object] | None = None,
) -> list[CameraOutcome]:
    """Every camera's scan (or ``trial``'s cache of it), identification and tracking, the cameras in parallel.

    Parameters
    ----------
    options : ProcessOptions
    names : sequence of str
        The cameras' names (:func:`tracker.pipeline.inputs.camera_names`).
    trial : TrialFolder or MemoryTrial
        Holds the scan caches; each video's content fingerprint is noted
        in it for the run manifest.
    pool : WorkerPool, optional
        Worker processes that take cameras alongside this process; without
        it every camera runs here.
    then : callable, optional
        What a lane does once no camera is left for it (:func:`tracker.parallel.map_jobs`).

    Returns
    -------
    list of CameraOutcome
        One per camera, in ``options.videos`` order; identification and
        tracking errors are in the outcomes, for the caller to raise.

    Raises
    ------
    VideoError, TimingError
        A video or its timing lights cannot be read.
    CorrectionsError
        A correction for a pixel outside the image (before any scan) or a
        frame the video does not have (after the scans).
    """
    corrections = options.corrections
    if corrections is not None:
        corrections.check_pixels(names, [frame_size(v) for v in options.videos])
    jobs = camera_jobs(options, names, trial)
    outcomes = map_jobs(run_camera, jobs, [_frame_count(job) for job in jobs], pool=pool,
                        show_progress=options.show_progress, desc="decoding", unit="frame", then=then)
    if corrections is not None:
        corrections.check_frames(names, [max(o.motion.n_frames, o.calibration.n_frames if o.calibration else 0)
                                         for o in outcomes])
    return outcomes
