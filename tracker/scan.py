"""Scanning a video: the one pass over its pixels.

:func:`scan_video` decodes a video once, streaming, and per frame reads the
timing lights and detects the bright blobs (the panel masked out). The result,
a :class:`~tracker.artefacts.Scan`, is small (a few numbers per blob) and is
all that the later stages read, so a re-run with new corrections never
decodes again (the trial folder caches it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import queue
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from tracker.artefacts import Scan, Timeline
from tracker.blobs import BlobParams, detect_blobs_batch
from tracker.errors import ConfigError, TimingError
from tracker.lights import LightReader, find_panel, panel_mask
from tracker.lights.timeline import TimelineOptions, build_timeline
from tracker.video import VideoReader

log = logging.getLogger(__name__)

__all__ = ["scan_video"]

#: Frames whose blobs are measured together (:func:`tracker.blobs.detect_blobs_batch`):
#: the per-call cost is shared, the memory held is a few frames.
_BLOB_BATCH = 16


def scan_video(
    path: str | Path,
    camera: str,
    blobs: BlobParams = BlobParams(),
    progress: Callable[[int], None] | None = None,
    readout_s: float | None = 0.0,
) -> Scan:
    """Decode a video once and read its lights and blobs, frame by frame.

    Memory holds only the current frame and the per-frame results, so it
    does not grow with video length beyond a few numbers per blob.

    Parameters
    ----------
    path : str or Path
        The video.
    camera : str
        Its name, for messages.
    blobs : BlobParams
        Detection options.
    progress : callable, optional
        Called with the number of frames done since the last call.
    readout_s : float or None, optional
        The camera's rolling-shutter readout, s: 0 (the default) for a
        global shutter, None to estimate it from the panel
        (:class:`~tracker.lights.timeline.TimelineOptions`). The scan's
        timeline then holds it (``readout_s``, ``image_height``,
        ``readout_source``) and its times are the middle image row's.

    Raises
    ------
    VideoError
        The video cannot be opened or decoded (file and frame named).
    TimingError
        The timing-light panel cannot be found or read.
    """
    panel = mask = lights = None
    offsets, uv, diameter, peak = [0], [], [], []
    shape = (0, 0)
    batch: list[np.ndarray] = []

    def detect() -> None:
        for found in detect_blobs_batch(batch, blobs, mask):
            uv.append(found.uv)
            diameter.append(found.diameter)
            peak.append(found.peak)
            offsets.append(offsets[-1] + len(found.uv))
        if progress is not None:
            progress(len(batch))
        batch.clear()

    pending = 0  # missing frames before the first whole one
    with VideoReader(path) as reader, contextlib.closing(_decoded(reader)) as decoded:
        for index, grey in decoded:
            if grey is None and panel is None:
                pending += 1
                continue
            if panel is None:
                shape = grey.shape
                panel = _find_panel(grey, path)
                mask = panel_mask(grey.shape, panel)
                lights = LightReader(panel)  # samples the lamps now, decodes them all at the end
                batch.extend(np.zeros(shape, np.uint8) for _ in range(pending))
                for blank in batch:
                    lights.add(blank)
            # A missing frame is a black one here: no lamp reads, no blob; it is flagged below.
            grey = np.zeros(shape, np.uint8) if grey is None else grey
            lights.add(grey)
            batch.append(grey)  # each frame the reader yields is a new array
            if len(batch) >= _BLOB_BATCH:
                detect()
        damaged = dict(reader.damaged)
    if batch:
        detect()
    timeline = _mark_damaged(_build_timeline(lights, path, readout_s), damaged)
    for index, why in sorted(damaged.items()):
        log.debug("%s: frame %d of %s %s: missing", camera, index, path, why)
    log.info("%s: %d frames; lights read, lamp radius %.1f px; %s", camera, len(offsets) - 1, panel.radius,
             "; ".join(_segment_text(fit) for fit in timeline.segments))
    return Scan(
        camera=camera,
        path=str(path),
        shape=tuple(shape),
        panel_corners=np.asarray(panel.corners, dtype=float),
        timeline=timeline,
        offsets=np.asarray(offsets, dtype=np.int64),
        uv=np.concatenate(uv).reshape(-1, 2) if uv else np.empty((0, 2)),
        diameter=np.concatenate(diameter) if diameter else np.empty(0),
        peak=np.concatenate(peak) if peak else np.empty(0),
    )


def _decoded(reader: VideoReader) -> Iterator[tuple[int, np.ndarray | None]]:
    """``reader.frames(missing_ok=True)``, decoded a batch ahead by a thread of its own when a core is free.

    OpenCV allowed more than one thread (``cv2.getNumThreads() > 1``) is
    the sign: a pool's worker, its lanes and a batch set it to one, since
    one job per core already fills the cores; ``cine3d track``, one camera
    in one process, leaves it. The decoder (libjpeg, FFmpeg) runs without
    Python's lock, so decoding the next frames overlaps the detection of
    this batch's. The same frames come in the same order either way; up to
    ``_BLOB_BATCH`` of them wait in the queue (memory flat in video length),
    and an error of the reader is raised here, after the frames before it.
    Close the generator before the reader (it stops and joins the thread).
    """
    if cv2.getNumThreads() <= 1:
        yield from reader.frames(missing_ok=True)
        return
    ahead: queue.Queue = queue.Queue(maxsize=_BLOB_BATCH)
    stop = threading.Event()
    thread = threading.Thread(target=_decode_into, args=(reader, ahead, stop), daemon=True, name="decode-ahead")
    thread.start()
    try:
        while (item := ahead.get()) is not _END:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join()


_END = object()  # the decoding thread's last item


def _decode_into(reader: VideoReader, ahead: queue.Queue, stop: threading.Event) -> None:
    """The decoding thread of :func:`_decoded`: frames, then an error or ``_END``, into ``ahead`` until ``stop``."""
    frames = reader.frames(missing_ok=True)
    try:
        for item in frames:
            if not _put(ahead, item, stop):
                return
        item = _END
    except BaseException as error:  # raised in the scanning thread
        item = error
    finally:
        frames.close()  # its decoder released here, by this thread
    _put(ahead, item, stop)


def _put(ahead: queue.Queue, item, stop: threading.Event) -> bool:
    """Put ``item`` into ``ahead``, waiting while it is full; False if ``stop`` is set first."""
    while not stop.is_set():
        try:
            ahead.put(item, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def _mark_damaged(timeline: Timeline, damaged: dict[int, str]) -> Timeline:
    """``timeline`` with the frames that did not decode flagged ``damaged`` (confidence 0)."""
    if not damaged:
        return timeline
    frames = np.array(sorted(damaged))
    flag = timeline.flag.astype(object)
    flag[frames] = "damaged"
    confidence = timeline.confidence.copy()
    confidence[frames] = 0.0
    return dataclasses.replace(timeline, flag=flag.astype(str), confidence=confidence)


def _segment_text(fit) -> str:
    """One timeline segment in a few words, for the log."""
    return (f"frames {fit.first_frame}-{fit.last_frame} at {fit.rate:.4f} frames/s "
            f"(RMS {fit.rms_ms:.3f} ms, {fit.n_dropped} dropped, {fit.n_duplicated} duplicated)")


def _find_panel(grey: np.ndarray, path) -> object:
    try:
        return find_panel(grey)
    except TimingError as error:
        raise TimingError(f"{path}: frame 0: {error}") from None


def _build_timeline(lights: LightReader | None, path, readout_s: float | None) -> Timeline:
    readings = lights.readings() if lights is not None else []
    try:
        if readout_s == 0.0 or lights is None:
            return build_timeline(readings)
        return build_timeline(readings, TimelineOptions(readout_s=readout_s), lamp_rows=lights.lamp_rows())
    except (TimingError, ConfigError) as error:
        raise type(error)(f"{path}: {error}") from None


