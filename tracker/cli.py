"""The ``cine3d`` command: parses arguments and calls the pipeline (:mod:`tracker.pipeline.commands`), nothing else.

    cine3d process VIDEO1 VIDEO2 [VIDEO ...] --out DIR [options]
    cine3d track VIDEO --out DIR [--structure S.csv] [--corrections C.csv]
    cine3d demo [--out DIR] [--size full|small] [--scene standard|realistic] [--seed N] [--cameras N]
    cine3d review DIR [--port N] [--no-browser] [--corrections FILE]
    cine3d batch TRIALS_DIR --out OUT_DIR [--scheduler local|ADDRESS] [--workers N] [process options]
    cine3d lens VIDEO --board SPEC --out LENS.json [--model pinhole|fisheye]
    cine3d --version

A user's mistake (a :class:`~solver.errors.Cine3dError`) prints one line
``cine3d: error: …`` on stderr and exits with status 2; ``--debug`` shows the
traceback too. Success exits 0; a batch in which any trial failed exits 1.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from solver.errors import Cine3dError

__all__ = ["main", "build_parser"]

log = logging.getLogger("cine3d")


# Options of ``process`` that make no sense for a whole batch: each trial
# has its own videos and output folder, and the batch decides the workers.
_NOT_FOR_BATCH = {"help", "videos", "out", "calibration_videos", "workers", "quiet", "verbose", "debug",
                  "lens", "rolling_shutter"}  # a lens file, a shutter belong to one camera of one trial


_ROLLING_HELP = ("a camera's rolling shutter: auto (its readout estimated from the timing panel) or its readout "
                 "in seconds, the first image row's exposure start to one row past the last's, 0 for a global "
                 "shutter (default: a global shutter; see docs/rolling-shutter.md)")


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked (the lookup costs a command's start)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from tracker.provenance import cine3d_version

        print(f"cine3d {cine3d_version()}")
        parser.exit()


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars or summary, errors only")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug messages too (no tracebacks)")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug messages")


def _count(text: str) -> int:
    """An integer ≥ 0 (``--workers``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of SPEC §3."""
    parser = argparse.ArgumentParser(
        prog="cine3d",
        description="Automated 3D motion analysis from ordinary, unsynchronized video.",
    )
    parser.add_argument("--version", action=_Version, help="print cine3d's version and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    process = commands.add_parser("process", help="videos of two or more cameras → 3D trajectories")
    process.add_argument("videos", nargs="+", type=Path, metavar="VIDEO", help="one video per camera")
    process.add_argument("-o", "--out", required=True, type=Path, metavar="DIR", help="output folder")
    process.add_argument("--structure", type=Path, metavar="STRUCTURE.csv",
                         help="calibration structure as name,x,y,z (default: the thesis's 12 points, cm)")
    process.add_argument("--calibration-videos", nargs="+", type=Path, metavar="CAL",
                         help="a separate calibration video per camera, in the same order")
    process.add_argument("--corrections", type=Path, metavar="CORRECTIONS.csv",
                         help="a person's corrections: camera,frame,target,u,v")
    process.add_argument("--time-step", type=float, metavar="S",
                         help="step of the common time base, s (default: the slowest camera's interval)")
    process.add_argument("--cutoff", type=float, metavar="HZ",
                         help="low-pass cutoff, Hz (default: Winter's residual analysis; 0: no filter)")
    process.add_argument("--jca", type=Path, metavar="JCA.toml", help="compute ankle angles (see docs/files.md)")
    process.add_argument("--time-matching", choices=("cubic", "linear"), default="cubic",
                         help="interpolation onto the common time base (linear is the thesis's TMAT01)")
    process.add_argument("--workers", type=_count, metavar="N",
                         help="worker processes to start (default: one per usable core beyond this one, "
                              "at most one per camera beyond the first; 0: everything in this process)")
    process.add_argument("--targets", type=int, metavar="N",
                         help="the number of markers filmed (default: the corrections file's first-frame rows, "
                              "else decided from the videos)")
    process.add_argument("--lens", action="append", metavar="CAMERA=LENS.json",
                         help="a camera's lens measured by cine3d lens (repeat per camera; see docs/lens.md)")
    process.add_argument("--rolling-shutter", action="append", metavar="CAMERA=auto|SECONDS",
                         help=_ROLLING_HELP + " (repeat per camera)")
    _common(process)

    track = commands.add_parser("track", help="one camera: timestamps.csv and tracks2d.csv")
    track.add_argument("video", type=Path, metavar="VIDEO", help="the camera's video")
    track.add_argument("-o", "--out", required=True, type=Path, metavar="DIR", help="output folder")
    track.add_argument("--structure", type=Path, metavar="STRUCTURE.csv",
                       help="calibration structure as name,x,y,z (default: the thesis's 12 points, cm)")
    track.add_argument("--corrections", type=Path, metavar="CORRECTIONS.csv",
                       help="a person's corrections: camera,frame,target,u,v")
    track.add_argument("--rolling-shutter", action="append", metavar="CAMERA=auto|SECONDS", help=_ROLLING_HELP)
    _common(track)

    demo = commands.add_parser("demo", help="render a synthetic trial and process it")
    demo.add_argument("-o", "--out", type=Path, default=Path("cine3d-demo"), metavar="DIR",
                      help="output folder (default: ./cine3d-demo)")
    demo.add_argument("--size", choices=("full", "small"), default="full",
                      help="full: 1280×1024 cameras; small: a quick 320×256 run")
    demo.add_argument("--scene", choices=("standard", "realistic"), default="standard",
                      help="standard: the idealized render; realistic: the same trial filmed in a lab room "
                           "(posters, clutter, limbs, flicker, noise, MJPEG quality 65)")
    demo.add_argument("--seed", type=int, default=0, metavar="N",
                      help="seed of the render (views, room, clutter, noise; default 0)")
    demo.add_argument("--cameras", type=int, default=2, metavar="N",
                      help="cameras filming the standard scene, 2 to 6, each at its own rate and phase (default 2)")
    _common(demo)

    review = commands.add_parser("review", help="a local page to look at a processed trial and fix it")
    review.add_argument("folder", type=Path, metavar="DIR", help="a cine3d process output folder")
    review.add_argument("--port", type=int, default=0, metavar="N", help="port on 127.0.0.1 (default: a free one)")
    review.add_argument("--no-browser", action="store_true", help="print the address only, do not open a browser")
    review.add_argument("--corrections", type=Path, metavar="FILE",
                        help="the corrections file to write (default: the run's own, else DIR/corrections.csv)")
    _common(review)
    _batch_parser(commands, process)
    _lens_parser(commands)
    return parser


def _lens_parser(commands) -> None:
    """``cine3d lens``: one camera's lens from a board video (docs/lens.md)."""
    lens = commands.add_parser("lens", help="one camera's lens from a video of a board waved in front of it")
    lens.add_argument("video", type=Path, metavar="VIDEO", help="the board video, filmed at the recording size")
    lens.add_argument("--board", required=True, metavar="SPEC",
                      help="checker:COLSxROWS:SQUARE_MM or charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT, squares "
                           "counted as printed (e.g. checker:9x7:25)")
    lens.add_argument("-o", "--out", required=True, type=Path, metavar="LENS.json", help="the lens file to write")
    lens.add_argument("--model", choices=("pinhole", "fisheye"), default="pinhole",
                      help="pinhole: k1, k2, p1, p2, k3 (default); fisheye: k1..k4, for lenses wider than ~120°")
    _common(lens)


def _batch_parser(commands, process: argparse.ArgumentParser) -> None:
    """``cine3d batch``: its own arguments, then every option of ``process`` that applies to each trial."""
    batch = commands.add_parser("batch", help="every trial folder under a folder → one output folder each",
                                description="Process every trial under TRIALS_DIR: each subfolder with two or "
                                            "more videos (or the trials listed in TRIALS_DIR/trials.toml). A "
                                            "trial's own corrections.csv, jca.toml or structure.csv wins over "
                                            "the option of the same kind. Exit status 0 when every trial "
                                            "succeeded, 1 when any failed, 2 for a usage error.")
    batch.add_argument("trials", type=Path, metavar="TRIALS_DIR",
                       help="folder of trial folders (each: two or more videos, optionally corrections.csv, "
                            "jca.toml, structure.csv)")
    batch.add_argument("-o", "--out", required=True, type=Path, metavar="OUT_DIR",
                       help="output folder: OUT_DIR/<trial>/, summary.csv and summary.txt")
    batch.add_argument("--scheduler", metavar="local|ADDRESS",
                       help="run on Dask (pip install 'cine3d[dask]'): 'local' starts a LocalCluster here, "
                            "ADDRESS (tcp://host:8786) connects to a running scheduler (default: a local pool)")
    batch.add_argument("--workers", type=_count, metavar="N",
                       help="trials at once (default: the usable cores; 0: one after the other in this process)")
    batch.add_argument("--force", action="store_true",
                       help="process every trial again, also those done before with the same inputs")
    for action in process._actions:  # the same option objects, so batch follows process's options
        if action.option_strings and action.dest not in _NOT_FOR_BATCH:
            batch._add_action(action)
    _common(batch)


def _run(args: argparse.Namespace) -> int:
    from tracker.pipeline import commands

    if args.command == "process":
        return commands.process_command(args)
    if args.command == "track":
        return commands.track_command(args)
    if args.command == "review":
        from tracker.review.run import serve_review

        return serve_review(args.folder, port=args.port, corrections=args.corrections, browser=not args.no_browser)
    if args.command == "batch":
        return commands.batch_command(args)
    if args.command == "lens":
        return commands.lens_command(args)
    return commands.demo_command(args)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cine3d`` console script."""
    args = build_parser().parse_args(argv)
    level = logging.DEBUG if args.debug or args.verbose else logging.ERROR if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr)
    try:
        return _run(args)
    except Cine3dError as error:
        if args.debug:
            log.exception("cine3d failed")
        print(f"cine3d: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cine3d: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
