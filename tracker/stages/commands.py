"""The command line's commands, from parsed arguments to stage calls.

Each function turns ``argparse`` values into typed options (reading the
user's structure, corrections and JCA files, which is where their errors are
reported), calls the stage, prints a short summary unless ``--quiet``, and
returns the exit status.
"""

from __future__ import annotations

import argparse
import functools
import math
import signal
import sys
import threading
from pathlib import Path

from solver.structure import THESIS_STRUCTURE
from tracker.errors import ConfigError

__all__ = ["process_command", "track_command", "demo_command", "batch_command", "lens_command", "load_options",
           "show_progress"]


def _structure(path: Path | None):
    if path is None:
        return THESIS_STRUCTURE
    from tracker.formats.structure_csv import read_structure_csv

    return read_structure_csv(path)


def _corrections(path: Path | None):
    if path is None:
        return None
    from tracker.corrections import read_corrections

    return read_corrections(path)


def _jca(path: Path | None, unit: str):
    if path is None:
        return None
    from tracker.formats.jca_toml import read_jca_toml

    return read_jca_toml(path, length_unit=unit)


MAX_TIME_BASE_SAMPLES = 1_000_000
"""Most samples of the common time base a ``--time-step`` may ask for.

A sample costs about a kilobyte per target through time matching and
intersection, so a million samples of a few targets already need
gigabytes; at 1000 samples/s it is a trial of 17 minutes.
"""


def _check_cutoff(cutoff: float | None) -> None:
    if cutoff is not None and not (math.isfinite(cutoff) and cutoff >= 0):
        raise ConfigError(f"--cutoff {cutoff}: give a finite frequency in Hz, > 0, or 0 for no filtering")


def _longest_video_s(videos) -> float:
    """The longest video's duration by its container, s (0 when no container says)."""
    from tracker.video import VideoReader

    longest = 0.0
    for video in videos:
        with VideoReader(video) as reader:
            info = reader.info
        if info.fps_hint > 0 and info.frame_count_hint > 0:
            longest = max(longest, info.frame_count_hint / info.fps_hint)
    return longest


def _check_time_step(step: float | None, videos) -> None:
    """Refuse a ``--time-step`` that is not a finite positive step within the trial, or needs too much memory."""
    if step is None:
        return
    if not (math.isfinite(step) and step > 0):
        raise ConfigError(f"--time-step {step}: give a finite step in seconds, > 0 (e.g. 0.01)")
    longest = _longest_video_s(videos)
    if longest > 0 and step >= longest:
        raise ConfigError(
            f"--time-step {step:g} s is as long as the trial or longer (the longest video lasts {longest:.3g} s); "
            "give a step shorter than the trial, such as the frame interval"
        )
    if longest / step > MAX_TIME_BASE_SAMPLES:
        raise ConfigError(
            f"--time-step {step:g} s would make a time base of {longest / step:,.0f} samples over "
            f"{longest:.3g} s, needing gigabytes of memory; give a step of at least "
            f"{longest / MAX_TIME_BASE_SAMPLES:.2g} s"
        )


def check_numbers(args: argparse.Namespace) -> None:
    """The ``process`` command's numeric options, checked before anything starts."""
    _check_cutoff(args.cutoff)
    _check_time_step(args.time_step, args.videos)


def load_options(args: argparse.Namespace):
    """``ProcessOptions`` from the ``process`` command's arguments, each checked before any work."""
    from tracker.stages.naming import NamingParams
    from tracker.stages.process import ProcessOptions
    from tracker.stages.reconstruct import ReconstructParams

    check_numbers(args)
    try:
        reconstruct = ReconstructParams(
            time_step_s=args.time_step, cutoff_hz=args.cutoff, method=args.time_matching
        )
    except ValueError as error:
        raise ConfigError(str(error)) from None
    structure = _structure(args.structure)
    targets = getattr(args, "targets", None)
    if targets is not None and targets < 1:
        raise ConfigError(f"--targets is {targets}; give the number of markers filmed (1 or more)")
    return ProcessOptions(
        videos=tuple(args.videos),
        out=args.out,
        structure=structure,
        calibration_videos=tuple(args.calibration_videos) if args.calibration_videos else None,
        corrections=_corrections(args.corrections),
        jca=_jca(args.jca, structure.unit),
        reconstruct=reconstruct,
        naming=NamingParams(targets=targets),
        show_progress=show_progress(args),
        workers=getattr(args, "workers", None),
        structure_path=args.structure,
        lenses=_lenses(args),
    )


def _lenses(args: argparse.Namespace) -> tuple:
    """``--lens CAMERA=LENS.json`` values read and checked against the run (:mod:`tracker.stages.lenses`)."""
    if not getattr(args, "lens", None):
        return ()
    from tracker.stages.lenses import read_lenses
    from tracker.stages.process import camera_names, frame_size

    return read_lenses(args.lens, camera_names(args.videos), [frame_size(v) for v in args.videos])


def show_progress(args: argparse.Namespace) -> bool:
    """Progress bars only on a terminal and without ``--quiet``: a log file gets plain log lines."""
    return not args.quiet and sys.stderr.isatty()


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
    from tracker.stages.workers import spare_cores, worker_pool

    check_numbers(args)
    # The workers start first and import the pipeline while this process does.
    with worker_pool(spare_cores(len(args.videos), args.workers)) as pool:
        from tracker.stages.process import check_inputs, run_process
        from tracker.trial import TrialFolder

        options = load_options(args)
        check_inputs(options)  # a run refused here leaves no output folder behind
        result = run_process(options, TrialFolder(options.out), pool=pool)
    _say(args, summary(result, options.out))
    return 0


@stops_cleanly
def track_command(args: argparse.Namespace) -> int:
    """``cine3d track``: one camera's timestamps.csv and tracks2d.csv."""
    from tracker.stages.single import run_track
    from tracker.trial import TrialFolder
    from tracker.video import VideoReader

    structure, corrections = _structure(args.structure), _corrections(args.corrections)
    VideoReader(args.video).close()  # a video that cannot be opened leaves no output folder behind
    result = run_track(
        Path(args.video),
        TrialFolder(args.out),
        structure=structure,
        corrections=corrections,
        show_progress=show_progress(args),
        structure_path=args.structure,
    )
    _say(args, f"{result.camera}: {len(result.motion_frames)} motion frames tracked, "
               f"{len(set(result.tracks.target))} targets; control points "
               f"{result.identification.rms:.2f} px RMS. Wrote {args.out}/timestamps.csv and tracks2d.csv")
    return 0


@stops_cleanly
def demo_command(args: argparse.Namespace) -> int:
    """``cine3d demo``: render the standard (or the realistic) trial and process it."""
    from tracker.stages.demo import run_demo

    report = run_demo(Path(args.out), size=args.size, show_progress=show_progress(args), scene=args.scene,
                      seed=args.seed)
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
    """``cine3d lens``: one camera's LENS.json from a board video (:func:`tracker.stages.lenses.run_lens`)."""
    from tracker.stages.lenses import run_lens

    found = run_lens(args.video, args.board, args.model, args.out)
    terms = ", ".join(f"{k} {v:.4g}" for k, v in found.lens.named_terms.items())
    _say(args, f"{args.video}: {found.lens.model} lens, f {found.lens.fx:.1f} × {found.lens.fy:.1f} px, {terms}; "
               f"{found.rms_px:.3f} px RMS over {len(found.frames_used)} views (board found in {found.frames_found} "
               f"of {found.frames_searched} frames looked at). Wrote {args.out}")
    return 0
