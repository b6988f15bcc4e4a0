"""Every camera's 2D part, one worker process per camera, reusing cached scans.

Scanning (decode + lights + blobs) is the only stage that touches pixels and
the slowest one. Each camera is one job that scans its video (and its
separate calibration video, if any) and then, in the same worker process,
identifies the control points and tracks the targets from that scan, so the
cameras' identification and tracking run in parallel with each other and
overlap the other cameras' decoding. Up to the number of cores run at once;
progress goes through a queue to one progress bar.

A scan is cached in the trial folder with a fingerprint of the video file and
the detection options, so a re-run whose videos did not change reads the
cache instead of decoding again; the cameras whose scans are all cached are
identified and tracked in this process (a spawned worker's imports would
cost more than the work).

A user's error in identification or tracking is not raised in the worker but
returned in the camera's :class:`CameraOutcome`, so that the caller raises
the errors in the order of the stages (every scan, then every
identification, then every tracking) and in camera order, whichever worker
finished first.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import logging
import multiprocessing
import os
import queue as queue_module
import threading
from pathlib import Path
from typing import Callable, Sequence

from tqdm import tqdm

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
from tracker.tracking import ManualPoint
from tracker.video import VideoReader

log = logging.getLogger(__name__)

__all__ = ["ScanJob", "CameraJob", "CameraOutcome", "video_fingerprint", "run_camera_jobs", "scan_and_track"]


@dataclasses.dataclass(frozen=True)
class ScanJob:
    """One video to scan: its camera name, path and cache file."""

    camera: str
    path: Path
    cache: Path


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
    """

    motion: ScanJob
    calibration: ScanJob | None
    fresh: tuple[bool, ...]
    structure: Structure
    manual: tuple[ManualPoint, ...] = ()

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


def video_fingerprint(path: Path, params: TrackParams) -> str:
    """A hash of a video file's identity and the scan options.

    Size, modification time and the first and last MiB of the file: cheap,
    and changes whenever the video is replaced or re-encoded.
    """
    if not path.is_file():
        raise VideoError(f"{path}: no such video file; check the path")
    digest = hashlib.sha256()
    stat = path.stat()
    digest.update(f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{params!r}".encode())
    with open(path, "rb") as handle:
        digest.update(handle.read(1 << 20))
        if stat.st_size > 1 << 20:
            handle.seek(-(1 << 20), os.SEEK_END)
            digest.update(handle.read(1 << 20))
    return digest.hexdigest()


_progress_queue = None


def _init_worker(progress_queue) -> None:
    global _progress_queue
    _progress_queue = progress_queue
    import cv2

    cv2.setNumThreads(1)  # one process per camera already fills the cores


def _report(n: int) -> None:
    if _progress_queue is not None:
        _progress_queue.put(n)


def _load_or_scan(job: ScanJob, fresh: bool, params: TrackParams) -> Scan:
    from tracker.formats.scan_npz import load_scan, save_scan

    if fresh:
        log.info("%s: reusing the scan of %s", job.camera, job.path)
        return load_scan(job.cache)
    scan = scan_video(job.path, job.camera, params, progress=_report)
    save_scan(job.cache, scan)
    return scan


def _run_camera(job: CameraJob, params: TrackParams) -> CameraOutcome:
    """Scan one camera's videos, then identify its control points and track its targets.

    Errors of the scan (VideoError, TimingError) are raised; a Cine3dError of
    identification or tracking is returned in the outcome with its phase.
    """
    scans = [_load_or_scan(j, ok, params) for j, ok in zip(job.scan_jobs, job.fresh)]
    motion, calibration = scans[0], (scans[1] if len(scans) > 1 else None)
    try:
        calibrated = identify_camera(motion, calibration, job.structure, job.manual, params)
    except Cine3dError as error:
        return CameraOutcome(motion, calibration, error=error, phase="identify")
    try:
        result = track_camera(motion, calibrated, job.structure, job.manual, params)
    except Cine3dError as error:
        return CameraOutcome(motion, calibration, calibrated, error=error, phase="track")
    return CameraOutcome(motion, calibration, calibrated, result)


def _frame_total(jobs: Sequence[ScanJob]) -> int | None:
    total = 0
    for job in jobs:
        with VideoReader(job.path) as reader:
            count = reader.info.frame_count_hint
        if not count:
            return None
        total += int(count)
    return total


def run_camera_jobs(
    jobs: Sequence[CameraJob],
    params: TrackParams,
    *,
    show_progress: bool = True,
    workers: int | None = None,
    when_idle: Callable[[], None] | None = None,
) -> list[CameraOutcome]:
    """Run every camera's job, in parallel worker processes where it decodes.

    Parameters
    ----------
    jobs : sequence of CameraJob
    params : TrackParams
    show_progress : bool
        A tqdm bar on stderr over all frames being decoded.
    workers : int, optional
        Worker processes; default min(jobs that decode, CPU count). 1 runs
        everything in this process. Jobs whose scans are all cached always
        run in this process, while the workers decode.
    when_idle : callable, optional
        With workers: called once, in a thread of this process, when the
        first worker has finished and a core is free while the others still
        run (e.g. to import what the later stages need); waited for before
        returning.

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
    todo = [i for i, job in enumerate(jobs) if not job.cached]
    decoding = [s for i in todo for s, ok in zip(jobs[i].scan_jobs, jobs[i].fresh) if not ok]
    bar = tqdm(total=_frame_total(decoding) if todo else 0, unit="frame", desc="decoding",
               disable=not show_progress or not todo, leave=False)
    n_workers = workers or min(len(todo), os.cpu_count() or 1)
    try:
        if n_workers <= 1 or not todo:
            _run_here(jobs, cached + todo, params, bar, outcomes)
        else:
            _run_pool(jobs, todo, cached, params, bar, n_workers, outcomes, when_idle)
    finally:
        bar.close()
    return [outcomes[i] for i in range(len(jobs))]


def _run_here(jobs, order, params, bar, outcomes) -> None:
    """Run ``jobs[order]`` one after the other in this process."""
    global _progress_queue
    local: "queue_module.SimpleQueue[int]" = queue_module.SimpleQueue()
    _progress_queue = local
    try:
        for i in order:
            outcomes[i] = _run_camera(jobs[i], params)
            while not local.empty():
                bar.update(local.get())
    finally:
        _progress_queue = None


def _run_pool(jobs, todo, cached, params, bar, n_workers, outcomes, when_idle=None) -> None:
    """Run ``jobs[todo]`` in worker processes and ``jobs[cached]`` here meanwhile."""
    # spawn, not fork: a forked worker inherits whatever locks this process's
    # threads (OpenCV's, BLAS's, a caller's) held at that moment and can hang
    # on them; re-importing costs each worker about 2 s of CPU once.
    context = multiprocessing.get_context("spawn")
    progress_queue = context.Queue()
    stop = threading.Event()

    def pump():
        while not stop.is_set():
            try:
                bar.update(progress_queue.get(timeout=0.1))
            except queue_module.Empty:
                continue

    pumper = threading.Thread(target=pump, daemon=True)
    idle = threading.Thread(target=when_idle, daemon=True) if when_idle is not None else None
    failures: dict[int, BaseException] = {}
    try:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=n_workers, mp_context=context, initializer=_init_worker, initargs=(progress_queue,)
        ) as pool:
            futures = {pool.submit(_run_camera, jobs[i], params): i for i in todo}
            pumper.start()
            for i in cached:
                outcomes[i] = _run_camera(jobs[i], params)
            for done, future in enumerate(concurrent.futures.as_completed(futures), start=1):
                if idle is not None and idle.ident is None and done < len(futures):
                    idle.start()  # a core is free while the other workers finish
                try:
                    outcomes[futures[future]] = future.result()
                except Exception as error:  # raised below in job order, once every worker is done
                    failures[futures[future]] = error
    finally:
        stop.set()
        if pumper.is_alive():
            pumper.join()
        if idle is not None and idle.ident is not None:
            idle.join()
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
    workers: int | None = None,
    when_idle: Callable[[], None] | None = None,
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
        Holds the scan caches and the manifest of their fingerprints; the
        fingerprints are recorded once every scan succeeded.
    show_progress : bool
    workers, when_idle
        See :func:`run_camera_jobs`.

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
    scan_jobs, fresh, fingerprints = [], [], []
    everything = list(videos) + list(calibration_videos or [])
    for i, video in enumerate(everything):
        camera = names[i % len(names)]
        kind = "scan" if i < len(videos) else "calscan"
        stage = f"{kind}.{camera}"
        fingerprint = video_fingerprint(Path(video), params)
        job = ScanJob(camera=camera, path=Path(video), cache=trial.stage_path(f"{camera}.{kind}.npz"))
        scan_jobs.append(job)
        fresh.append(trial.is_fresh(stage, fingerprint) and job.cache.exists())
        fingerprints.append((stage, fingerprint))
    n = len(videos)
    jobs = [
        CameraJob(
            motion=scan_jobs[i],
            calibration=scan_jobs[n + i] if calibration_videos is not None else None,
            fresh=(fresh[i], fresh[n + i]) if calibration_videos is not None else (fresh[i],),
            structure=structure,
            manual=tuple(manual[i]),
        )
        for i in range(n)
    ]
    outcomes = run_camera_jobs(jobs, params, show_progress=show_progress, workers=workers, when_idle=when_idle)
    for stage, fingerprint in fingerprints:
        trial.record(stage, fingerprint)
    return outcomes
