"""Where the 3D error of a processed render comes from: calibration, time matching, the 2D positions.

    python -m benchmarks.bench_error_budget FOLDER [FOLDER ...]

Each ``FOLDER`` holds ``videos/`` (a render with its truth) and ``out/`` (what
``process`` wrote), as ``bench_realistic --keep`` leaves them. Per folder:

- **calibration alone**: the true 3D positions at the output times projected
  by the true cameras and intersected by the fitted ones (cm RMS, and the
  mean offset);
- **time matching alone**: the true image positions at the frames' true
  times, resampled onto the output times as ``reconstruct`` does (cubic) and
  intersected by the true cameras;
- **measured**: ``points3d.csv`` against the nearest true target (within
  2 cm), RMS, mean offset (a shift common to all targets) and per target;
- per camera, the 2D rows of ``tracks2d.csv`` against the truth (RMS, mean)
  and the fitted camera's projection of the truth against it.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.square(a))))


def budget(folder: Path) -> None:
    """Print the error budget of one processed render."""
    from solver.dlt import project
    from solver.intersection import intersect
    from solver.timematch import time_match
    from tracker.formats.calibration_json import read_calibration_json
    from tracker.render import load_truth

    truth = load_truth(folder / "videos")
    fitted = [read_calibration_json(folder / "out" / "calibration.json").camera(c.name).camera for c in truth.cameras]
    true_cameras = [c.dlt() for c in truth.cameras]
    rows = [r for r in csv.DictReader(open(folder / "out" / "points3d.csv")) if r["x"] != ""]
    t_rows = np.array([float(r["time"]) for r in rows])
    measured = np.array([[float(r[a]) for a in "xyz"] for r in rows])
    times = np.unique(t_rows)
    true = truth.target_positions(times)  # (T, n, 3)
    uv = np.stack([project(c, true.reshape(-1, 3)) for c in true_cameras])
    calibration = intersect(fitted, uv).points.reshape(true.shape) - true
    resampled = []
    for camera in truth.cameras:
        motion = ~camera.calibration
        seen = np.where(camera.visible[motion][..., None], camera.target_uv[motion], np.nan)
        resampled.append(np.stack([time_match(camera.frame_times[motion], seen[:, k], times, method="cubic",
                                              max_gap=2.5 / camera.rate_hz) for k in range(seen.shape[1])], 1))
    matching = intersect(true_cameras, np.stack(resampled).reshape(len(true_cameras), -1, 2)).points
    matching = np.linalg.norm(matching.reshape(true.shape) - true, axis=2)
    at = np.searchsorted(times, t_rows)
    distance = np.linalg.norm(true[at] - measured[:, None, :], axis=2)
    nearest, error = distance.argmin(axis=1), distance.min(axis=1)
    on = error < 2.0
    offset = (measured - true[at, nearest])[on]
    print(f"{folder.name}: calibration alone {_rms(np.linalg.norm(calibration, axis=2)):.4f} cm "
          f"(mean offset {np.round(calibration.reshape(-1, 3).mean(0), 4)}); time matching alone {_rms(matching):.4f} cm")
    print(f"  measured {_rms(error[on]):.4f} cm over {on.sum()} samples, mean offset {np.round(offset.mean(0), 4)} cm "
          f"({np.linalg.norm(offset.mean(0)):.4f} cm of it common to all)")
    for k, name in enumerate(truth.target_names):
        m = on & (nearest == k)
        if m.any():
            print(f"    {name}: {_rms(error[m]):.4f} cm, calibration alone {_rms(np.linalg.norm(calibration[:, k], axis=1)):.4f}")
    tracks = [r for r in csv.DictReader(open(folder / "out" / "tracks2d.csv"))
              if not r["target"].startswith("CP") and r["u"] != ""]
    for c, camera in enumerate(truth.cameras):
        mine = [r for r in tracks if r["camera"] == camera.name]
        frame = np.array([int(r["frame"]) for r in mine], dtype=int)
        uv_rows = np.array([[float(r["u"]), float(r["v"])] for r in mine]).reshape(-1, 2)
        d = np.linalg.norm(camera.target_uv[frame] - uv_rows[:, None, :], axis=2)
        d[~camera.visible[frame]] = np.inf
        k, good = d.argmin(axis=1), d.min(axis=1) < 3
        truth_uv = camera.target_uv[frame[good], k[good]]
        err = uv_rows[good] - truth_uv
        positions = truth.target_positions(camera.frame_times[frame[good]])[np.arange(good.sum()), k[good]]
        reprojected = project(fitted[c], positions) - truth_uv
        print(f"  {camera.name}: 2D {_rms(np.linalg.norm(err, axis=1)):.3f} px RMS, mean {np.round(err.mean(0), 3)} "
              f"over {good.sum()} rows; fitted camera at the truth {_rms(np.linalg.norm(reprojected, axis=1)):.3f} px, "
              f"mean {np.round(reprojected.mean(0), 3)}")


if __name__ == "__main__":
    for name in sys.argv[1:]:
        budget(Path(name))
