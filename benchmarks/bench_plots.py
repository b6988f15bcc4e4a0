"""What a small trial's plots cost to draw: CPU seconds per figure, the least of several.

    python -m benchmarks.bench_plots [--repeats N]

The data are the size of the small standard render's: six targets over
0.4 s at 100 samples/s, the thesis structure's control volume, and the
three angles. matplotlib is imported and warmed up first, so the figures
are the drawing alone (``tracker.report.plots``: figure, PNG encoding).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from solver.structure import THESIS_STRUCTURE
from tracker.report.plots import import_matplotlib, render_angles, render_trajectories


def _data(samples: int = 40, targets: int = 6):
    """Times (T,), names, trajectories (T, P, 3) in cm and angles (3, T) in degrees."""
    times = 4.06 + np.arange(samples) / 100.0
    phase = np.linspace(0.0, 2 * np.pi, samples)
    points = np.stack([np.column_stack([12 + 5 * np.cos(phase + p), 16 + np.sin(phase), -40 + 4 * p + 3 * np.sin(phase)])
                       for p in range(targets)], axis=1)
    points[15:22, 4] = np.nan  # a gap, as a target hidden from one camera leaves
    angles = np.stack([15 * np.sin(phase), 8 * np.cos(phase), 5 * np.sin(2 * phase)])
    return times, [chr(ord("A") + p) for p in range(targets)], points, angles


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    repeats = parser.parse_args(argv).repeats
    times, names, points, angles = _data()
    import_matplotlib()
    draws = {
        "trajectories (3d + views)": lambda: render_trajectories(times, names, points,
                                                                 structure_points=THESIS_STRUCTURE.points),
        "angles": lambda: render_angles(times, angles + 0.2, angles),
    }
    total = 0.0
    for name, draw in draws.items():
        draw()  # fonts and caches warmed
        best = np.inf
        for _ in range(repeats):
            start = time.process_time()
            draw()
            best = min(best, time.process_time() - start)
        total += best
        print(f"{name}: {best:.3f} s CPU")
    print(f"a run's plots: {total:.3f} s CPU")


if __name__ == "__main__":
    main()
