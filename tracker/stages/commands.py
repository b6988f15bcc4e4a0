"""The command line's commands, from parsed arguments to stage calls.

Each function turns ``argparse`` values into typed options (reading the
user's structure, corrections and JCA files, which is where their errors are
reported), calls the stage, prints a short summary unless ``--quiet``, and
returns the exit status.
"""

from __future__ import annotations

import argparse
import functools
import signal
import sys
import threading
from pathlib import Path

from solver.structure import THESIS_STRUCTURE
from tracker.errors import ConfigError

__all__ = ["process_command", "track_command", "demo_command", "batch_command", "load_options", "show_progress"]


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


def load_options(args: argparse.Namespace):
    """``ProcessOptions`` from the ``process`` command's arguments."""
    from tracker.stages.process import ProcessOptions
    from tracker.stages.reconstruct import ReconstructParams

    try:
        reconstruct = ReconstructParams(
            time_step_s=args.time_step, cutoff_hz=args.cutoff, method=args.time_matching
        )
    except ValueError as error:
        raise ConfigError(str(error)) from None
    structure = _structure(args.structure)
    return ProcessOptions(
        videos=tuple(args.videos),
        out=args.out,
        structure=structure,
        calibration_videos=tuple(args.calibration_videos) if args.calibration_videos else None,
        corrections=_corrections(args.corrections),
        jca=_jca(args.jca, structure.unit),
        reconstruct=reconstruct,
        show_progress=show_progress(args),
        workers=getattr(args, "workers", None),
        structure_path=args.structure,
    )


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

    result = run_track(
        Path(args.video),
        TrialFolder(args.out),
        structure=_structure(args.structure),
        corrections=_corrections(args.corrections),
        show_progress=show_progress(args),
        structure_path=args.structure,
    )
    _say(args, f"{result.camera}: {len(result.motion_frames)} motion frames tracked, "
               f"{len(set(result.tracks.target))} targets; control points "
               f"{result.identification.rms:.2f} px RMS. Wrote {args.out}/timestamps.csv and tracks2d.csv")
    return 0


@stops_cleanly
def demo_command(args: argparse.Namespace) -> int:
    """``cine3d demo``: render the standard trial and process it."""
    from tracker.stages.demo import run_demo

    report = run_demo(Path(args.out), size=args.size, show_progress=show_progress(args))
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
