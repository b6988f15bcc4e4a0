"""Any frame of a video on demand, exactly as the sequential decode gives it.

The review page asks for frames in any order. :class:`FrameSource` answers
frame ``n`` with the same bytes as the ``n``-th frame of
:meth:`tracker.video.VideoReader.frames` (the same capture mode and the same
grey conversion, :meth:`~tracker.video.VideoReader.read_grey`), without ever
holding the video in memory:

1. When opened, it reads the container's packets once without decoding them
   (fast: no pixels) and notes each packet's presentation timestamp and
   whether it is a keyframe. Frame ``n`` is the ``n``-th timestamp in
   ascending order (with B-frames, packets come in decoding order).
2. Frame ``n`` is decoded from a keyframe at or before ``n``: OpenCV
   seeks (``CAP_PROP_POS_FRAMES``, to ``n``'s keyframe or to ``n`` itself,
   whichever decodes less) and the source decodes forward,
   checking every decoded frame's timestamp against the one the index
   expects. A landing anywhere else (a seek that misses, as some H.264 files
   make FFmpeg do) is not trusted: the source decodes from the file's start
   instead, which is the sequential decode itself.
3. A request just ahead of the last decoded frame reads on from there instead
   of seeking (stepping through frames costs one decode each), and a small
   LRU keeps the most recent frames.

Intra-only codecs (MJPG, FFV1) have a keyframe at every frame or every few,
so a frame costs one or a few decodes; H.264 costs up to its keyframe
interval.
"""

from __future__ import annotations

import bisect
import logging
import threading
from collections import OrderedDict

import cv2
import numpy as np

from tracker.errors import VideoError
from tracker.video import VideoReader

__all__ = ["FrameSource"]

log = logging.getLogger(__name__)

#: Decoding on from the last decoded frame beats a seek for requests this close.
_READ_ON_LIMIT = 32
#: Frames OpenCV's FFmpeg seek goes back before its target (cap_ffmpeg_impl.hpp, ``seek``).
_OPENCV_PREROLL = 16


class FrameSource:
    """Random access to one video's grey frames, bit-identical to the sequential decode.

    Parameters
    ----------
    path : str or Path
        The video.
    cache_frames : int, optional
        How many decoded frames to keep (least recently used go first).

    Attributes
    ----------
    n_frames : int
        Frames in the file (its packets).
    width, height : int
        Frame size, px.

    Raises
    ------
    VideoError
        The file cannot be opened or holds no frame.
    """

    def __init__(self, path, cache_frames: int = 32) -> None:
        self.reader = VideoReader(path)
        self.path = self.reader.path
        self.width, self.height = self.reader.info.width, self.reader.info.height
        self._pts, self._keyframes = self._index()
        self.n_frames = len(self._pts)
        if self.n_frames == 0:
            raise VideoError(f"{self.path}: no frame in the file; the file is corrupt or truncated")
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = max(1, int(cache_frames))
        self._capture: cv2.VideoCapture | None = None
        self._next = 0  # the frame the open capture decodes next
        self._lock = threading.Lock()  # one decoder: the server's threads take turns
        self.seeks = 0  # seeks and decodes, for tests and the benchmark
        self.decoded = 0

    def _index(self) -> tuple[list[float], list[int]]:
        """Presentation timestamps in frame order, and the frames that are keyframes."""
        capture = self.reader._open(packets=True)
        stamps: list[tuple[float, bool]] = []
        try:
            while True:
                ok, packet = capture.read()
                if not ok or packet is None or packet.size == 0:
                    break
                stamps.append((capture.get(cv2.CAP_PROP_PTS), bool(capture.get(cv2.CAP_PROP_LRF_HAS_KEY_FRAME))))
        finally:
            capture.release()
        stamps.sort(key=lambda s: s[0])
        pts = [s[0] for s in stamps]
        keyframes = [i for i, (_, key) in enumerate(stamps) if key] or [0]
        if keyframes[0] != 0:
            keyframes.insert(0, 0)  # the file's start is always a place to decode from
        return pts, keyframes

    def close(self) -> None:
        """Release the decoder (the source can still be used: it reopens)."""
        with self._lock:
            self._release()

    def _release(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def frame(self, n: int) -> np.ndarray:
        """Frame ``n`` (from 0) as grey ``uint8 (H, W)``; do not modify it (it is cached).

        Raises
        ------
        IndexError
            ``n`` is outside ``0 … n_frames − 1``.
        VideoError
            Decoding fails.
        """
        if not 0 <= n < self.n_frames:
            raise IndexError(f"frame {n} is outside 0..{self.n_frames - 1}")
        with self._lock:
            cached = self._cache.get(n)
            if cached is not None:
                self._cache.move_to_end(n)
                return cached
            return self._decode_to(n)

    def _keep(self, n: int, grey: np.ndarray) -> None:
        self._cache[n] = grey
        self._cache.move_to_end(n)
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)

    def _keyframe_at_or_before(self, n: int) -> int:
        return self._keyframes[bisect.bisect_right(self._keyframes, max(n, 0)) - 1]

    def _seek_target(self, n: int) -> int:
        """Where to seek for frame ``n``: its keyframe, or ``n`` itself when that decodes less.

        OpenCV's seek to frame ``m`` lands on the keyframe at or before
        ``m − 16`` and decodes forward to ``m`` itself. Seeking to the
        keyframe ``k`` of ``n`` then costs ``k − kf(k − 16)`` decodes inside
        OpenCV plus ``n − k`` here (and keeps those frames for a step back);
        seeking to ``n`` costs ``n − kf(n − 16)``.
        """
        key = self._keyframe_at_or_before(n)
        via_key = key - self._keyframe_at_or_before(key - _OPENCV_PREROLL) + (n - key)
        direct = n - self._keyframe_at_or_before(n - _OPENCV_PREROLL)
        return n if direct < via_key else key

    def _decode_to(self, n: int) -> np.ndarray:
        key = self._keyframe_at_or_before(n)
        read_on = self._capture is not None and max(key, n - _READ_ON_LIMIT) <= self._next <= n
        if not read_on:
            self._position(self._seek_target(n))
        grey = self._read_forward(n)
        if grey is None:  # the seek landed elsewhere: decode from the start instead
            log.debug("%s: seek to frame %d missed; decoding from the start", self.path, key)
            self._position(0, seek=False)
            grey = self._read_forward(n)
            if grey is None:
                self._release()
                raise VideoError(f"{self.path}: frame {n} cannot be decoded; the file changed or is corrupt, "
                                 "run cine3d process on it again")
        return grey

    def _position(self, frame: int, seek: bool = True) -> None:
        """A fresh capture whose next decoded frame should be ``frame``."""
        if not seek or self._capture is None:  # opening costs more than a seek
            self._release()
            self._capture = self.reader.open_capture()
        if seek and (frame > 0 or self._next > 0):
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, frame)
            self.seeks += 1
        self._next = frame

    def _read_forward(self, n: int) -> np.ndarray | None:
        """Decode up to frame ``n``; None as soon as a frame is not the one expected."""
        while self._next <= n:
            grey = self.reader.read_grey(self._capture, self._next)
            self.decoded += 1
            if grey is None or self._capture.get(cv2.CAP_PROP_PTS) != self._pts[self._next]:
                self._release()
                return None
            self._keep(self._next, grey)
            self._next += 1
        return self._cache[n]

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
