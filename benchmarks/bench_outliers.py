"""Four cameras end to end, one of them shown a wrong blob for 20 frames: is its ray dropped?

    python -m benchmarks.bench_outliers [--size small] [--frames 20]

Renders the standard trial with two more cameras (4 in all, at their own
rates and phases), names the targets as the demo does, and in camera 3 puts
target ``B`` on target ``C``'s image for ``--frames`` motion frames through the
corrections file (a wrong position taken as an observation, as a merged or
swapped blob would be; the frame after gives ``B`` back its own position so
tracking goes on). Then ``cine3d process`` and, against the render's truth:

- the fraction of the 3D samples of ``B`` within those frames' span whose
  camera-3 ray was dropped,
- the fraction of all other samples with any ray dropped,
- 3D RMS of ``B`` there against the clean samples' RMS (all targets);
  and the report's lines about dropped rays.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np


def four_camera_scene(size: str):
    from tracker.render import PinholeCamera, look_at, standard_trial

    scene = standard_trial(size, seed=6)
    first = scene.cameras[0]
    aim = scene.structure.points.mean(axis=0)
    extra = []
    for name, azimuth_deg, rate, phase in (("cam3", 160.0, 110.0, 0.0031), ("cam4", -110.0, 90.0, 0.0057)):
        azimuth, elevation = np.deg2rad(azimuth_deg), np.deg2rad(20.0)
        centre = aim + 280.0 * np.array([np.cos(elevation) * np.cos(azimuth),
                                         np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        model = PinholeCamera(principal_distance_px=first.model.principal_distance_px,
                              principal_point=first.model.principal_point, rotation=look_at(centre, aim),
                              centre=centre)
        extra.append(dataclasses.replace(first, name=name, model=model, rate_hz=rate,
                                         distractors=np.empty((0, 4)),
                                         calibration_start_s=first.calibration_start_s + phase,
                                         motion_start_s=first.motion_start_s + phase * 1.4))
    return dataclasses.replace(scene, cameras=scene.cameras + tuple(extra))


def wrong_blob_rows(truth, camera: str, target: str, other: str, frames: int):
    """Corrections rows putting ``target`` on ``other``'s image, then back; and their clock span."""
    cam = next(c for c in truth.cameras if c.name == camera)
    t, o = truth.target_names.index(target), truth.target_names.index(other)
    motion = np.flatnonzero(~cam.calibration & cam.visible[:, t] & cam.visible[:, o])
    start = motion[len(motion) // 3]
    rows = []
    for frame in range(start, start + frames):
        u, v = cam.target_uv[frame, o]
        rows.append(f"{camera},{frame},{target},{u:.3f},{v:.3f}")
    u, v = cam.target_uv[start + frames, t]
    rows.append(f"{camera},{start + frames},{target},{u:.3f},{v:.3f}")
    return rows, (cam.frame_times[start], cam.frame_times[start + frames - 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("small", "full"), default="small")
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args()

    from tracker.corrections import read_corrections
    from tracker.formats.jca_toml import read_jca_toml
    from tracker.render import render_trial
    from tracker.stages.demo import write_demo_inputs
    from tracker.stages.process import ProcessOptions, run_process
    from tracker.trial import TrialFolder

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        truth = render_trial(four_camera_scene(args.size), folder / "videos")
        corrections, jca = write_demo_inputs(folder, truth)
        rows, (t0, t1) = wrong_blob_rows(truth, "cam3", "B", "C", args.frames)
        with open(corrections, "a") as handle:
            handle.write("\n".join(rows) + "\n")
        options = ProcessOptions(videos=tuple(truth.video_paths), out=folder / "out",
                                 corrections=read_corrections(corrections), jca=read_jca_toml(jca),
                                 show_progress=False)
        result = run_process(options, TrialFolder(folder / "out"))
        report = (folder / "out" / "report.txt").read_text()
    points = result.points
    order = [truth.target_names.index(n) for n in points.names]
    true = truth.target_positions(points.times)[:, order, :]
    error = np.linalg.norm(points.points - true, axis=-1)
    b = points.names.index("B")
    cam3 = result.cameras.index("cam3")
    span = (points.times >= t0) & (points.times <= t1)
    bad = np.zeros(error.shape, dtype=bool)
    bad[span, b] = True
    clean = ~bad & np.isfinite(error)
    rms = lambda e: float(np.sqrt(np.nanmean(e ** 2)))  # noqa: E731
    print(f"{len(result.cameras)} cameras, {args.size}; cam3 shown C for B in {args.frames} frames "
          f"({t0:.3f}-{t1:.3f} s, {int(bad.sum())} samples of B)")
    print(f"cam3 ray of B dropped in {100 * points.dropped[bad, cam3].mean():.1f} % of those samples; "
          f"other samples with a ray dropped {100 * points.dropped[clean].any(axis=-1).mean():.2f} % "
          f"of {int(clean.sum())}")
    print(f"3D RMS there {rms(error[bad]):.4f} cm, clean samples {rms(error[clean]):.4f} cm "
          f"(ratio {rms(error[bad]) / rms(error[clean]):.2f})")
    seen = points.n_cameras[span, b] + points.dropped[span, b].sum(axis=-1)
    print(f"samples of B seen by >= 3 cameras there: {int((seen >= 3).sum())}")
    for line in report.splitlines():
        if "dropped" in line or "cam3:" in line:
            print(line)


if __name__ == "__main__":
    main()
