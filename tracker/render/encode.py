"""Video writers at a chosen compression: MJPEG at a JPEG quality, H.264 at a CRF.

OpenCV's FFmpeg writer has no quality setting for MJPEG, so each frame is
compressed by libjpeg (``cv2.imencode``, exactly the quality asked) and the
JPEG stream is put into a Matroska file by imageio-ffmpeg's bundled ffmpeg
without re-encoding (``-c:v copy``). H.264 goes through the same ffmpeg
(libx264, ``-crf``). Without imageio-ffmpeg, MJPEG falls back to OpenCV's
writer at its own quality and H.264 is refused (one-line error).
"""

from __future__ import annotations

import logging
import subprocess
from pathlib import Path

import cv2
import numpy as np

from tracker.errors import VideoError
from tracker.video import VideoWriter

__all__ = ["LabVideoWriter", "DEFAULT_QUALITY"]

log = logging.getLogger(__name__)

#: Default quality per codec: JPEG quality (0–100) for MJPG, CRF for H264.
DEFAULT_QUALITY = {"MJPG": 65, "H264": 26}


class LabVideoWriter:
    """Write grey ``uint8 (H, W)`` frames as MJPEG at a JPEG quality or H.264 at a CRF.

    Parameters
    ----------
    path : str or Path
    width, height : int
    fps : float
    codec : str
        "MJPG" or "H264" are compressed at ``quality``; any other codec is
        written by :class:`~tracker.video.VideoWriter`.
    quality : int or None, optional
        JPEG quality for MJPG (default 65), CRF for H264 (default 26).
    """

    def __init__(self, path, width: int, height: int, fps: float, codec: str, quality: int | None = None) -> None:
        self.path = Path(path)
        self.size = (int(width), int(height))
        self.codec = codec
        self.quality = DEFAULT_QUALITY.get(codec) if quality is None else int(quality)
        self._pipe = None
        self._fallback = None
        if codec not in DEFAULT_QUALITY:
            self._fallback = VideoWriter(path, width, height, fps, codec)
            return
        try:
            import imageio_ffmpeg
        except ImportError:
            if codec == "H264":
                raise VideoError(f"{self.path}: codec H264 needs the imageio-ffmpeg package (pip install 'cine3d[bench]'); or choose MJPG") from None
            log.warning("%s: imageio-ffmpeg missing, MJPEG written at OpenCV's own quality, not %d", self.path, self.quality)
            self._fallback = VideoWriter(path, width, height, fps, codec)
            return
        if codec == "MJPG":
            source = ["-f", "mjpeg", "-framerate", f"{fps}", "-i", "-", "-c:v", "copy"]
        else:
            source = ["-f", "rawvideo", "-pix_fmt", "gray", "-s", f"{width}x{height}", "-r", f"{fps}", "-i", "-",
                      "-c:v", "libx264", "-preset", "veryfast", "-crf", str(self.quality), "-pix_fmt", "yuv420p"]
        command = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", *source, str(self.path)]
        self._pipe = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def write(self, grey: np.ndarray) -> None:
        """Append one frame: ndarray (H, W) uint8."""
        if self._fallback is not None:
            self._fallback.write(grey)
            return
        width, height = self.size
        if grey.shape != (height, width) or grey.dtype != np.uint8:
            raise VideoError(f"{self.path}: a frame is {grey.dtype} {grey.shape}, the writer takes uint8 ({height}, {width})")
        if self.codec == "MJPG":
            ok, data = cv2.imencode(".jpg", grey, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:
                raise VideoError(f"{self.path}: libjpeg could not compress a frame")
            self._pipe.stdin.write(data.tobytes())
        else:
            self._pipe.stdin.write(np.ascontiguousarray(grey).tobytes())

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._fallback is not None:
            self._fallback.close()
        if self._pipe is not None:
            pipe, self._pipe = self._pipe, None
            _, err = pipe.communicate()
            if pipe.returncode != 0:
                raise VideoError(f"{self.path}: ffmpeg failed writing the video ({err.decode(errors='replace').strip()[:200]}); choose FFV1")

    def __enter__(self) -> "LabVideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
