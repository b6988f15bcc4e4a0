"""Reading (and, for the renderer, writing) videos frame by frame as grey images.

:class:`VideoReader` streams any file OpenCV's FFmpeg backend opens, one grey
``uint8 (H, W)`` frame at a time, so memory does not grow with the video's
length. The container's frame rate and frame count are *hints* only: a
frame's time comes from the timing lights (SPEC §1), and frames are numbered
from 0 as the decoder delivers them (SPEC §2).

Failures are :class:`tracker.errors.VideoError` with the file's name and,
for a decoding failure, the frame at which it happened:

- missing path, a directory, or an empty file;
- a file FFmpeg cannot open (e.g. text named ``.avi``) or that reports no
  image size;
- a file that stops decoding before the frame count its container announces
  (truncated, or corrupt bytes that the decoder rejects);
- a file in which no frame decodes at all.

With ``frames(missing_ok=True)`` (the scan), a frame that does not decode
or has another size than the video is yielded as ``None`` — a missing
frame, recorded in :attr:`VideoReader.damaged` — and decoding goes on with
the next; more than half the frames missing is still an error.

Corrupt bytes that the codec does not detect (no checksum) decode as wrong
pixels; no reader can tell those apart from real content.

:class:`VideoWriter` writes grey frames with ``cv2.VideoWriter`` (FFV1
lossless by default, MJPG, XVID, mp4v), or — codecs ``"FFVHUFF"`` (lossless
grey, about 8× faster to decode than FFV1 at 1280 × 1024) and ``"H264"`` —
through the ffmpeg binary bundled with the optional ``imageio-ffmpeg``
package (extra ``bench``), never a system ffmpeg.
"""

from __future__ import annotations

import contextlib
import logging
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracker.errors import VideoError

__all__ = ["VideoInfo", "VideoReader", "VideoWriter", "read_all_frames"]

log = logging.getLogger(__name__)

#: Decoded pixel formats (FourCC of CAP_PROP_CODEC_PIXEL_FORMAT) that are
#: plain 8-bit grey: the reader takes them as they are (CAP_PROP_CONVERT_RGB = 0)
#: instead of converting to BGR and back — exact and faster.
_GREY_FORMATS = frozenset({"Y800", "GREY", "Y8  "})
#: Planar YUV formats whose first plane is 8-bit luma (used with luma_direct=True).
_LUMA_FORMATS = _GREY_FORMATS | {"I420", "IYUV", "YV12"}

#: Limited-range ("TV") luma: black at 16, white at 235. Stretched to full
#: range (0–255) as FFmpeg's own YUV → RGB conversion scales it.
_LIMITED_BLACK, _LIMITED_SPAN = 16, 219

#: Reads tried after a failed one before the video is taken as ending there (``missing_ok``).
_RETRIES = 8

#: Codecs written through cv2.VideoWriter (FourCC as OpenCV spells it).
_CV2_FOURCC = {"FFV1": "FFV1", "MJPG": "MJPG", "XVID": "XVID", "mp4v": "mp4v"}
#: Codecs written through imageio-ffmpeg's bundled ffmpeg: encoder arguments.
_FFMPEG_CODECS = {
    "FFVHUFF": ["-c:v", "ffvhuff", "-pix_fmt", "gray"],
    "H264": ["-c:v", "libx264", "-preset", "veryfast", "-crf", "18", "-pix_fmt", "yuv420p"],
}


@dataclass(frozen=True)
class VideoInfo:
    """What the container says about a video (hints: time comes from the lights).

    Attributes
    ----------
    path : Path
    width, height : int
        Frame size, px.
    fps_hint : float
        Frame rate the container announces, frames/s (0 if none).
    frame_count_hint : int
        Frame count the container announces (0 if unknown).
    pixel_format : str
        FourCC of the decoded pixel format (``"Y800"`` grey, ``"I420"``
        YUV 4:2:0, ...), empty if unknown.
    """

    path: Path
    width: int
    height: int
    fps_hint: float
    frame_count_hint: int
    pixel_format: str = ""


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """Silence OpenCV's own log while a capture opens (and decodes its first frame), then restore its level.

    Opening prints OpenCV warnings for files it cannot open and for
    ``CAP_PROP_CONVERT_RGB = 0``; the reader reports problems as
    :class:`VideoError` instead. (OpenCV's log level is process-wide; it is
    changed only for the duration of the open call.)
    """
    previous = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(previous)


class VideoReader:
    """Stream a video's frames as grey ``uint8`` images.

    Parameters
    ----------
    path : str or Path
        Video file.
    threads : int or None, optional
        Decoder threads for FFmpeg (``CAP_PROP_N_THREADS``); None keeps
        OpenCV's default (one per core).
    luma_direct : bool or None, optional
        None (default): grey-coded videos (FFV1 written grey) are read
        without any conversion, and MJPG (full-range JPEG) by its luma
        channel alone: each frame's JPEG is taken from the container as it is
        and decoded by libjpeg straight to grey (``cv2.imdecode``), which
        skips the colour channels' decoding altogether;
        planar YUV 4:2:0 videos (H.264, MPEG-4, whose luma is limited range
        by convention) by their luma plane, stretched from 16–235 to 0–255 —
        the grey image BGR → grey gives, to a grey level, without the colour
        conversion; everything else is decoded to BGR and converted with
        ``cv2.cvtColor``. True: take the raw luma plane of planar YUV 4:2:0
        videos as it is (16–235 for limited range). False: always via BGR.

    Raises
    ------
    VideoError
        If the file is missing, empty or cannot be opened as a video.

    Examples
    --------
    >>> with VideoReader("cam1.mkv") as video:            # doctest: +SKIP
    ...     for index, grey in video.frames():
    ...         ...
    """

    def __init__(self, path, *, threads: int | None = None, luma_direct: bool | None = None) -> None:
        self.path = Path(path)
        self.threads = threads
        self._luma = False
        if not self.path.exists():
            raise VideoError(f"{self.path}: video not found; check the path")
        if not self.path.is_file():
            raise VideoError(f"{self.path}: not a file; pass a video file")
        if self.path.stat().st_size == 0:
            raise VideoError(f"{self.path}: empty file (0 bytes); record or copy the video again")
        capture = self._open()
        try:
            width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
            height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
            fps = float(capture.get(cv2.CAP_PROP_FPS))
            count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            code = int(capture.get(cv2.CAP_PROP_CODEC_PIXEL_FORMAT))
            codec = int(capture.get(cv2.CAP_PROP_FOURCC))
        finally:
            capture.release()
        if width <= 0 or height <= 0:
            raise VideoError(f"{self.path}: the container reports no image size; the file is not a readable video")
        pixel_format = code.to_bytes(4, "little").decode("ascii", errors="replace") if code > 0 else ""
        self.info = VideoInfo(self.path, width, height, fps if np.isfinite(fps) and fps > 0 else 0.0, max(count, 0), pixel_format)
        mjpeg = codec > 0 and codec.to_bytes(4, "little") == b"MJPG"
        # JPEG (MJPG) is full-range YCbCr by definition (JFIF), so its luma
        # channel is the grey image BGR → grey would give. Decoding the JPEG
        # to grey decodes that channel only: a fifth faster than taking the
        # luma plane of FFmpeg's full decode, and half the cost of BGR → grey.
        self._jpeg = luma_direct is None and mjpeg
        # The luma plane of limited-range YUV, stretched: a fraction of the
        # cost of FFmpeg's conversion to BGR and OpenCV's back to grey.
        self._stretch = luma_direct is None and not mjpeg and pixel_format in _LUMA_FORMATS - _GREY_FORMATS
        if luma_direct is None:
            self._luma = pixel_format in _GREY_FORMATS or self._stretch
        else:
            self._luma = bool(luma_direct) and pixel_format in _LUMA_FORMATS
        self._closed = False

    def _open(self, packets: bool = False) -> cv2.VideoCapture:
        """A capture of the file; with ``packets``, one that returns each frame's coded bytes undecoded."""
        params = [] if self.threads is None else [cv2.CAP_PROP_N_THREADS, int(self.threads)]
        if packets:
            params += [cv2.CAP_PROP_FORMAT, -1]
        elif self._luma:
            params += [cv2.CAP_PROP_CONVERT_RGB, 0]
        with _quiet_opencv():
            capture = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG, params)
        if not capture.isOpened():
            capture.release()
            raise VideoError(f"{self.path}: OpenCV's FFmpeg backend cannot open it as a video; convert it (e.g. to FFV1 or MJPG) or check the file")
        return capture

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Mark the reader closed (each :meth:`frames` call owns its decoder)."""
        self._closed = True

    def frames(self, missing_ok: bool = False) -> Iterator[tuple[int, np.ndarray | None]]:
        """Decode the frames one at a time.

        Parameters
        ----------
        missing_ok : bool
            Yield a frame that cannot be decoded, or has another size than
            the video, as None (a missing frame, noted in :attr:`damaged`)
            instead of raising, as long as at most half the frames are.

        Yields
        ------
        index : int
            Frame number from 0 in decoding order (SPEC §2).
        grey : ndarray of shape (H, W), uint8, or None
            The frame in grey levels (see ``luma_direct`` for how
            each kind of video is read). A new array each time:
            the reader never writes into a frame it has yielded, so a caller
            may keep a few. None for a missing frame (``missing_ok``).

        Raises
        ------
        VideoError
            If no frame decodes, or decoding stops before the frame count the
            container announces (names the first frame that failed), or a
            frame has another size than the video (without ``missing_ok``),
            or more than half the frames are missing.
        """
        if self._closed:
            raise VideoError(f"{self.path}: reader is closed; open a new VideoReader")
        self.damaged: dict[int, str] = {}
        self._missing_ok = missing_ok
        if self._jpeg:
            yield from self._jpeg_frames()
            return
        capture = self._open()
        index = 0
        # OpenCV warns (once, on some early frame) that it passes yuvj420p's luma
        # through as 8UC1, which is what luma reading asks for; its log stays
        # silent while this reader decodes and is restored after.
        with _quiet_opencv() if self._luma else contextlib.nullcontext():
            try:
                while True:
                    ok, frame = capture.read()
                    if not ok or frame is None:
                        failed = self._skip_failed(capture, index)
                        if failed is None:
                            break
                        for _ in range(failed[0]):
                            yield index, None
                            index += 1
                        ok, frame = True, failed[1]
                    if frame.ndim == 3:
                        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                    elif self._luma and frame.shape[0] > self.info.height:
                        frame = frame[: self.info.height]  # planar YUV buffer: luma rows first
                    if self._stretch:
                        frame = _stretch_limited(frame)
                    yield index, self._checked(frame, index)
                    index += 1
            finally:
                capture.release()
        self._check_count(index)

    def _skip_failed(self, capture: cv2.VideoCapture, index: int):
        """After a failed read at ``index``: (frames that failed, the next frame) if decoding resumes, else None.

        Only with ``missing_ok`` and before the count the container announces
        (a read past it is the end of the video); a few more reads are tried.
        """
        if not self._missing_ok or index >= self.info.frame_count_hint:
            return None
        for failed in range(1, _RETRIES + 1):
            if index + failed >= self.info.frame_count_hint:
                return None
            ok, frame = capture.read()
            if ok and frame is not None:
                for i in range(index, index + failed):
                    self.damaged[i] = "does not decode"
                return failed, frame
        return None

    def _jpeg_frames(self) -> Iterator[tuple[int, np.ndarray]]:
        """MJPG frames: each frame's JPEG from the container, decoded to grey by libjpeg."""
        capture = self._open(packets=True)
        index = 0
        try:
            while True:
                ok, packet = capture.read()
                if not ok or packet is None or packet.size == 0:
                    break
                frame = cv2.imdecode(packet.reshape(-1), cv2.IMREAD_GRAYSCALE)
                if frame is None:  # a cut or damaged JPEG
                    if not self._missing_ok:
                        break  # the file is bad from here on
                    self.damaged[index] = "does not decode"
                    yield index, None
                else:
                    yield index, self._checked(frame, index)
                index += 1
        finally:
            capture.release()
        self._check_count(index)

    def _checked(self, frame: np.ndarray, index: int) -> np.ndarray | None:
        """``frame``, or None (missing) when it is not the video's size: VideoError without ``missing_ok``."""
        if frame.shape == (self.info.height, self.info.width):
            return frame
        size = f"{frame.shape[1]}x{frame.shape[0]} px"
        if not self._missing_ok:
            raise VideoError(f"{self.path}: frame {index} is {size}, the video is {self.info.width}x{self.info.height}; the file is corrupt")
        self.damaged[index] = f"is {size}"
        return None

    def _check_count(self, decoded: int) -> None:
        """VideoError when no frame, or fewer than the container announced, or too few whole frames decoded."""
        expected = self.info.frame_count_hint
        if decoded and 2 * len(self.damaged) > decoded:
            raise VideoError(f"{self.path}: {len(self.damaged)} of {decoded} frames cannot be decoded or have "
                             "another size; the file is corrupt, re-copy or re-record it")
        if decoded == 0:
            raise VideoError(f"{self.path}: no frame could be decoded (decoding failed at frame 0); the file is corrupt or truncated")
        if expected and decoded < expected:
            raise VideoError(f"{self.path}: decoding failed at frame {decoded} of {expected} announced; the file is truncated or corrupt from there on, re-copy or re-record it")


def _stretch_limited(luma: np.ndarray) -> np.ndarray:
    """Limited-range luma (H, W) uint8 as full-range grey, in place: ``round((Y − 16) · 255 / 219)``, saturated.

    Two saturating OpenCV passes; cv2.LUT gives the same bytes at 1.5× the
    cost. In place, because a fresh 1.3 Mpx image per pass costs more in
    page faults than the arithmetic (the frames are kept in batches).
    """
    cv2.subtract(luma, _LIMITED_BLACK, dst=luma)
    return cv2.multiply(luma, 1.0, dst=luma, scale=255 / _LIMITED_SPAN)


def read_all_frames(path) -> np.ndarray:
    """Every frame of a (short) video at once: ndarray (F, H, W) uint8. For tests and tools."""
    with VideoReader(path) as video:
        return np.stack([grey for _, grey in video.frames()])


class VideoWriter:
    """Write grey ``uint8 (H, W)`` frames to a video file, one at a time.

    Parameters
    ----------
    path : str or Path
        Output file (its parent folder must exist).
    width, height : int
        Frame size, px.
    fps : float
        Frame rate stored in the container (a hint for readers).
    codec : {"FFV1", "MJPG", "XVID", "mp4v", "FFVHUFF", "H264"}, optional
        "FFV1" (default) and "FFVHUFF" are lossless. "FFVHUFF" and "H264"
        need the ``imageio-ffmpeg`` package (optional extra ``bench``).

    Raises
    ------
    VideoError
        If the codec is unknown or cannot be opened here.
    """

    def __init__(self, path, width: int, height: int, fps: float, codec: str = "FFV1") -> None:
        self.path = Path(path)
        self.size = (int(width), int(height))
        self.frames_written = 0
        self._pipe = None
        self._writer = None
        if codec in _FFMPEG_CODECS:
            self._pipe = self._open_ffmpeg(fps, codec)
        elif codec in _CV2_FOURCC:
            writer = cv2.VideoWriter(str(self.path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*_CV2_FOURCC[codec]), float(fps), self.size, False)
            if not writer.isOpened():
                raise VideoError(f"{self.path}: OpenCV cannot open a {codec} writer here; choose FFV1 or MJPG")
            self._writer = writer
        else:
            raise VideoError(f"{self.path}: unknown codec {codec!r}; choose one of FFV1, MJPG, XVID, mp4v, FFVHUFF, H264")

    def _open_ffmpeg(self, fps: float, codec: str):
        try:
            import imageio_ffmpeg
        except ImportError:
            raise VideoError(f"{self.path}: codec {codec} needs the imageio-ffmpeg package (pip install 'cine3d[bench]'); or choose FFV1") from None
        width, height = self.size
        command = [
            imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error",
            "-f", "rawvideo", "-pix_fmt", "gray", "-s", f"{width}x{height}", "-r", f"{fps}", "-i", "-",
            *_FFMPEG_CODECS[codec], str(self.path),
        ]
        return subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def write(self, grey: np.ndarray) -> None:
        """Append one frame: ndarray (H, W) uint8."""
        width, height = self.size
        if grey.shape != (height, width) or grey.dtype != np.uint8:
            raise VideoError(f"{self.path}: frame {self.frames_written} is {grey.dtype} {grey.shape}, the writer takes uint8 ({height}, {width})")
        if self._pipe is not None:
            self._pipe.stdin.write(np.ascontiguousarray(grey).tobytes())
        else:
            self._writer.write(grey)
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._pipe is not None:
            pipe, self._pipe = self._pipe, None
            _, err = pipe.communicate()
            if pipe.returncode != 0:
                raise VideoError(f"{self.path}: ffmpeg failed writing the video ({err.decode(errors='replace').strip()[:200]}); choose FFV1")

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
