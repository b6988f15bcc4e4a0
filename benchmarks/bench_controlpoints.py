"""Benchmark: control-point identification over random realistic cameras.

For each scenario, ``--cameras`` random pinhole cameras (the renderer's
:class:`tracker.render.PinholeCamera`, 1280 x 1024 px) look at the structure
from 200-320 cm (strong perspective for a ~65 cm structure), elevation -20 to
50 degrees, any azimuth, roll up to 10 degrees, with the structure filling 40 to
80 % of the image height. Image points are the exact projections plus
Gaussian noise, with beads hidden and spurious points added near the
structure. Each run of :func:`tracker.identify.identify.identify_control_points`
is classed as

* ``correct`` -- every visible bead found under its own name, none invented;
* ``refused, best was right`` -- ambiguous, and the best assignment in the
  message leaves the true assignment's RMS (a genuine near-tie of the
  four-fold symmetry at this noise and scale);
* ``refused, search missed`` -- ambiguous or no good fit, and the true
  assignment (which would fit better) was not found;
* ``wrong``   -- accepted with any bead misnamed, missed or invented.

Run (about 10 minutes on one busy core for the defaults)::

    python -m benchmarks.bench_controlpoints --cameras 200

and the real chain (render, detect blobs, average, identify) on the standard
renders, checked against the renderer's true bead positions::

    python -m benchmarks.bench_controlpoints --render small --render full

The figures are quoted in ``docs/control-points.md``.
"""

from __future__ import annotations

import argparse
import logging
import re
import time
from typing import NamedTuple

import numpy as np

from solver.dlt import calibrate_dlt
from solver.errors import CalibrationError
from solver.structure import THESIS_STRUCTURE, Structure
from tracker.identify.static import StaticConstellation
from tracker.identify.candidates import bead_likeness
from tracker.identify.identify import identify_control_points
from tracker.render import PinholeCamera, look_at

class Scenario(NamedTuple):
    """One benchmark case: how the image points are made."""

    noise: float  # px, Gaussian per axis
    hidden: int  # beads not visible
    extra: int  # spurious points
    structure: str = "thesis"  # or "random"
    room: bool = False  # spurious points anywhere in the image, not only near the structure
    cues: bool = False  # blob size/brightness known (beads one size, clutter any)
    outlier_px: float = 0.0  # visible beads detected this far off
    n_outliers: int = 1  # how many (with outlier_px)


SCENARIOS = {
    "all 12": Scenario(0.3, 0, 0),
    "2 hidden": Scenario(0.3, 2, 0),
    "2 extra": Scenario(0.3, 0, 2),
    "2 hidden + 2 extra": Scenario(0.3, 2, 2),
    "3 extra, 0.5 px": Scenario(0.5, 0, 3),
    "random structure, 1 hidden + 2 extra": Scenario(0.3, 1, 2, "random"),
    "5 hidden + 1 extra (7 visible)": Scenario(0.3, 5, 1),
    "1 bead 4.5 px off + 2 extra": Scenario(0.3, 0, 2, outlier_px=4.5),
    "2 beads 4 px off + 2 extra": Scenario(0.3, 0, 2, outlier_px=4.0, n_outliers=2),
    "12 extra in the room": Scenario(0.3, 0, 12, room=True),
    "38 extra in the room, size cues (50 candidates)": Scenario(0.3, 0, 38, room=True, cues=True),
    "88 extra in the room, size cues (100 candidates)": Scenario(0.3, 0, 88, room=True,
                                                                 cues=True),
}


def random_structure(rng: np.random.Generator) -> Structure:
    """Ten points in a 60 cm box, no symmetry (a CSV-like structure)."""
    points = rng.uniform([-30, -30, -30], [30, 30, 30], size=(10, 3))
    return Structure(names=tuple(f"P{i}" for i in range(10)), points=points)


def random_camera(rng: np.random.Generator, points: np.ndarray) -> PinholeCamera:
    """A realistic camera looking at ``points`` (see the module docstring)."""
    target = points.mean(axis=0) + rng.uniform(-5, 5, 3)
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.radians(rng.uniform(-20, 50))
    distance = rng.uniform(200, 320)
    centre = target + distance * np.array([
        np.cos(elevation) * np.cos(azimuth),
        np.cos(elevation) * np.sin(azimuth),
        np.sin(elevation),
    ])
    extent = np.ptp(points, axis=0).max()
    return PinholeCamera(
        principal_distance_px=rng.uniform(0.4, 0.8) * 1024 * distance / extent,
        principal_point=np.array([640.0, 512.0]) + rng.uniform(-20, 20, 2),
        rotation=look_at(centre, target, roll_deg=rng.uniform(-10, 10)),
        centre=centre,
        aspect=rng.uniform(0.98, 1.02),
    )


def spurious_points(rng, truth, count, room):
    """``count`` points at least 10 px from every bead: near the structure, or anywhere."""
    low, high = (np.zeros(2), np.array([1280.0, 1024.0])) if room else (
        truth.min(axis=0) - 40, truth.max(axis=0) + 40)
    spurious = []
    while len(spurious) < count:
        candidate = rng.uniform(low, high)
        if np.min(np.linalg.norm(truth - candidate, axis=1)) > 10:
            spurious.append(candidate)
    return np.reshape(spurious, (-1, 2))


def size_cues(rng, n_beads, n_spurious):
    """Bead-likeness from synthetic blob attributes: beads 6 px +-10 %, bright, always seen;
    clutter 2.5-16 px, any brightness, seen in 5-8 of 8 frames."""
    diameter = np.r_[6.0 * rng.uniform(0.9, 1.1, n_beads), rng.uniform(2.5, 16.0, n_spurious)]
    peak = np.r_[rng.uniform(120, 160, n_beads), rng.uniform(15, 200, n_spurious)]
    count = np.r_[np.full(n_beads, 8), rng.integers(5, 9, n_spurious)]
    constellation = StaticConstellation(np.zeros((len(count), 2)), np.zeros(len(count)), count,
                                        np.column_stack([diameter, peak]))
    return bead_likeness(constellation, 8, n_beads=n_beads)


def one_run(rng, structure, case: Scenario, **options):
    """Make one camera's image points and classify the identification."""
    camera = random_camera(rng, structure.points)
    truth = camera.project(structure.points)
    seen = np.ones(len(truth), dtype=bool)
    seen[rng.choice(len(truth), case.hidden, replace=False)] = False
    observed = truth[seen] + rng.normal(0.0, case.noise, (seen.sum(), 2))
    outlier = np.zeros(len(truth), dtype=bool)
    if case.outlier_px:
        k = rng.choice(seen.sum(), case.n_outliers, replace=False)
        direction = rng.normal(size=(len(k), 2))
        observed[k] += case.outlier_px * direction / np.linalg.norm(direction, axis=1)[:, None]
        outlier[np.flatnonzero(seen)[k]] = True
    spurious = spurious_points(rng, truth, case.extra, case.room)
    points = np.concatenate([observed, spurious])
    priority = size_cues(rng, len(observed), len(spurious)) if case.cues else None
    order = rng.permutation(len(points))
    points = points[order]
    if priority is not None:
        options = {**options, "priority": priority[order]}
    start = time.perf_counter()
    try:
        found = identify_control_points(points, structure, **options)
    except CalibrationError as error:
        elapsed = time.perf_counter() - start
        best = re.search(r"best assignment ([0-9.]+) px RMS", str(error))
        true_rms = calibrate_dlt(structure.points[seen], observed).rms
        if best and abs(float(best.group(1)) - true_rms) < 0.006:
            return "refused, best was right", elapsed
        return "refused, search missed", elapsed
    elapsed = time.perf_counter() - start
    # A bead detected far off may be kept (at its detected place) or left out.
    clean = seen & ~outlier
    kept = outlier & found.matched
    right = (np.array_equal(found.matched[~outlier], seen[~outlier])
             and np.allclose(found.uv[clean], truth[clean], atol=6 * case.noise)
             and np.allclose(found.uv[kept], truth[kept], atol=case.outlier_px + 2))
    return ("correct" if right else "wrong"), elapsed


def render_check(size: str, seed: int) -> None:
    """The real chain on the standard render: detect, average, identify."""
    import cv2

    from tracker.blobs.detect import detect_blobs
    from tracker.identify.static import count_static_frames, static_constellation
    from tracker.render import render_camera, standard_trial

    scene = standard_trial(size, seed=seed)
    print(f"\nstandard_trial({size!r}, seed={seed}):\n")
    print("| camera | still frames | static points | beads named | max error px "
          "| RMS px | runner-up px | identify s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for index, camera in enumerate(scene.cameras):
        mask = np.zeros((camera.height, camera.width), np.uint8)
        cv2.fillPoly(mask, [np.round(camera.panel_corners).astype(np.int32)], 1)
        frames = []
        for frame in render_camera(scene, index):
            frames.append(detect_blobs(frame.image, mask=mask.astype(bool)).uv)
            if len(frames) == camera.calibration_frames + 3:
                break
        still = count_static_frames(frames, tolerance_px=1.0)
        constellation = static_constellation(frames[:still], tolerance_px=1.0)
        start = time.perf_counter()
        found = identify_control_points(constellation.uv, scene.structure,
                                        camera_name=camera.name)
        elapsed = time.perf_counter() - start
        error = np.linalg.norm(found.uv - camera.model.project(scene.structure.points), axis=1)
        print(f"| {camera.name} | {still} of {camera.calibration_frames} | "
              f"{len(constellation.uv)} | {int(found.matched.sum())} of {len(found.names)} | "
              f"{np.nanmax(error):.3f} | {found.rms:.3f} | {found.runner_up_rms:.2f} | "
              f"{elapsed:.2f} |", flush=True)


def main() -> None:
    """Run the scenarios and print a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", type=int, default=200)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--scenario", action="append", choices=sorted(SCENARIOS),
                        help="run only these (default: all)")
    parser.add_argument("--n-subsets", type=int, help="identify_control_points option")
    parser.add_argument("--keep-per-subset", type=int, help="identify_control_points option")
    parser.add_argument("--min-ratio", type=float, help="identify_control_points option")
    parser.add_argument("--render", choices=["small", "full"], action="append",
                        help="only run the real chain on this standard render")
    args = parser.parse_args()
    # Beads left out of a calibration are logged as warnings; the table counts them.
    logging.getLogger("tracker.identify").setLevel(logging.ERROR)
    if args.render:
        for size in args.render:
            render_check(size, args.seed)
        return
    options = {key: value for key, value in
               (("n_subsets", args.n_subsets), ("keep_per_subset", args.keep_per_subset),
                ("min_ratio", args.min_ratio))
               if value is not None}
    print(f"{args.cameras} random cameras per scenario, seed {args.seed}, options {options}\n")
    print("| scenario | correct | refused, best was right | refused, search missed | wrong "
          "| median s | 95 % s | max s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.scenario or SCENARIOS:
        case = SCENARIOS[name]
        rng = np.random.default_rng(args.seed)
        counts = dict.fromkeys(
            ["correct", "refused, best was right", "refused, search missed", "wrong"], 0)
        times = []
        for _ in range(args.cameras):
            structure = random_structure(rng) if case.structure == "random" else \
                THESIS_STRUCTURE
            outcome, elapsed = one_run(rng, structure, case, **options)
            counts[outcome] += 1
            times.append(elapsed)
        n = args.cameras
        cells = " | ".join(f"{100 * counts[k] / n:.1f} %" for k in counts)
        print(f"| {name} | {cells} | {np.median(times):.2f} | "
              f"{np.percentile(times, 95):.2f} | {np.max(times):.2f} |", flush=True)


if __name__ == "__main__":
    main()
