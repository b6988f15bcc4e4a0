"""The command line's three commands, from parsed arguments to stage calls.

Each function turns ``argparse`` values into typed options (reading the
user's structure, corrections and JCA files, which is where their errors are
reported), calls the stage, prints a short summary unless ``--quiet``, and
returns the exit status.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from solver.structure import THESIS_STRUCTURE
from tracker.errors import ConfigError

__all__ = ["process_command", "track_command", "demo_command", "load_options"]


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
    from tracker.stages.naming import NamingParams
    from tracker.stages.process import ProcessOptions
    from tracker.stages.reconstruct import ReconstructParams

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
        show_progress=not args.quiet,
    )


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text)


def process_command(args: argparse.Namespace) -> int:
    """``cine3d process``."""
    from tracker.stages.workers import spare_cores, worker_pool

    # The workers start first and import the pipeline while this process does.
    with worker_pool(spare_cores(len(args.videos))) as pool:
        from tracker.stages.process import run_process
        from tracker.trial import TrialFolder

        options = load_options(args)
        result = run_process(options, TrialFolder(options.out), pool=pool)
    _say(args, summary(result, options.out))
    return 0


def track_command(args: argparse.Namespace) -> int:
    """``cine3d track``: one camera's timestamps.csv and tracks2d.csv."""
    from tracker.stages.single import run_track
    from tracker.trial import TrialFolder

    result = run_track(
        Path(args.video),
        TrialFolder(args.out),
        structure=_structure(args.structure),
        corrections=_corrections(args.corrections),
        show_progress=not args.quiet,
    )
    _say(args, f"{result.camera}: {len(result.motion_frames)} motion frames tracked, "
               f"{len(set(result.tracks.target))} targets; control points "
               f"{result.identification.rms:.2f} px RMS. Wrote {args.out}/timestamps.csv and tracks2d.csv")
    return 0


def demo_command(args: argparse.Namespace) -> int:
    """``cine3d demo``: render the standard (or the realistic) trial and process it."""
    from tracker.stages.demo import run_demo

    report = run_demo(Path(args.out), size=args.size, show_progress=not args.quiet, scene=args.scene, seed=args.seed)
    _say(args, report)
    return 0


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
