"""Render speed of the full standard trial and decode speed of its videos.

Usage::

    python benchmarks/bench_render.py [--out benchmarks/out/render] [--seconds 2.0] [--skip-render]

Renders ``standard_trial("full")`` (FFV1) and an MJPG copy of camera 1, then
times decoding 1280 x 1024 frames with :class:`tracker.video.VideoReader`
(``cv2.VideoCapture``, FFmpeg backend) under several settings: decoder
threads (OpenCV's default, 1, 2), and the grey conversion (``cvtColor`` as
the reader does, taking one channel of the BGR frame, and
``CAP_PROP_CONVERT_RGB = 0``, whose output is checked against the truth).
Prints one line per measurement.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import cv2
import numpy as np

from tracker.render import render_trial, standard_trial
from tracker.video import VideoReader, VideoWriter

log = logging.getLogger("bench_render")


def _decode_rate(path: Path, threads: int | None, limit: int) -> float:
    """Frames per second through VideoReader.frames() (cvtColor to grey)."""
    start = time.perf_counter()
    count = 0
    with VideoReader(path, threads=threads) as video:
        for _, _grey in video.frames():
            count += 1
            if count >= limit:
                break
    return count / (time.perf_counter() - start)


def _raw_rate(path: Path, mode: str, limit: int) -> tuple[float, bool]:
    """Frames per second of bare cv2 reading with a grey conversion ``mode``; and whether it gave the right grey."""
    params = [cv2.CAP_PROP_CONVERT_RGB, 0] if mode == "convert_rgb_0" else []
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, params)
    reference = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    ok_ref, first = reference.read()
    reference.release()
    expected = cv2.cvtColor(first, cv2.COLOR_BGR2GRAY)
    start = time.perf_counter()
    count, correct = 0, None
    while count < limit:
        ok, frame = capture.read()
        if not ok:
            break
        if mode == "bgr_only":
            grey = frame
        elif mode == "channel":
            grey = frame[:, :, 0]
        elif mode == "cvtcolor":
            grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        else:
            grey = frame
        if correct is None:
            correct = mode == "bgr_only" or (grey.shape == expected.shape and bool(np.array_equal(grey, expected)))
        count += 1
    rate = count / (time.perf_counter() - start)
    capture.release()
    return rate, bool(correct)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/out/render"))
    parser.add_argument("--seconds", type=float, default=2.0, help="motion length, s")
    parser.add_argument("--frames", type=int, default=150, help="frames decoded per measurement")
    parser.add_argument("--skip-render", action="store_true", help="reuse the videos in --out")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cam1 = args.out / "cam1.mkv"
    if not args.skip_render:
        scene = standard_trial("full", motion_seconds=args.seconds)
        start = time.perf_counter()
        truth = render_trial(scene, args.out)
        elapsed = time.perf_counter() - start
        frames = sum(c.n_frames for c in truth.cameras)
        print(f"render full standard trial ({args.seconds:g} s motion): {frames} frames in {elapsed:.1f} s = {frames / elapsed:.1f} frames/s (FFV1)")
        mjpg = args.out / "cam1_mjpg.mkv"
        start = time.perf_counter()
        with VideoReader(cam1) as video, VideoWriter(mjpg, video.info.width, video.info.height, 100.0, "MJPG") as writer:
            for _, grey in video.frames():
                writer.write(grey)
        print(f"transcode cam1 to MJPG: {time.perf_counter() - start:.1f} s")
    for name in ("cam1.mkv", "cam1_mjpg.mkv"):
        path = args.out / name
        size_mb = path.stat().st_size / 1e6
        for threads in (None, 1, 2):
            rate = _decode_rate(path, threads, args.frames)
            print(f"{name} ({size_mb:.0f} MB) VideoReader threads={threads}: {rate:.1f} frames/s")
        for mode in ("bgr_only", "channel", "cvtcolor", "convert_rgb_0"):
            rate, correct = _raw_rate(path, mode, args.frames)
            print(f"{name} raw cv2 read + {mode}: {rate:.1f} frames/s, grey correct: {correct}")


if __name__ == "__main__":
    main()
