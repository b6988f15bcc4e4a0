"""CPU cost of one camera's work after its scan: identification and tracking, from the cached scans.

    python -m benchmarks.bench_camera DIR/stages/cam1.scan.npz [...] [--repeats 3]

Run from the repository's root, on the scans a ``process`` or ``track`` run
cached (``DIR/stages/<camera>.scan.npz``, e.g. the ``out_command`` folder
of ``python -m benchmarks.bench_process --keep DIR``). Per scan, as
``process`` and ``track`` do (:func:`tracker.camera.identify_camera`, then
:func:`tracker.camera.track_camera` with the default structure and
options, no corrections): the CPU time of each (``time.process_time``, the
least of ``--repeats`` runs, in ms) and of the parts of tracking — ``link``
(both passes when the room's recurring spots are taken out),
``split_tracks``, ``verdicts`` and ``filter_tracks`` — with the number of
motion frames and of the targets kept.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from pathlib import Path

_PARTS = ("link", "split_tracks", "verdicts", "filter_tracks")


@contextlib.contextmanager
def _timed(module, names, spent: dict):
    """Within the block, each function ``names`` of ``module`` adds its CPU seconds to ``spent[name]``."""
    originals = {name: getattr(module, name) for name in names}

    def timer(name, fn):
        def timed(*args, **kwargs):
            start = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] = spent.get(name, 0.0) + time.process_time() - start
        return timed

    for name, fn in originals.items():
        setattr(module, name, timer(name, fn))
    try:
        yield
    finally:
        for name, fn in originals.items():
            setattr(module, name, fn)


def measure(path: Path, repeats: int) -> tuple[dict, int, int]:
    """Least CPU ms over ``repeats`` runs of each step, frames tracked and targets kept."""
    import tracker.camera as camera
    from tracker.camera import TrackParams, identify_camera, track_camera
    from tracker.formats.scan_npz import _read, _scan
    from tracker.pipeline.options import ProcessOptions

    scan = _scan(*_read(path))
    structure, params = ProcessOptions(videos=(), out=Path()).structure, TrackParams()
    least: dict[str, float] = {}
    for _ in range(repeats):
        spent: dict[str, float] = {}
        start = time.process_time()
        calibrated = identify_camera(scan, None, structure, [], params)
        spent["identify_camera"] = time.process_time() - start
        with _timed(camera, _PARTS, spent):
            start = time.process_time()
            result = track_camera(scan, calibrated, structure, [], params)
            spent["track_camera"] = time.process_time() - start
        for name, seconds in spent.items():
            least[name] = min(least.get(name, float("inf")), 1000 * seconds)
    return least, len(result.motion_frames), len(result.tracks.targets)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scans", nargs="+", type=Path, help="cached scans (DIR/stages/<camera>.scan.npz)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    steps = ("identify_camera", "track_camera", *_PARTS)
    print("scan frames targets " + " ".join(f"{s}_ms" for s in steps))
    for path in args.scans:
        least, frames, targets = measure(path, args.repeats)
        print(f"{path} {frames} {targets} " + " ".join(f"{least.get(s, 0.0):.0f}" for s in steps))


if __name__ == "__main__":
    main()
