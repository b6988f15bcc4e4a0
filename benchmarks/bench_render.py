"""Render speed of the full standard trial and decode speed of its videos.

Usage::

    python benchmarks/bench_render.py [--out benchmarks/out/render] [--seconds 2.0] [--skip-render]

Renders ``standard_trial("full")`` (FFV1), transcodes camera 1 to MJPG
and — with imageio-ffmpeg installed — FFVHUFF and H.264, then times
decoding the 1280 x 1024 frames: bare ``cv2.VideoCapture.read`` (BGR) and
:class:`tracker.video.VideoReader` with OpenCV's default decoder threads, 1
and 2 threads, forced BGR + ``cvtColor``, and ``luma_direct=True``. Lossy
codecs also get their grey-level error against the lossless FFV1. Prints one
line per file.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import time
from pathlib import Path

import cv2
import numpy as np

from tracker.render import render_trial, standard_trial
from tracker.video import VideoReader, VideoWriter

log = logging.getLogger("bench_render")


def _decode_rate(path: Path, limit: int, **options) -> float:
    """Frames per second through VideoReader.frames() with reader ``options``."""
    start = time.perf_counter()
    count = 0
    with VideoReader(path, **options) as video:
        for _, _grey in video.frames():
            count += 1
            if count >= limit:
                break
    return count / (time.perf_counter() - start)


def _raw_bgr_rate(path: Path, limit: int) -> float:
    """Frames per second of bare ``cv2.VideoCapture.read`` (BGR, no grey conversion)."""
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    start = time.perf_counter()
    count = 0
    while count < limit and capture.read()[0]:
        count += 1
    rate = count / (time.perf_counter() - start)
    capture.release()
    return rate


def _error(path: Path, reference: Path, limit: int) -> tuple[int, float]:
    """Max and RMS grey-level difference of the first ``limit`` frames from the lossless reference."""
    worst, total, count = 0, 0.0, 0
    with VideoReader(path) as video, VideoReader(reference) as ref:
        for (_, a), (_, b) in zip(video.frames(), ref.frames()):
            diff = a.astype(np.int16) - b
            worst = max(worst, int(np.abs(diff).max()))
            total += float(np.mean(diff.astype(float) ** 2))
            count += 1
            if count >= limit:
                break
    return worst, float(np.sqrt(total / count))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/out/render"))
    parser.add_argument("--seconds", type=float, default=2.0, help="motion length, s")
    parser.add_argument("--frames", type=int, default=150, help="frames decoded per measurement")
    parser.add_argument("--skip-render", action="store_true", help="reuse the videos in --out")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cam1 = args.out / "cam1.mkv"
    codecs = ["MJPG"] + (["FFVHUFF", "H264"] if importlib.util.find_spec("imageio_ffmpeg") else [])
    if not args.skip_render:
        scene = standard_trial("full", motion_seconds=args.seconds)
        start = time.perf_counter()
        truth = render_trial(scene, args.out)
        elapsed = time.perf_counter() - start
        frames = sum(c.n_frames for c in truth.cameras)
        print(f"render full standard trial ({args.seconds:g} s motion, FFV1): {frames} frames in {elapsed:.1f} s = {frames / elapsed:.1f} frames/s")
        for codec in codecs:
            start = time.perf_counter()
            with VideoReader(cam1) as video, VideoWriter(args.out / f"cam1_{codec}.mkv", video.info.width, video.info.height, 100.0, codec) as writer:
                for _, grey in video.frames():
                    writer.write(grey)
            print(f"transcode cam1 to {codec}: {time.perf_counter() - start:.1f} s (includes decoding the FFV1)")
    for name in ["cam1.mkv"] + [f"cam1_{codec}.mkv" for codec in codecs]:
        path = args.out / name
        info = VideoReader(path).info
        size_mb = path.stat().st_size / 1e6 / max(info.frame_count_hint, 1)
        line = [f"{name} [{info.pixel_format}] {size_mb:.2f} MB/frame:"]
        line.append(f"raw cv2 BGR {_raw_bgr_rate(path, args.frames):.0f}")
        for label, options in (("reader", {}), ("threads=1", {"threads": 1}), ("threads=2", {"threads": 2}),
                               ("via BGR", {"luma_direct": False}), ("luma_direct", {"luma_direct": True})):
            line.append(f"{label} {_decode_rate(path, args.frames, **options):.0f}")
        if name != "cam1.mkv":
            worst, rms = _error(path, cam1, 20)
            line.append(f"| error vs FFV1: max {worst}, RMS {rms:.2f} grey levels")
        print(" ".join(line) + " (frames/s)")


if __name__ == "__main__":
    main()
