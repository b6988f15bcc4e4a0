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


class LabVideoWriter(VideoWriter):
    """Write grey ``uint8 (H, W)`` frames as MJPEG at a JPEG quality or H.264 at a CRF.

    Parameters
    ----------
    path : str or Path
    width, height : int
    fps : float
    codec : str
        "MJPG" or "H264" are compressed at ``quality``; any other codec is
        written as :class:`~tracker.video.VideoWriter` writes it.
    quality : int or None, optional
        JPEG quality for MJPG (default 65), CRF for H264 (default 26).
    """

    def __init__(self, path, width: int, height: int, fps: float, codec: str, quality: int | None = None) -> None:
        self.quality = DEFAULT_QUALITY.get(codec) if quality is None else int(quality)
        self._jpeg = False
        try:
            import imageio_ffmpeg
        except ImportError:
            imageio_ffmpeg = None
        if codec not in DEFAULT_QUALITY or imageio_ffmpeg is None:
            if codec == "MJPG":
                log.warning("%s: imageio-ffmpeg missing, MJPEG written at OpenCV's own quality, not %d", path, self.quality)
            super().__init__(path, width, height, fps, codec)  # H264 without imageio-ffmpeg: its one-line error
            return
        self.path = Path(path)
        self.size = (int(width), int(height))
        self.frames_written = 0
        self._writer = None
        self._jpeg = codec == "MJPG"
        if self._jpeg:
            source = ["-f", "mjpeg", "-framerate", f"{fps}", "-i", "-", "-c:v", "copy"]
        else:
            source = ["-f", "rawvideo", "-pix_fmt", "gray", "-s", f"{width}x{height}", "-r", f"{fps}", "-i", "-",
                      "-c:v", "libx264", "-preset", "veryfast", "-crf", str(self.quality), "-pix_fmt", "yuv420p"]
        command = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", *source, str(self.path)]
        self._pipe = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def write(self, grey: np.ndarray) -> None:
        """Append one frame: ndarray (H, W) uint8."""
        if not self._jpeg:
            super().write(grey)
            return
        width, height = self.size
        if grey.shape != (height, width) or grey.dtype != np.uint8:
            raise VideoError(f"{self.path}: frame {self.frames_written} is {grey.dtype} {grey.shape}, the writer takes uint8 ({height}, {width})")
        ok, data = cv2.imencode(".jpg", grey, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise VideoError(f"{self.path}: libjpeg could not compress frame {self.frames_written}")
        self._pipe.stdin.write(data.tobytes())
        self.frames_written += 1
