"""Is the standard error of the 3D points honest? Coverage of 2 sigma against known truth.

    python -m benchmarks.bench_uncertainty [--rigs 60] [--render] [--size small]

Synthetic part (twice: detections noisier than the control points, then the
other way round, where the calibration's error dominates as on the renders):
for each of ``--rigs`` random rigs of 2, 3 and 4 pinhole
cameras (f 800-2000 px, 250-400 cm away, 40-120 deg apart) around the
thesis structure, each camera is calibrated by the DLT from the 12 control
points with 0.05 px noise (averaged calibration frames), then 500 points in
the control volume are seen with 0.2 px detection noise and intersected the
way ``cine3d process`` does (:func:`tracker.stages.reconstruct.intersect_with_uncertainty`:
pixel noise per camera from the calibration's residuals and the trial's own
rays, outlier rays dropped with three or more cameras, propagated through
the intersection). Printed: the fraction of (sample, axis) pairs whose true
error is within 2 sigma (a normal error: 95.4 %), over all rigs and the
range over rigs (a calibration error moves all of a trial's samples alike,
so one trial's coverage varies more than the samples' would), and the mean
estimated pixel noise against the truth.

``--render``: the standard render (two cameras, ``--size``) through
``cine3d process``; the same coverage against the render's truth.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from solver import THESIS_STRUCTURE, DLTCamera, calibrate_dlt, project
from tracker.stages.reconstruct import intersect_with_uncertainty

CONTROL_NOISE_PX = 0.05
DETECTION_NOISE_PX = 0.2


def _rotation(centre, aim):
    forward = (aim - centre) / np.linalg.norm(aim - centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(forward, right), forward])


def random_rig(rng, n_cameras):
    """True pinhole cameras around the thesis structure."""
    aim = THESIS_STRUCTURE.points.mean(axis=0)
    azimuth = rng.uniform(0, 2 * np.pi)
    cameras = []
    for _ in range(n_cameras):
        centre = aim + rng.uniform(250, 400) * np.array(
            [np.cos(azimuth), np.sin(azimuth), rng.uniform(0.05, 0.5)])
        f = rng.uniform(800, 2000)
        k = np.array([[f, 0, 640], [0, f, 512], [0, 0, 1.0]])
        rotation = _rotation(centre, aim + rng.uniform(-5, 5, 3))
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ centre))
        azimuth += np.radians(rng.uniform(40, 120))
    return cameras


def synthetic_trial(rng, n_cameras, n_points=500, control_px=CONTROL_NOISE_PX,
                    detection_px=DETECTION_NOISE_PX):
    """(covered pairs, all pairs, estimated noise / true noise) of one random trial."""
    truth = random_rig(rng, n_cameras)
    control = THESIS_STRUCTURE.points
    calibrated = [calibrate_dlt(control, project(c, control) + rng.normal(0, control_px, (12, 2)))
                  for c in truth]
    low, high = control.min(axis=0), control.max(axis=0)
    points = rng.uniform(low, high, size=(n_points, 3))
    image = np.stack([project(c, points) for c in truth])
    image += rng.normal(0, detection_px, image.shape)
    result, noise, sigma = intersect_with_uncertainty(calibrated, image)
    error = np.abs(result.points - points)
    known = np.isfinite(error) & np.isfinite(sigma)
    covered = int((error[known] <= 2 * sigma[known]).sum())
    true_noise = np.sqrt(detection_px**2 + control_px**2 * 11 / 24)
    return covered, int(known.sum()), float(np.mean(noise) / true_noise)


def synthetic(rigs: int, control_px: float, detection_px: float) -> None:
    rng = np.random.default_rng(2026)
    print(f"synthetic: {rigs} rigs per camera count, control points {control_px} px, "
          f"detections {detection_px} px")
    print(f"{'cameras':>7} {'within 2 sigma':>15} {'per rig min-max':>16} {'noise est/true':>15}")
    for n_cameras in (2, 3, 4):
        trials = [synthetic_trial(rng, n_cameras, control_px=control_px, detection_px=detection_px)
                  for _ in range(rigs)]
        covered = sum(t[0] for t in trials)
        total = sum(t[1] for t in trials)
        per_rig = [t[0] / t[1] for t in trials]
        ratio = np.mean([t[2] for t in trials])
        print(f"{n_cameras:>7} {100 * covered / total:>14.1f}% "
              f"{100 * min(per_rig):>7.1f}-{100 * max(per_rig):.1f}% {ratio:>15.3f}")


def render(size: str) -> None:
    """Coverage on the standard render through ``process``."""
    from tracker.corrections import read_corrections
    from tracker.formats.jca_toml import read_jca_toml
    from tracker.render import render_trial, standard_trial
    from tracker.pipeline.demo import write_demo_inputs
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        truth = render_trial(standard_trial(size, seed=3), folder / "videos")
        corrections, jca = write_demo_inputs(folder, truth)
        options = ProcessOptions(videos=tuple(truth.video_paths), out=folder / "out",
                                 corrections=read_corrections(corrections), jca=read_jca_toml(jca),
                                 show_progress=False)
        points = run_process(options, TrialFolder(folder / "out")).points
    order = [truth.target_names.index(n) for n in points.names]
    true = truth.target_positions(points.times)[:, order, :]
    error = np.abs(points.points - true)
    known = np.isfinite(error) & np.isfinite(points.sigma)
    within = error[known] <= 2 * points.sigma[known]
    per_axis = [float((error[..., k][known[..., k]] <= 2 * points.sigma[..., k][known[..., k]]).mean())
                for k in range(3)]
    rms = np.sqrt(np.nanmean(np.sum((points.points - true) ** 2, axis=-1)))
    print(f"render ({size}, 2 cameras): {known[..., 0].sum()} samples, within 2 sigma "
          f"{100 * within.mean():.1f}% (x {100 * per_axis[0]:.1f}, y {100 * per_axis[1]:.1f}, "
          f"z {100 * per_axis[2]:.1f}); pixel noise {np.round(points.noise_px, 4).tolist()} px; "
          f"median sigma {np.round(np.nanmedian(points.sigma.reshape(-1, 3), axis=0), 4).tolist()} cm; "
          f"3D RMS {rms:.4f} cm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", type=int, default=60)
    parser.add_argument("--render", action="store_true", help="also the standard render through process")
    parser.add_argument("--size", choices=("small", "full"), default="small")
    args = parser.parse_args()
    synthetic(args.rigs, CONTROL_NOISE_PX, DETECTION_NOISE_PX)
    synthetic(args.rigs, DETECTION_NOISE_PX, CONTROL_NOISE_PX)  # the calibration's error dominates
    if args.render:
        render(args.size)


if __name__ == "__main__":
    main()
