"""Every camera's 2D part, the cameras in parallel, reusing cached scans.

Scanning (decode + lights + blobs) is the only stage that touches pixels and
the slowest one. Each camera is one job that scans its video (and its
separate calibration video, if any) and then, in the same process,
identifies the control points and tracks the targets from that scan, so the
cameras' identification and tracking run in parallel with each other and
overlap the other cameras' decoding. Up to the number of cores run at once:
this process is one lane and worker processes (:mod:`tracker.stages.workers`)
are the others, the longest videos first; progress goes through a queue to
one progress bar.

A scan is cached in the trial folder under a key made of the video's content
fingerprint and the detection options (:meth:`tracker.trial.TrialFolder.scan_cache`), so
a re-run whose videos did not change reads the cache instead of decoding
again, and a cache that does not match or does not load is scanned again; the cameras whose scans are all cached are
identified and tracked on the lanes too once the workers have started, and
in this process while they are still starting (their start would cost more
than the work).

A user's error in identification or tracking is not raised in the worker but
returned in the camera's :class:`CameraOutcome`, so that the caller raises
the errors in the order of the stages (every scan, then every
identification, then every tracking) and in camera order, whichever worker
finished first.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import queue as queue_module
import threading
from pathlib import Path
from typing import Callable, Sequence

import cv2
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from solver.errors import Cine3dError
from solver.structure import Structure
from tracker.stages.track import (
    CameraIdentification,
    CameraResult,
    Scan,
    TrackParams,
    identify_camera,
    scan_video,
    track_camera,
)
from tracker.errors import VideoError
from tracker.formats.scan_npz import CacheMiss, ScanCache
from tracker.stages.workers import WorkerPool, progress_to, report_progress
from tracker.tracking import ManualPoint
from tracker.video import VideoReader

log = logging.getLogger(__name__)

__all__ = [
    "ScanJob",
    "CameraJob",
    "CameraOutcome",
    "run_camera_jobs",
    "scan_and_track",
]


@dataclasses.dataclass(frozen=True)
class ScanJob:
    """One video to scan: its camera name, path and scan cache."""

    camera: str
    path: Path
    cache: ScanCache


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
    manual : tuple of ManualPoint
        The corrections file's rows for this camera.
    lens : BoardLens or None
        The camera's lens file (``process --lens``).
    """

    motion: ScanJob
    calibration: ScanJob | None
    fresh: tuple[bool, ...]
    structure: Structure
    manual: tuple[ManualPoint, ...] = ()
    lens: object | None = None

    @property
    def scan_jobs(self) -> tuple[ScanJob, ...]:
        return (self.motion,) if self.calibration is None else (self.motion, self.calibration)

    @property
    def cached(self) -> bool:
        """True when every video of the camera is loaded from its cache."""
        return all(self.fresh)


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
    if fresh:
        try:
            scan = job.cache.load()
        except CacheMiss as miss:
            log.info("%s: scanning %s again: %s", job.camera, job.path, miss)
        else:
            log.info("%s: reusing the scan of %s", job.camera, job.path)
            return scan
    scan = scan_video(job.path, job.camera, params, progress=report_progress)
    job.cache.save(scan)
    return scan


def _run_camera(job: CameraJob, params: TrackParams) -> CameraOutcome:
    """Scan one camera's videos, then identify its control points and track its targets.

    Errors of the scan (VideoError, TimingError) are raised; a Cine3dError of
    identification or tracking is returned in the outcome with its phase.
    """
    scans = [_load_or_scan(j, ok, params) for j, ok in zip(job.scan_jobs, job.fresh)]
    motion, calibration = scans[0], (scans[1] if len(scans) > 1 else None)
    try:
        calibrated = identify_camera(motion, calibration, job.structure, job.manual, params, job.lens)
    except Cine3dError as error:
        return CameraOutcome(motion, calibration, error=error, phase="identify")
    try:
        result = track_camera(motion, calibrated, job.structure, job.manual, params)
    except Cine3dError as error:
        return CameraOutcome(motion, calibration, calibrated, error=error, phase="track")
    return CameraOutcome(motion, calibration, calibrated, result)


def _frame_count(job: CameraJob) -> int:
    """Frames the container announces for the videos the job decodes (0 where it does not say)."""
    total = 0
    for scan_job, fresh in zip(job.scan_jobs, job.fresh):
        if not fresh:
            with VideoReader(scan_job.path) as reader:
                total += int(reader.info.frame_count_hint)
    return total


def run_camera_jobs(
    jobs: Sequence[CameraJob],
    params: TrackParams,
    *,
    show_progress: bool = True,
    pool: WorkerPool | None = None,
    then: Callable[[], object] | None = None,
) -> list[CameraOutcome]:
    """Run every camera's job, in parallel where it decodes.

    Parameters
    ----------
    jobs : sequence of CameraJob
    params : TrackParams
    show_progress : bool
        A tqdm bar on stderr over all frames being decoded.
    pool : WorkerPool, optional
        With it, this process and the pool's workers each take a job at a
        time, the longest videos first, then the cameras whose scans are all
        cached (those run here first instead while the workers are still
        starting). Without it, or with one job to share, everything runs
        here.
    then : callable, optional
        With ``pool``: what a lane does once no camera is left for it, e.g.
        an import a later stage needs there. The workers are handed it
        always; this process calls it only while workers are still scanning
        (when it would otherwise wait).

    Returns
    -------
    list of CameraOutcome
        In job order.

    Raises
    ------
    VideoError, TimingError
        From the first camera (in job order) whose video fails, naming it.
    """
    outcomes: dict[int, CameraOutcome] = {}
    cached = [i for i, job in enumerate(jobs) if job.cached]
    frames = {i: _frame_count(job) for i, job in enumerate(jobs) if not job.cached}
    # The longest first, so that the lanes finish close together.
    todo = sorted(frames, key=lambda i: -frames[i])
    total = sum(frames.values()) if all(frames.values()) else None
    bar = tqdm(total=total if todo else 0, unit="frame", desc="decoding",
               disable=not show_progress or not todo, leave=False)
    # Started workers share the cached cameras too (identification and
    # tracking); a worker still starting up would only delay them.
    shared, here_first = (todo + cached, []) if pool is not None and pool.ready() else (todo, cached)
    try:
        with logging_redirect_tqdm():  # log lines above the bar, not through it
            if pool is None or len(shared) <= 1:
                if pool is not None and then is not None:
                    pool.submit(then)  # the workers have nothing else to do
                _run_here(jobs, cached + todo, params, bar, outcomes)
            else:
                _run_lanes(jobs, shared, here_first, params, bar, pool, outcomes, then)
    finally:
        bar.close()
    return [outcomes[i] for i in range(len(jobs))]


def _run_here(jobs, order, params, bar, outcomes) -> None:
    """Run ``jobs[order]`` one after the other in this process."""
    local: "queue_module.SimpleQueue[int]" = queue_module.SimpleQueue()
    with progress_to(local):
        for i in order:
            outcomes[i] = _run_camera(jobs[i], params)
            while not local.empty():
                bar.update(local.get())


def _run_lanes(jobs, todo, here_first, params, bar, pool: WorkerPool, outcomes, then=None) -> None:
    """Run ``jobs[here_first]`` here, and ``jobs[todo]`` on lanes: this process, and each of the pool's workers.

    Each lane takes the next job in ``todo`` when it is free. This process is
    a lane of its own because it has imported everything already. The first
    (longest) job goes to this process unless the workers are already
    started (a pool opened early, see :func:`tracker.stages.workers.worker_pool`):
    a worker needs about a second to start. The other lanes are threads that
    each hand their jobs to the pool and wait.
    """
    waiting = list(reversed(todo))  # pop() takes the next
    lock = threading.Lock()
    failures: dict[int, BaseException] = {}

    def next_job() -> int | None:
        with lock:
            return waiting.pop() if waiting else None

    def record(i: int, run: Callable[[], CameraOutcome]) -> None:
        try:
            outcomes[i] = run()
        except Exception as error:  # raised below in job order, once every lane is done
            failures[i] = error

    def remote_lane(i: int | None) -> None:
        while i is not None:
            record(i, lambda i=i: pool.submit(_run_camera, jobs[i], params).result())
            i = next_job()
        if then is not None and not stop.is_set():
            with contextlib.suppress(RuntimeError):  # the pool is shutting down: the run is ending
                pool.submit(then)

    stop = threading.Event()

    def pump() -> None:
        while not stop.is_set():
            try:
                bar.update(pool.progress.get(timeout=0.1))
            except queue_module.Empty:
                continue

    pumper = threading.Thread(target=pump, daemon=True)
    threads_before = cv2.getNumThreads()
    cv2.setNumThreads(1)  # like the workers: one job per core already fills the cores
    try:
        # The longest jobs go to whoever can start them soonest: workers that
        # have finished their imports, else this process first.
        ready = pool.ready()
        here = None if ready else next_job()
        lanes = [threading.Thread(target=remote_lane, args=(next_job(),), daemon=True) for _ in range(pool.size)]
        for lane in lanes:
            lane.start()
        pumper.start()
        with progress_to(pool.progress):
            for i in here_first + ([] if here is None else [here]):
                record(i, lambda i=i: _run_camera(jobs[i], params))
            while (i := next_job()) is not None:
                record(i, lambda i=i: _run_camera(jobs[i], params))
        if then is not None and any(lane.is_alive() for lane in lanes):
            then()  # this core is free while the workers finish
        for lane in lanes:
            lane.join()
    finally:
        cv2.setNumThreads(threads_before)
        stop.set()
        if pumper.is_alive():
            pumper.join()
    if failures:
        raise failures[min(failures)]


def scan_and_track(
    videos: Sequence[Path],
    calibration_videos: Sequence[Path] | None,
    names: Sequence[str],
    manual: Sequence[Sequence[ManualPoint]],
    structure: Structure,
    params: TrackParams,
    trial,
    *,
    show_progress: bool = True,
    pool: WorkerPool | None = None,
    then: Callable[[], object] | None = None,
    lenses: Sequence = (),
) -> list[CameraOutcome]:
    """Every camera's scan (or ``trial``'s cache of it), identification and tracking.

    Parameters
    ----------
    videos : sequence of Path
        One motion video per camera.
    calibration_videos : sequence of Path or None
        A separate calibration video per camera, in the same order.
    names : sequence of str
        The cameras' names.
    manual : sequence of sequence of ManualPoint
        Per camera, the corrections file's rows for it.
    structure : Structure
    params : TrackParams
    trial : TrialFolder or MemoryTrial
        Holds the scan caches (:meth:`~tracker.trial.TrialFolder.scan_cache`,
        which notes each video's content fingerprint for the run manifest).
    show_progress : bool
    pool : WorkerPool, optional
    then : callable, optional
        See :func:`run_camera_jobs`.
    lenses : sequence of BoardLens or None, optional
        Per camera, its lens file's lens (``process --lens``); empty: none.

    Returns
    -------
    list of CameraOutcome
        One per camera, in ``videos`` order; identification and tracking
        errors are in the outcomes, for the caller to raise.

    Raises
    ------
    VideoError, TimingError
        A video cannot be read, or its timing lights cannot.
    """
    scan_jobs, fresh = [], []
    everything = list(videos) + list(calibration_videos or [])
    for i, video in enumerate(everything):
        camera = names[i % len(names)]
        if not Path(video).is_file():
            raise VideoError(f"{video}: no such video file; check the path")
        cache = trial.scan_cache(camera, video, repr(params), calibration=i >= len(videos))
        scan_jobs.append(ScanJob(camera=camera, path=Path(video), cache=cache))
        fresh.append(cache.matches())
        if not fresh[-1] and cache.path.exists():
            log.info("%s: the cached scan of %s does not match it; scanning again", camera, video)
    n = len(videos)
    jobs = [
        CameraJob(
            motion=scan_jobs[i],
            calibration=scan_jobs[n + i] if calibration_videos is not None else None,
            fresh=(fresh[i], fresh[n + i]) if calibration_videos is not None else (fresh[i],),
            structure=structure,
            manual=tuple(manual[i]),
            lens=lenses[i] if lenses else None,
        )
        for i in range(n)
    ]
    return run_camera_jobs(jobs, params, show_progress=show_progress, pool=pool, then=then)
