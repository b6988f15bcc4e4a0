"""End-to-end accuracy and speed of ``cine3d process`` on full-size renders.

    python -m benchmarks.bench_process [--codec MJPG] [--seconds 2] [--distortion 0]

Renders the standard trial (1280×1024, camera 1 at 100 frames/s, camera 2 at
120 frames/s) in the given codec, then in one run measures:

- bare decoding of both videos, one process per camera (the floor);
- ``cine3d process`` end to end with the demo's corrections and JCA files,
  called in this process (``run_process``) and then as a command from the
  shell (Python's start-up and imports included);
- how much faster than real time (the time the cameras filmed over the time
  the run took), frames per second per camera, the ratio of process to bare
  decoding, the
  share of the time decoding takes, and the peak memory of a process;
- 3D RMS error against the render's truth inside the control volume, the
  coverage (samples seen by ≥ 2 cameras that have a 3D value) and the
  samples invented where fewer than two cameras saw the target.

Run it twice with different ``--seconds`` to see that memory stays flat.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _decode(path: str) -> int:
    from tracker.video import VideoReader

    import cv2

    cv2.setNumThreads(1)
    n = 0
    with VideoReader(path) as reader:
        for _ in reader.frames():
            n += 1
    return n


def bare_decoding(paths) -> tuple[float, int]:
    """Seconds to decode every video, one process per video; frames decoded."""
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(len(paths), mp_context=context) as pool:
        list(pool.map(_decode, [str(p) for p in paths[:1]]))  # warm the workers' imports
        start = time.perf_counter()
        frames = sum(pool.map(_decode, [str(p) for p in paths]))
    return time.perf_counter() - start, frames


def command_line_seconds(videos, folder: Path, corrections: Path, jca: Path) -> float:
    """Wall-clock seconds of ``cine3d process`` run as a user runs it, into a fresh folder."""
    out = folder / "out_command"
    shutil.rmtree(out, ignore_errors=True)
    command = [sys.executable, "-m", "tracker.cli", "process", *map(str, videos), "--out", str(out),
               "--corrections", str(corrections), "--jca", str(jca), "--quiet"]
    start = time.perf_counter()
    subprocess.run(command, check=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--codec", default="MJPG", help="FFV1 (lossless) or MJPG")
    parser.add_argument("--seconds", type=float, default=2.0, help="motion length, s")
    parser.add_argument("--distortion", type=float, default=0.0, help="radial k1 of both cameras")
    parser.add_argument("--keep", type=Path,
                        help="render and process into this folder and keep it (a later run reuses the render)")
    args = parser.parse_args()

    from tracker.corrections import read_corrections
    from tracker.formats.jca_toml import read_jca_toml
    from tracker.render import load_truth, render_trial, standard_trial
    from tracker.pipeline.demo import compare_with_truth, write_demo_inputs
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    folder = args.keep or Path(tempfile.mkdtemp(prefix="cine3d-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    distortion = (args.distortion, 0.0) if args.distortion else None
    scene = standard_trial("full", motion_seconds=args.seconds, codec=args.codec, distortion=distortion)
    start = time.perf_counter()
    if (folder / "videos" / "truth.json").exists():  # --keep folder of an earlier run: reuse its render
        truth = load_truth(folder / "videos")
    else:
        truth = render_trial(scene, folder / "videos")
        print(f"rendered {args.codec} in {time.perf_counter() - start:.1f} s")
    corrections, jca_path = write_demo_inputs(folder, truth)
    frames_per_camera = [c.n_frames for c in truth.cameras]

    decode_s, frames = bare_decoding(truth.video_paths)
    jca = read_jca_toml(jca_path)
    shutil.rmtree(folder / "out", ignore_errors=True)  # no cached scans: measure the whole run
    options = ProcessOptions(videos=tuple(truth.video_paths), out=folder / "out",
                             corrections=read_corrections(corrections), jca=jca, show_progress=False)
    start = time.perf_counter()
    result = run_process(options, TrialFolder(folder / "out"))
    process_s = time.perf_counter() - start
    # One camera is scanned in this process and the others in workers: the largest of them.
    peak_mb = max(resource.getrusage(who).ru_maxrss for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024
    comparison = compare_with_truth(result, truth, options.structure, jca)

    command_s = command_line_seconds(truth.video_paths, folder, corrections, jca_path)

    slowest = max(frames_per_camera)
    # How long the videos last (frames over rate, the longest camera); the
    # pause between the calibration sequence and the motion is not filmed.
    filmed_s = max(len(c.frame_times) / c.rate_hz for c in truth.cameras)
    print(f"codec {args.codec}, {args.seconds:g} s of motion, frames per camera {frames_per_camera}")
    print(f"bare decoding (both cameras in parallel): {decode_s:.2f} s = {slowest / decode_s:.0f} frames/s per camera")
    stages = ", ".join(f"{s.name} {s.seconds:.2f}" for s in result.report.stages)
    print(f"filmed: {filmed_s:.2f} s of video per camera")
    print(f"process end to end: {process_s:.2f} s = {filmed_s / process_s:.2f} x real time, "
          f"{slowest / process_s:.0f} frames/s per camera (stages, s: {stages})")
    print(f"the command line, from the shell (Python's start and imports included): {command_s:.2f} s = "
          f"{filmed_s / command_s:.2f} x real time, {slowest / command_s:.0f} frames/s per camera")
    print(f"ratio process / decoding throughput: {decode_s / process_s:.2f}; "
          f"decoding is {100 * decode_s / process_s:.0f} % of the run")
    print(f"peak memory of one process: {peak_mb:.0f} MB")
    print(f"3D RMS error inside the control volume: {comparison.rms_error:.4f} cm "
          f"(all samples {comparison.rms_error_all:.4f} cm)")
    print(f"coverage {100 * comparison.coverage:.2f} %, invented samples {comparison.invented}")
    print("angles RMS vs truth (deg): " + ", ".join(f"{k} {v:.3f}" for k, v in comparison.angle_rms_deg.items()))
    if args.keep is None:
        shutil.rmtree(folder)


if __name__ == "__main__":
    main()
