"""Rolling shutters end to end: frames timed, the reference row's time error, 3D RMS against a global shutter.

    python -m benchmarks.bench_rolling [--size small] [--seconds 1] [--readout 0.8] [--seed 0]

Renders the standard trial (:func:`tracker.render.standard_trial`, two
cameras, the standard motion) three times, the same motion and seed each
time: camera 1 with a rolling shutter of ``--readout`` frame intervals,
both cameras rolling, and both global. Each is processed end to end
(``run_process``, the demo's naming corrections): without
``--rolling-shutter`` (every camera global), and the rolling trials again
with ``--rolling-shutter CAMERA=auto`` on their rolling cameras and with
their true readout given. Printed per run and camera: frames timed of the
video's frames (goal: all), the reference (middle) row's time error against
the render's truth (RMS and largest, ms; goal ≤ 0.1 ms), the readout
estimated and used; per run the 3D RMS error against the truth and its
ratio to the global-shutter trial's (goal ≤ 1.5×). A run the pipeline
refuses prints its one-line error.

``--true-times`` replaces the timing-light reader's timelines by the
render's truth (frame times of the reference row, the true readout as the
"estimate"; everything in this process, ``--workers 0``): the 3D figures
then measure the detections' row timing alone.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _true_timeline(camera):
    """A camera's timeline as the render made it: one segment, every frame read, the true readout."""
    from tracker.artefacts import SegmentFit, Timeline

    n = len(camera.frame_times)
    fit = SegmentFit(0, 0, n - 1, camera.rate_hz, float(camera.frame_times[0]), 0.0, 0.0, n, 0, 0,
                     camera.exposure_s)
    return Timeline(time=np.asarray(camera.frame_times, float), confidence=np.ones(n), segment=np.zeros(n, int),
                    flag=np.full(n, ""), slot=np.arange(n), reading=np.asarray(camera.frame_times, float),
                    residual_ms=np.zeros(n), segments=(fit,), exposure_s=camera.exposure_s,
                    readout_s=camera.readout_s, image_height=camera.height)  # the readout as an ideal estimate


def _use_true_times(truth) -> None:
    """The scans' timelines from the truth instead of the timing-light reader (``--true-times``).

    As the reader would give them: no readout for a global request, the
    true one as the estimate for ``auto``, the one given for a number.
    """
    import dataclasses

    import tracker.scan

    by_path = {str(Path(path)): _true_timeline(camera) for path, camera in zip(truth.video_paths, truth.cameras)}

    def build(lights, path, readout_s):
        timeline = by_path[str(Path(path))]
        if readout_s == 0.0:
            return dataclasses.replace(timeline, readout_s=0.0)
        if readout_s is None:
            return dataclasses.replace(timeline, readout_source="estimated")
        return dataclasses.replace(timeline, readout_s=readout_s, readout_source="given")

    tracker.scan._build_timeline = build


def _process(videos, folder: Path, corrections: Path, rolling_shutter=(), workers=None):
    """(result, options, seconds) of ``run_process`` into a fresh ``folder``."""
    from tracker.corrections import read_corrections
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    shutil.rmtree(folder, ignore_errors=True)
    options = ProcessOptions(videos=tuple(videos), out=folder, corrections=read_corrections(corrections),
                             show_progress=False, rolling_shutter=tuple(rolling_shutter), workers=workers)
    start = time.perf_counter()
    result = run_process(options, TrialFolder(folder))
    return result, options, time.perf_counter() - start


def _timing(result, truth) -> list[str]:
    """Per camera: frames timed, the reference row's time error, the readout estimated and used."""
    lines = []
    for camera, made, shutter in zip(result.camera_results, truth.cameras, result.shutters):
        timeline = camera.motion.timeline
        timed = np.isfinite(timeline.time)
        error_ms = (timeline.time - made.frame_times)[timed] * 1e3
        rms = float(np.sqrt(np.mean(error_ms**2))) if timed.any() else float("nan")
        largest = float(np.max(np.abs(error_ms))) if timed.any() else float("nan")
        lines.append(
            f"      {camera.camera}: {int(timed.sum())} of {len(timed)} frames timed; reference row's time error "
            f"RMS {rms:.4f} ms, largest {largest:.4f} ms; readout true {made.readout_s * 1e3:.3f} ms, "
            f"the lights' {float(timeline.readout_s) * 1e3:.3f} ms, used {shutter.readout_s * 1e3:.3f} ms "
            f"({'rolling' if shutter.rolling else 'global'}, {shutter.source})")
    return lines


def _render(args, readouts, folder: Path):
    """(truth, corrections) of the standard trial with per-camera readouts (frame intervals)."""
    from tracker.pipeline.demo import write_demo_inputs
    from tracker.render import render_trial, standard_trial

    scene = standard_trial(args.size, motion_seconds=args.seconds, codec="MJPG", seed=args.seed,
                           readout_frames=readouts)
    truth = render_trial(scene, folder / "videos")
    corrections, _ = write_demo_inputs(folder, truth)
    return truth, corrections


def _runs(args, readouts):
    """The ``--rolling-shutter`` values each rolling trial is processed with: (label, per-camera values)."""
    rolling = [i for i, r in enumerate(readouts) if r > 0]
    runs = [("no option (global)", ())]
    if rolling:
        runs.append(("auto", tuple("auto" if i in rolling else None for i in range(len(readouts)))))
        runs.append(("given", tuple(readouts[i] / args.rates[i] if i in rolling else None
                                    for i in range(len(readouts)))))
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("small", "full"), default="small")
    parser.add_argument("--seconds", type=float, default=1.0, help="motion length, s")
    parser.add_argument("--readout", type=float, default=0.8, help="rolling cameras' readout, frame intervals")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--true-times", action="store_true",
                        help="the render's frame times and readout instead of the timing-light reader's")
    args = parser.parse_args()
    from solver.errors import Cine3dError
    from tracker.pipeline.demo import compare_with_truth
    from tracker.render import standard_trial

    args.rates = [c.rate_hz for c in standard_trial(args.size).cameras]
    trials = [("global shutters", (0.0, 0.0)), ("camera 1 rolling", (args.readout, 0.0)),
              ("both rolling", (args.readout, args.readout))]
    print(f"{args.size}, {args.seconds:g} s of motion, seed {args.seed}, readout {args.readout:g} frame intervals"
          + (", the render's true times" if args.true_times else ""))
    reference = None
    with tempfile.TemporaryDirectory(prefix="cine3d-rolling-") as tmp:
        for label, readouts in trials:
            folder = Path(tmp) / label.replace(" ", "-")
            truth, corrections = _render(args, readouts, folder)
            if args.true_times:
                _use_true_times(truth)
            for run, values in _runs(args, readouts):
                try:
                    result, options, seconds = _process(truth.video_paths, folder / "out", corrections, values,
                                                        workers=0 if args.true_times else None)
                except Cine3dError as error:
                    print(f"  {label}, {run}: refused: {error}")
                    continue
                comparison = compare_with_truth(result, truth, options.structure)
                reference = comparison.rms_error if reference is None else reference
                print(f"  {label}, {run}: 3D RMS {comparison.rms_error:.4f} cm = "
                      f"{comparison.rms_error / reference:.2f} × global (goal <= 1.5); coverage "
                      f"{comparison.coverage:.3f}, invented {comparison.invented}; {seconds:.1f} s")
                for line in _timing(result, truth):
                    print(line)


if __name__ == "__main__":
    main()
