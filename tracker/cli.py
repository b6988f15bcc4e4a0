"""The ``cine3d`` command: parses arguments and calls a stage, nothing else.

    cine3d process VIDEO1 VIDEO2 [VIDEO ...] --out DIR [options]
    cine3d track VIDEO --out DIR [--structure S.csv] [--corrections C.csv]
    cine3d demo [--out DIR] [--size full|small] [--scene standard|realistic] [--seed N]

A user's mistake (a :class:`~solver.errors.Cine3dError`) prints one line
``cine3d: error: …`` on stderr and exits with status 2; ``--debug`` shows the
traceback too. Success exits 0.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from solver.errors import Cine3dError

__all__ = ["main", "build_parser"]

log = logging.getLogger("cine3d")


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true", help="no progress bars or summary, errors only")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug messages")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of SPEC §3."""
    parser = argparse.ArgumentParser(
        prog="cine3d",
        description="Automated 3D motion analysis from ordinary, unsynchronized video.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    process = commands.add_parser("process", help="videos of two or more cameras → 3D trajectories")
    process.add_argument("videos", nargs="+", type=Path, metavar="VIDEO", help="one video per camera")
    process.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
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
    process.add_argument("--targets", type=int, metavar="N",
                         help="the number of markers filmed (default: the corrections file's first-frame rows, "
                              "else decided from the videos)")
    _common(process)

    track = commands.add_parser("track", help="one camera: timestamps.csv and tracks2d.csv")
    track.add_argument("video", type=Path, metavar="VIDEO")
    track.add_argument("--out", required=True, type=Path, metavar="DIR")
    track.add_argument("--structure", type=Path, metavar="STRUCTURE.csv")
    track.add_argument("--corrections", type=Path, metavar="CORRECTIONS.csv")
    _common(track)

    demo = commands.add_parser("demo", help="render a synthetic trial and process it")
    demo.add_argument("--out", type=Path, default=Path("cine3d-demo"), metavar="DIR",
                      help="output folder (default: ./cine3d-demo)")
    demo.add_argument("--size", choices=("full", "small"), default="full",
                      help="full: 1280×1024 cameras; small: a quick 320×256 run")
    demo.add_argument("--scene", choices=("standard", "realistic"), default="standard",
                      help="standard: the idealized render; realistic: the same trial filmed in a lab room "
                           "(posters, clutter, limbs, flicker, noise, MJPEG quality 65)")
    demo.add_argument("--seed", type=int, default=0, metavar="N",
                      help="seed of the render (views, room, clutter, noise; default 0)")
    _common(demo)
    return parser


def _run(args: argparse.Namespace) -> int:
    from tracker.stages import commands

    if args.command == "process":
        return commands.process_command(args)
    if args.command == "track":
        return commands.track_command(args)
    return commands.demo_command(args)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cine3d`` console script."""
    args = build_parser().parse_args(argv)
    level = logging.DEBUG if args.debug else logging.ERROR if args.quiet else logging.INFO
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
