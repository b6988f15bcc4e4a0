"""Four cameras end to end, one of them shown a wrong blob for 20 frames: is its ray dropped?

    python -m benchmarks.bench_outliers [--size small] [--frames 20]

Renders the standard trial with two more cameras (4 in all, at their own
rates and phases) and runs ``cine3d process`` on it (the demo's naming
corrections). Then, in camera 3's named tracks, target ``B`` is given target
``C``'s detected positions for ``--frames`` motion frames (a wrong blob taken
for ``B``, as a swapped or merged blob would be) and the reconstruction stage
is run again on all four cameras' tracks. Against the render's truth:

- the fraction of ``B``'s 3D samples within those frames' span whose camera-3
  ray was dropped,
- the fraction of the clean samples with any ray dropped (B's samples
  within two camera-3 frames of the span are counted apart: time matching
  interpolates part of the wrong blob into them),
- 3D RMS of ``B`` there against the clean samples' RMS (all targets), and
  the same with every ray used (``intersect`` without the test),
- the report lines the run would write about dropped rays.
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


def with_wrong_blob(tracks, target: str, other: str, frames: int):
    """``tracks`` with ``target`` at ``other``'s detected positions in ``frames`` frames; their clock span."""
    import dataclasses as dc

    mine = np.flatnonzero((tracks.target == target) & (tracks.source == "detected"))
    theirs = {int(f): i for f, i in zip(tracks.frame[tracks.target == other],
                                        np.flatnonzero(tracks.target == other))}
    shared = [i for i in mine if int(tracks.frame[i]) in theirs]
    chosen = shared[len(shared) // 3:len(shared) // 3 + frames]
    u, v = tracks.u.copy(), tracks.v.copy()
    for i in chosen:
        j = theirs[int(tracks.frame[i])]
        u[i], v[i] = tracks.u[j], tracks.v[j]
    return dc.replace(tracks, u=u, v=v), (tracks.time[chosen[0]], tracks.time[chosen[-1]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("small", "full"), default="small")
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args()

    from tracker.corrections import read_corrections
    from tracker.render import render_trial
    from tracker.pipeline.demo import write_demo_inputs
    from tracker.stages.naming import rename_tracks
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.stages.reconstruct import reconstruct
    from tracker.trial import TrialFolder

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        truth = render_trial(four_camera_scene(args.size), folder / "videos")
        corrections, _ = write_demo_inputs(folder, truth)
        options = ProcessOptions(videos=tuple(truth.video_paths), out=folder / "out",
                                 corrections=read_corrections(corrections), show_progress=False)
        result = run_process(options, TrialFolder(folder / "out"))
    named = [rename_tracks(r.tracks, result.naming.mapping[i]) for i, r in enumerate(result.camera_results)]
    cam3 = result.cameras.index("cam3")
    named[cam3], (t0, t1) = with_wrong_blob(named[cam3], "B", "C", args.frames)
    points = reconstruct(result.dlt, named, options.reconstruct)

    score_wrong_blob(points, truth, result, named, options, cam3, "B", (t0, t1),
                     f"{len(result.cameras)} cameras, {args.size}; cam3 shown C for B in {args.frames} frames")


def score_wrong_blob(points, truth, result, named, options, camera: int, target: str, span_s, title: str) -> dict:
    """Print and return how the outlier test did on ``target``'s wrong rays of camera ``camera`` in ``span_s``.

    ``points`` is the reconstruction of ``named`` (named tracks per camera) with
    ``result``'s calibration; ``span_s`` the (first, last) mid-exposure time of
    the wrong frames. Returns the fractions and RMS errors it prints.
    """
    from solver.intersection import intersect
    from tracker.report import warnings
    from tracker.report.report import StageReport

    t0, t1 = span_s
    name = result.cameras[camera]
    order = [truth.target_names.index(n) for n in points.names]
    true = truth.target_positions(points.times)[:, order, :]
    error = np.linalg.norm(points.points - true, axis=-1)
    b = points.names.index(target)
    within = (points.times >= t0) & (points.times <= t1)
    bad = np.zeros(error.shape, dtype=bool)
    bad[within, b] = True
    # Time matching interpolates the camera's samples from its frames on both
    # sides, so the target's samples within two of its frames of the span
    # carry part of the wrong blob: neither wrong nor clean.
    reach = 2.0 / truth.cameras[camera].rate_hz
    near = np.zeros(error.shape, dtype=bool)
    near[(points.times >= t0 - reach) & (points.times <= t1 + reach), b] = True
    near &= ~bad
    clean = ~bad & ~near & np.isfinite(error)
    rms = lambda e: float(np.sqrt(np.nanmean(e ** 2)))  # noqa: E731
    figures = dict(dropped_there=float(points.dropped[bad, camera].mean()),
                   clean_dropped=float(points.dropped[clean].any(axis=-1).mean()),
                   rms_there=rms(error[bad]), rms_clean=rms(error[clean]))
    figures["ratio"] = figures["rms_there"] / figures["rms_clean"]
    # The tracker may also refuse the wrong blob (a predicted sample): then the camera has no ray to drop.
    present = np.isfinite(_time_matched(named, points, options.reconstruct)[camera, :, :, 0]).T  # (T, P)
    figures["unused_there"] = float((points.dropped[..., camera] | ~present)[bad].mean())
    print(f"{title} ({t0:.3f}-{t1:.3f} s, {int(bad.sum())} samples of {target}, "
          f"{int((points.n_cameras + points.dropped.sum(axis=-1))[bad].min())}+ cameras each)")
    print(f"{name} ray of {target} dropped in {100 * figures['dropped_there']:.1f} % of those samples; "
          f"clean samples with a ray dropped {100 * figures['clean_dropped']:.2f} % "
          f"of {int(clean.sum())}; {target}'s {int(near.sum())} samples within two {name} frames of the span: "
          f"{int(points.dropped[near, camera].sum())} dropped")
    print(f"{name} ray of {target} not used there (dropped, or no ray: the tracker refused the blob): "
          f"{100 * figures['unused_there']:.1f} %")
    print(f"3D RMS there {figures['rms_there']:.4f} cm, clean samples {figures['rms_clean']:.4f} cm "
          f"(ratio {figures['ratio']:.2f})")
    plain = _all_rays_error(intersect, result.dlt, named, points, true, options.reconstruct)
    print(f"every ray used: 3D RMS there {rms(plain[bad]):.4f} cm "
          f"(ratio {rms(plain[bad]) / figures['rms_clean']:.2f})")
    stage = StageReport("reconstruct")
    warnings.points(stage, points, options.structure, cameras=result.cameras)
    print("report dropped_rays:", stage.figures.get("dropped_rays"))
    for line in stage.warnings:
        if "dropped" in line:
            print("WARNING reconstruct:", line)
    return figures


def _time_matched(named, points, params) -> np.ndarray:
    """(C, P, T, 2) each camera's named tracks time-matched onto the 3D samples' times, px (NaN: no ray)."""
    from tracker.stages import reconstruct as stage

    intervals = [stage._frame_interval(t) for t in named]
    return np.stack([stage._camera_samples(t, points.names, points.times, params, dt)
                     for t, dt in zip(named, intervals)])


def _all_rays_error(intersect, cameras, named, points, true, params):
    """3D error (T, P) of the same time-matched rays intersected without the outlier test."""
    image = _time_matched(named, points, params)
    flat = image.transpose(0, 2, 1, 3).reshape(len(cameras), -1, 2)
    xyz = intersect(list(cameras), flat).points.reshape(len(points.times), len(points.names), 3)
    return np.linalg.norm(xyz - true, axis=-1)


if __name__ == "__main__":
    main()
