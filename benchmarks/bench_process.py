"""End-to-end accuracy and speed of ``cine3d process`` and ``cine3d track`` on full-size renders.

    python -m benchmarks.bench_process [--size full|960x720|small] [--codec MJPG] [--seconds 2]
                                       [--distortion 0] [--repeats 3] [--keep DIR]

Run from the repository's root. Renders the standard trial (camera 1 at
100 frames/s, camera 2 at 120 frames/s) at the given size and codec. Each of
the following runs as a command from the shell (Python's start and imports
included), the whole set ``--repeats`` times over, alternating, so that the
machine's load falls on all alike:

- bare decoding: ``benchmarks/bare_decode.py``, one process per video in
  parallel, the reader and grey conversion cine3d uses (the floor), and the
  same for camera 1 alone (the floor of ``track``);
- ``cine3d process`` into a fresh folder, then the same command again into
  the same folder (every scan cached);
- ``cine3d track`` of camera 1 into a fresh folder;
- ``cine3d process`` given a malformed structure CSV (the time to report a
  user's mistake).

It prints the median and the spread (min–max) of each, the ratios of the
medians, and the peak memory of one process. Then ``process`` runs once in
this process (``run_process``) for its stage timings and the accuracy: 3D
RMS error against the render's truth inside the control volume, the coverage
(samples seen by ≥ 2 cameras that have a 3D value) and the samples invented
where fewer than two cameras saw the target.

Run it twice with different ``--seconds`` to see that memory stays flat.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CLI = [sys.executable, "-m", "tracker.cli"]


def _seconds(*commands: list[str], expect: int = 0) -> float:
    """Wall-clock seconds of ``commands``, each a process of its own as from the shell, run in parallel.

    Each must end with exit code ``expect``.
    """
    start = time.perf_counter()
    running = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for c in commands]
    codes = [p.wait() for p in running]
    seconds = time.perf_counter() - start
    if any(code != expect for code in codes):
        raise SystemExit(f"{commands}: exit codes {codes}, expected {expect}")
    return seconds


def timed_commands(videos, folder: Path, corrections: Path, jca: Path) -> dict:
    """One round of every measured command: name → (function of no arguments → seconds)."""
    out, tracked = folder / "out_command", folder / "out_track"
    bad = folder / "bad_structure.csv"
    bad.write_text("name,x,y,z\nP1,0,0,zero\n")
    process = [*_CLI, "process", *map(str, videos), "--out", str(out),
               "--corrections", str(corrections), "--jca", str(jca), "--quiet"]

    def fresh(path: Path, command: list[str]) -> float:
        shutil.rmtree(path, ignore_errors=True)
        return _seconds(command)

    return {
        "bare decode": lambda: _seconds(*([sys.executable, "-m", "benchmarks.bare_decode", str(v)] for v in videos)),
        "process": lambda: fresh(out, process),
        "process, cached": lambda: _seconds(process),
        "bare decode cam1": lambda: _seconds([sys.executable, "-m", "benchmarks.bare_decode", str(videos[0])]),
        "track cam1": lambda: fresh(tracked, [*_CLI, "track", str(videos[0]), "--out", str(tracked), "--quiet"]),
        "user's mistake": lambda: _seconds([*process, "--structure", str(bad)], expect=2),
    }


def measure(commands: dict, repeats: int) -> dict:
    """Each command's seconds over ``repeats`` alternating rounds: name → list."""
    times = {name: [] for name in commands}
    for _ in range(repeats):
        for name, run in commands.items():
            times[name].append(run())
    return times


def print_times(times: dict, filmed_s: float) -> None:
    """Median and spread of each command, and the ratios of medians the speed goals are set in."""
    median = {name: statistics.median(t) for name, t in times.items()}
    for name, t in times.items():
        print(f"{name:18s} median {median[name]:6.2f} s (min–max {min(t):.2f}–{max(t):.2f}, {len(t)} runs)")
    print(f"process / bare decode: {median['process'] / median['bare decode']:.2f}; "
          f"process, cached: {median['process, cached']:.2f} s; "
          f"track throughput / bare decode's (cam1): {median['bare decode cam1'] / median['track cam1']:.2f}; "
          f"process is {filmed_s / median['process']:.2f} x real time")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="full", choices=("full", "960x720", "small"), help="render size")
    parser.add_argument("--codec", default="MJPG", help="FFV1 (lossless) or MJPG")
    parser.add_argument("--seconds", type=float, default=2.0, help="motion length, s")
    parser.add_argument("--distortion", type=float, default=0.0, help="radial k1 of both cameras")
    parser.add_argument("--repeats", type=int, default=3, help="rounds of the measured commands")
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
    scene = standard_trial(args.size, motion_seconds=args.seconds, codec=args.codec, distortion=distortion)
    start = time.perf_counter()
    if (folder / "videos" / "truth.json").exists():  # --keep folder of an earlier run: reuse its render
        truth = load_truth(folder / "videos")
    else:
        truth = render_trial(scene, folder / "videos")
        print(f"rendered {args.codec} in {time.perf_counter() - start:.1f} s")
    corrections, jca_path = write_demo_inputs(folder, truth)
    # How long the videos last (frames over rate, the longest camera); the
    # pause between the calibration sequence and the motion is not filmed.
    filmed_s = max(len(c.frame_times) / c.rate_hz for c in truth.cameras)
    print(f"{args.size} {args.codec}, {args.seconds:g} s of motion, frames per camera "
          f"{[c.n_frames for c in truth.cameras]}, {filmed_s:.2f} s filmed per camera")

    times = measure(timed_commands(truth.video_paths, folder, corrections, jca_path), args.repeats)
    print_times(times, filmed_s)
    print(f"peak memory of one process: {resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024:.0f} MB")

    jca = read_jca_toml(jca_path)
    shutil.rmtree(folder / "out", ignore_errors=True)  # no cached scans: the whole run
    options = ProcessOptions(videos=tuple(truth.video_paths), out=folder / "out",
                             corrections=read_corrections(corrections), jca=jca, show_progress=False)
    start = time.perf_counter()
    result = run_process(options, TrialFolder(folder / "out"))
    stages = ", ".join(f"{s.name} {s.seconds:.2f}" for s in result.report.stages)
    print(f"process in this process: {time.perf_counter() - start:.2f} s (stages, s: {stages})")
    comparison = compare_with_truth(result, truth, options.structure, jca)
    print(f"3D RMS error inside the control volume: {comparison.rms_error:.4f} cm "
          f"(all samples {comparison.rms_error_all:.4f} cm)")
    print(f"coverage {100 * comparison.coverage:.2f} %, invented samples {comparison.invented}")
    print("angles RMS vs truth (deg): " + ", ".join(f"{k} {v:.3f}" for k, v in comparison.angle_rms_deg.items()))
    if args.keep is None:
        shutil.rmtree(folder)


if __name__ == "__main__":
    main()
