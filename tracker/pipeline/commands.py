"""The command line's commands, from parsed arguments to the pipeline.

Each function reads and checks every option and user file first
(:mod:`tracker.pipeline.inputs`: a mistake is one line within a fraction of a
second, no worker started, no output folder made), then starts the workers,
turns the values into typed options, runs the pipeline, prints a short
summary unless ``--quiet``, and returns the exit status.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import signal
import threading
from pathlib import Path

from tracker.pipeline.inputs import (
    UserFiles,
    camera_names,
    check_numbers,
    check_targets,
    check_time_step,
    check_videos,
    read_lens_files,
    read_rolling_shutter,
    read_user_files,
    show_progress,
)
from tracker.pipeline.pool import camera_pool

__all__ = [
    "process_command",
    "track_command",
    "demo_command",
    "batch_command",
    "lens_command",
    "read_process_inputs",
]


def read_process_inputs(args: argparse.Namespace) -> UserFiles:
    """Every option and user file of ``process`` read and checked, cheapest first, before any worker starts.

    The numbers, the structure, corrections and JCA files, ``--targets``,
    the videos (their count, names and containers), ``--time-step``
    against the videos' length, the lens files and last ``--rolling-shutter``.

    Raises
    ------
    Cine3dError
        The first mistake found, in one line.
    """
    check_numbers(args.cutoff, args.time_step)
    files = read_user_files(args.structure, args.corrections, args.jca)
    check_targets(getattr(args, "targets", None))
    calibration = tuple(args.calibration_videos) if args.calibration_videos else None
    check_videos(tuple(args.videos), calibration, files.corrections)
    check_time_step(args.time_step, args.videos)
    return dataclasses.replace(files, lenses=read_lens_files(getattr(args, "lens", None), args.videos),
                               rolling_shutter=read_rolling_shutter(getattr(args, "rolling_shutter", None),
                                                                    args.videos))


def _terminated(number, frame) -> None:
    raise KeyboardInterrupt(f"signal {number}")


def stops_cleanly(command):
    """Run ``command`` with SIGTERM acting like Ctrl-C, so an ended run cleans up as an interrupted one.

    Python's default for SIGTERM ends the process on the spot; as an
    exception it lets the output folder discard the unfinished set and the
    workers be stopped (see :mod:`tracker.formats.output_set`).
    """
    @functools.wraps(command)
    def run(args: argparse.Namespace) -> int:
        if threading.current_thread() is not threading.main_thread():
            return command(args)
        previous = signal.signal(signal.SIGTERM, _terminated)
        try:
            return command(args)
        finally:
            signal.signal(signal.SIGTERM, previous)

    return run


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text)


@stops_cleanly
def process_command(args: argparse.Namespace) -> int:
    """``cine3d process``."""
    files = read_process_inputs(args)  # a run refused here starts no worker and leaves no output folder
    from tracker.trial import TrialFolder

    trial = TrialFolder(args.out)  # an --out that cannot be written is refused before any worker starts
    if all(trial.has_tracks_cache(name) for name in camera_names(args.videos)):
        # Perhaps a re-run with nothing to scan or track: the run looks, and starts workers only if needed.
        from tracker.pipeline.options import load_options
        from tracker.pipeline.process import run_process

        options = load_options(args, files)
        result = run_process(options, trial)
    else:  # the workers start now and import the cameras' work while this process imports the pipeline
        with camera_pool(len(args.videos), args.workers) as pool:
            from tracker.pipeline.options import load_options
            from tracker.pipeline.process import run_process

            options = load_options(args, files)
            result = run_process(options, trial, pool=pool)
    _say(args, summary(result, options.out))
    return 0


@stops_cleanly
def track_command(args: argparse.Namespace) -> int:
    """``cine3d track``: one camera's timestamps.csv and tracks2d.csv."""
    files = read_user_files(args.structure, args.corrections)
    check_videos((Path(args.video),), None, files.corrections, at_least=1)  # before the output folder is made
    shutter = read_rolling_shutter(getattr(args, "rolling_shutter", None), (Path(args.video),))
    from tracker.pipeline.track import TrackOptions, run_track
    from tracker.trial import TrialFolder

    options = TrackOptions(video=Path(args.video), structure=files.structure, corrections=files.corrections,
                           show_progress=show_progress(args), structure_path=files.structure_path,
                           rolling_shutter=shutter)
    result = run_track(options, TrialFolder(args.out))
    _say(args, f"{result.camera}: {len(result.motion_frames)} motion frames tracked, "
               f"{len(set(result.tracks.target))} targets; control points "
               f"{result.identification.rms:.2f} px RMS. Wrote {args.out}/timestamps.csv and tracks2d.csv")
    return 0


@stops_cleanly
def demo_command(args: argparse.Namespace) -> int:
    """``cine3d demo``: render the standard (or the realistic) trial and process it."""
    from tracker.pipeline.demo import DemoOptions, run_demo

    report = run_demo(DemoOptions(out=Path(args.out), size=args.size, scene=args.scene, seed=args.seed,
                                  show_progress=show_progress(args), cameras=args.cameras))
    _say(args, report)
    return 0


@stops_cleanly
def batch_command(args: argparse.Namespace) -> int:
    """``cine3d batch``: every trial under TRIALS_DIR; 0 when all succeeded, 1 when any failed."""
    from tracker.batch import run_batch

    outcome = run_batch(args, show_progress=show_progress(args))
    _say(args, outcome.text)
    return 0 if outcome.all_ok else 1


def summary(result, out: Path) -> str:
    """A few lines for the terminal: what came out and where."""
    lines = [f"cine3d: processed {len(result.cameras)} cameras ({', '.join(result.cameras)})"]
    for name, camera in zip(result.cameras, result.dlt):
        lines.append(f"  {name}: calibrated, control points {camera.rms:.2f} px RMS")
    if result.points is not None:
        p = result.points
        lines.append(f"  {len(p.names)} targets, {len(p.times)} samples at {p.rate_hz:.1f} Hz")
    if result.warnings:
        lines.append(f"  {len(result.warnings)} warning(s): see {out / 'report.txt'}")
    lines.append(f"  outputs in {out}")
    return "\n".join(lines)


def lens_command(args: argparse.Namespace) -> int:
    """``cine3d lens``: one camera's LENS.json from a board video (:func:`tracker.pipeline.lens.run_lens`)."""
    from tracker.pipeline.lens import run_lens

    found = run_lens(args.video, args.board, args.model, args.out)
    terms = ", ".join(f"{k} {v:.4g}" for k, v in found.lens.named_terms.items())
    _say(args, f"{args.video}: {found.lens.model} lens, f {found.lens.fx:.1f} × {found.lens.fy:.1f} px, {terms}; "
               f"{found.rms_px:.3f} px RMS over {len(found.frames_used)} views (board found in {found.frames_found} "
               f"of {found.frames_searched} frames looked at). Wrote {args.out}")
    return 0
