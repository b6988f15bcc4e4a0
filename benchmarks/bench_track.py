"""Speed and memory of one camera's scan (``cine3d track``) against bare decoding.

    python -m benchmarks.bench_track [--codec MJPG] [--seconds 2 4]

For each motion length, renders camera 1 of the full-size standard trial
(1280×1024, 100 frames/s), then in one process and one run: decodes the file
bare (the floor), and scans it as ``cine3d track`` does (decode + timing
lights + blob detection), each in a fresh child process so peak memory is
measured per task. Prints frames/s, the throughput ratio scan / decoding
(goal ≥ 0.5) and the peak memory of each, which must not grow with length.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import resource
import tempfile
import time
from pathlib import Path


def _child(task: str, path: str) -> tuple[float, int, float]:
    """(seconds, frames, peak RSS MB) of decoding or scanning ``path`` in this process."""
    import cv2

    from tracker.scan import scan_video
    from tracker.video import VideoReader

    cv2.setNumThreads(1)
    start = time.perf_counter()
    if task == "decode":
        frames = 0
        with VideoReader(path) as reader:
            for _ in reader.frames():
                frames += 1
    else:
        frames = scan_video(Path(path), "cam1").n_frames
    seconds = time.perf_counter() - start
    return seconds, frames, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def measure(task: str, path: Path) -> tuple[float, int, float]:
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=context) as pool:
        return pool.submit(_child, task, str(path)).result()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--codec", default="MJPG")
    parser.add_argument("--seconds", type=float, nargs="+", default=[2.0, 4.0])
    args = parser.parse_args()

    from tracker.render import render_trial, standard_trial

    print("motion_s frames decode_fps scan_fps ratio decode_peak_MB scan_peak_MB")
    for seconds in args.seconds:
        folder = Path(tempfile.mkdtemp(prefix="cine3d-track-"))
        scene = standard_trial("full", motion_seconds=seconds, codec=args.codec, rates_hz=(100.0,))
        truth = render_trial(scene, folder)
        path = truth.video_paths[0]
        d_s, frames, d_mb = measure("decode", path)
        s_s, _, s_mb = measure("scan", path)
        print(f"{seconds:8g} {frames:6d} {frames / d_s:10.1f} {frames / s_s:8.1f} {d_s / s_s:5.2f} "
              f"{d_mb:14.0f} {s_mb:12.0f}")


if __name__ == "__main__":
    main()
