"""N cameras end to end: speed per camera against two cameras, and a wrong blob found through the renderer.

    python -m benchmarks.bench_ncams [--size small] [--seconds 1] [--cameras 4] [--frames 20] [--repeat 2]

(a) Renders :func:`tracker.render.multi_camera_trial` with ``--cameras``
cameras; its cameras 1 and 2 are the standard two-camera trial of the same
size and length. ``cine3d process`` (``run_process``, the demo's naming
corrections, a fresh output folder each time) runs alternately on the first
two videos and on all of them, ``--repeat`` times each, in one run. Frames
per second per camera = frames of all processed videos / (cameras × wall
seconds), the best of the repeats; goal: N cameras ≥ 0.5 × two cameras
(the work grows with the cameras and the machine's cores do not). The 3D RMS
error against the truth is printed for both.

(b) The same trial with camera 3 shown a wrong blob for target ``B`` in
``--frames`` consecutive motion frames (:class:`tracker.render.Decoy`: the
spot drawn ``--offset`` px away, where the tracker follows it), rendered and
processed end to end. Scored as :func:`benchmarks.bench_outliers.score_wrong_blob`
scores its coordinate-level swap: camera 3's ray of B dropped in those frames'
samples (goal ≥ 95 %), 3D RMS there against the clean samples (goal ≤ 1.5 ×),
clean samples with any ray dropped (goal ≤ 1 %).
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_outliers import score_wrong_blob


def processed(truth, videos, folder: Path, corrections: Path):
    """(result, options, wall seconds) of ``run_process`` on ``videos`` into a fresh ``folder``."""
    from tracker.corrections import read_corrections
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    shutil.rmtree(folder, ignore_errors=True)  # no cached scans: the whole run
    options = ProcessOptions(videos=tuple(videos), out=folder, corrections=read_corrections(corrections),
                             show_progress=False)
    start = time.perf_counter()
    result = run_process(options, TrialFolder(folder))
    return result, options, time.perf_counter() - start


def speed(args, folder: Path) -> None:
    """Part (a): frames/s per camera, N cameras against the first two, alternately in one run."""
    from tracker.render import multi_camera_trial, render_trial
    from tracker.pipeline.demo import compare_with_truth, write_demo_inputs

    scene = multi_camera_trial(args.cameras, args.size, motion_seconds=args.seconds, codec="MJPG")
    truth = render_trial(scene, folder / "videos")
    corrections, _ = write_demo_inputs(folder, truth)
    frames = [c.n_frames for c in truth.cameras]
    best = {}
    for _ in range(args.repeat):
        for count in (2, args.cameras):
            result, options, seconds = processed(truth, truth.video_paths[:count], folder / f"out{count}", corrections)
            rate = sum(frames[:count]) / count / seconds
            if rate > best.get(count, (0.0,))[0]:
                rms = compare_with_truth(result, truth, options.structure).rms_error
                best[count] = (rate, seconds, rms)
    print(f"(a) {args.size}, {args.seconds:g} s of motion, frames per camera {frames}, best of {args.repeat}")
    for count, (rate, seconds, rms) in best.items():
        print(f"    {count} cameras: {seconds:.2f} s = {rate:.1f} frames/s per camera; 3D RMS {rms:.4f} cm")
    print(f"    ratio {args.cameras} / 2 cameras, frames/s per camera: {best[args.cameras][0] / best[2][0]:.2f} (goal >= 0.5)")


def wrong_blob(args, folder: Path) -> dict:
    """Part (b): camera 3 shown a decoy for B in ``args.frames`` frames, rendered and processed end to end."""
    from tracker.render import Decoy, multi_camera_trial, render_trial
    from tracker.pipeline.demo import write_demo_inputs
    from tracker.stages.naming import rename_tracks

    scene = multi_camera_trial(args.cameras, args.size, motion_seconds=args.seconds, codec="MJPG", seed=6)
    cam = 2
    camera = scene.cameras[cam]
    first = camera.motion_frames // 3
    t0 = camera.motion_start_s + first / camera.rate_hz
    t1 = t0 + (args.frames - 1) / camera.rate_hz
    half = 0.25 / camera.rate_hz  # the span holds exactly those frames' mid-exposure times
    decoy = Decoy("B", t0 - half, t1 + half, tuple(args.offset))
    cameras = list(scene.cameras)
    cameras[cam] = dataclasses.replace(camera, decoys=(decoy,))
    truth = render_trial(dataclasses.replace(scene, cameras=tuple(cameras)), folder / "videos_decoy")
    corrections, _ = write_demo_inputs(folder, truth)
    result, options, _ = processed(truth, truth.video_paths, folder / "out_decoy", corrections)
    named = [rename_tracks(r.tracks, result.naming.mapping[i]) for i, r in enumerate(result.camera_results)]
    tracks = named[cam]
    held = (tracks.target == "B") & (tracks.time >= t0 - half) & (tracks.time <= t1 + half)
    print(f"(b) {camera.name}'s track of B in the {args.frames} decoy frames: "
          + ", ".join(f"{s} {int((tracks.source[held] == s).sum())}" for s in np.unique(tracks.source[held])))
    return score_wrong_blob(result.points, truth, result, named, options, cam, "B", (t0, t1),
                            f"    {len(result.cameras)} cameras, {args.size}; {camera.name} shown a blob "
                            f"{tuple(args.offset)} px off B in {args.frames} frames")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("small", "full"), default="small")
    parser.add_argument("--seconds", type=float, default=1.0, help="motion length, s")
    parser.add_argument("--cameras", type=int, default=4, help="cameras of the N-camera trial (3-6)")
    parser.add_argument("--frames", type=int, default=20, help="frames of camera 3 with the wrong blob")
    parser.add_argument("--offset", type=float, nargs=2, default=(2.0, -1.5), metavar=("DU", "DV"),
                        help="where the wrong blob is, from B, px")
    parser.add_argument("--repeat", type=int, default=2, help="runs of each camera count in (a)")
    parser.add_argument("--part", choices=("a", "b", "both"), default="both")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="cine3d-ncams-") as tmp:
        if args.part in ("a", "both"):
            speed(args, Path(tmp))
        if args.part in ("b", "both"):
            wrong_blob(args, Path(tmp))


if __name__ == "__main__":
    main()
