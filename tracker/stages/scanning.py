"""Decode every camera's videos once, in parallel, reusing cached scans.

Scanning (decode + lights + blobs) is the only stage that touches pixels and
the only slow one; it runs one worker process per camera video (up to the
number of cores) and reports progress through a queue to one progress bar.
A scan is cached in the trial folder with a fingerprint of the video file and
the detection options, so a re-run whose videos did not change reads the
cache instead of decoding again.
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
from typing import Sequence

from tqdm import tqdm

from tracker.stages.track import Scan, TrackParams, scan_video
from tracker.errors import VideoError
from tracker.video import VideoReader

log = logging.getLogger(__name__)

__all__ = ["ScanJob", "video_fingerprint", "scan_all", "scan_cameras"]


@dataclasses.dataclass(frozen=True)
class ScanJob:
    """One video to scan: its camera name, path and cache file."""

    camera: str
    path: Path
    cache: Path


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


def _scan_and_save(job: ScanJob, params: TrackParams) -> Scan:
    from tracker.formats.scan_npz import save_scan

    scan = scan_video(job.path, job.camera, params, progress=_report)
    save_scan(job.cache, scan)
    return scan


def _frame_total(jobs: Sequence[ScanJob]) -> int | None:
    total = 0
    for job in jobs:
        with VideoReader(job.path) as reader:
            count = reader.info.frame_count_hint
        if not count:
            return None
        total += int(count)
    return total


def scan_all(
    jobs: Sequence[ScanJob],
    params: TrackParams,
    fresh: Sequence[bool],
    *,
    show_progress: bool = True,
    workers: int | None = None,
) -> list[Scan]:
    """Scan every job's video (or load its fresh cache), in job order.

    Parameters
    ----------
    jobs : sequence of ScanJob
    params : TrackParams
    fresh : sequence of bool
        Per job, True when its cache is up to date and can be loaded.
    show_progress : bool
        A tqdm bar on stderr over all frames being decoded.
    workers : int, optional
        Worker processes; default min(jobs to decode, CPU count). 1 runs in
        this process.

    Raises
    ------
    VideoError, TimingError
        From the first video that fails, naming it.
    """
    from tracker.formats.scan_npz import load_scan

    results: dict[int, Scan] = {}
    todo = []
    for i, (job, ok) in enumerate(zip(jobs, fresh)):
        if ok:
            results[i] = load_scan(job.cache)
            log.info("%s: reusing the scan of %s", job.camera, job.path)
        else:
            todo.append(i)
    if not todo:
        return [results[i] for i in range(len(jobs))]
    total = _frame_total([jobs[i] for i in todo])
    bar = tqdm(total=total, unit="frame", desc="decoding", disable=not show_progress, leave=False)
    n_workers = workers or min(len(todo), os.cpu_count() or 1)
    if n_workers <= 1:
        global _progress_queue
        local: "queue_module.SimpleQueue[int]" = queue_module.SimpleQueue()
        _progress_queue = local
        try:
            for i in todo:
                results[i] = _scan_and_save(jobs[i], params)
                while not local.empty():
                    bar.update(local.get())
        finally:
            _progress_queue = None
            bar.close()
        return [results[i] for i in range(len(jobs))]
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
    try:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=n_workers, mp_context=context, initializer=_init_worker, initargs=(progress_queue,)
        ) as pool:
            futures = {pool.submit(_scan_and_save, jobs[i], params): i for i in todo}
            pumper.start()
            for future in concurrent.futures.as_completed(futures):
                results[futures[future]] = future.result()
    finally:
        stop.set()
        if pumper.is_alive():
            pumper.join()
        bar.close()
    return [results[i] for i in range(len(jobs))]


def scan_cameras(
    videos: Sequence[Path],
    calibration_videos: Sequence[Path] | None,
    names: Sequence[str],
    params: TrackParams,
    trial,
    *,
    show_progress: bool = True,
    workers: int | None = None,
) -> tuple[list[Scan], list[Scan] | None]:
    """Scan (or load from ``trial``'s cache) every camera's motion and calibration video.

    Returns
    -------
    motion : list of Scan
        One per camera, in ``videos`` order.
    calibration : list of Scan or None
        One per camera when ``calibration_videos`` is given.
    """
    jobs, fresh, fingerprints = [], [], []
    videos = list(videos)
    everything = videos + list(calibration_videos or [])
    for i, video in enumerate(everything):
        camera = names[i % len(names)]
        kind = "scan" if i < len(videos) else "calscan"
        stage = f"{kind}.{camera}"
        fingerprint = video_fingerprint(Path(video), params)
        job = ScanJob(camera=camera, path=Path(video), cache=trial.stage_path(f"{camera}.{kind}.npz"))
        jobs.append(job)
        fresh.append(trial.is_fresh(stage, fingerprint) and job.cache.exists())
        fingerprints.append((stage, fingerprint))
    scans = scan_all(jobs, params, fresh, show_progress=show_progress, workers=workers)
    for stage, fingerprint in fingerprints:
        trial.record(stage, fingerprint)
    return scans[: len(videos)], scans[len(videos) :] or None
