"""Tracking figures: identity swaps, fragmentation, coasting error and cost per frame.

Part 1 (detections from truth): ``--targets`` targets on gait-like paths
(sinusoids of 0.8–1.5 Hz, amplitudes 40–160 px, so speeds up to ~1500 px/s
and accelerations up to ~14 000 px/s²) in a 1280 × 1024 image for
``--seconds`` s at 100 frames/s, with two pairs crossing 5 and 8 px apart,
an occlusion of 2–8 frames of a random target every 0.25 s, 1 % of frames
dropped, two static reflections and detection noise σ = 0.15 px. Constant
velocity against constant acceleration, several process noises.

Part 2 (end to end): ``--render-frames`` full-size frames drawn with
``draw_spots`` (6 targets, motion blur over half the frame interval, noise
σ = 3, a reflection), ``detect_blobs`` then ``link``; swaps against the
rendered truth and the cost of detection and tracking per frame.

Part 3: the project's standard render (``standard_trial("full")``, both
cameras, first ``--standard-frames`` motion frames, panel masked) through
``detect_blobs`` and ``link`` against its truth.

Parts 2 and 3 link twice: with positions only ("uv"), and with the blobs'
``peak`` and ``diameter`` too ("sizes"), which adds the brightness test for
merged blobs; "merged" counts the rows withheld as merged blobs, "bad"
the detected rows more than 0.4 px from their target's truth.

Part 4: the realistic preset (``realistic_trial(seed, size)``: a lab room,
posters and clutter spots, a leg that hides a target, flicker, MJPEG) for
``--realistic-seeds``: each camera scanned (``scan_video``), its motion
frames tracked as ``process`` tracks them (``track_targets``: link, the
marker tests, the room's recurring spots out, link again) and named across
cameras with the render's true DLTs; scored against the truth.

Part 5 (``--merged-step`` degrees, off by default): the brightness
(``peak × diameter²``) of single and merged blobs against one target's
recent detections, by the truth, seen by a third camera all round the small
standard render (:func:`part5`): the figures behind
``TrackingParams.merge_brightness``.

    PYTHONPATH=. python -m benchmarks.bench_tracking [--seconds 5] [--targets 8] [--render-frames 100]
        [--standard-frames 200] [--realistic-seeds 0 1 2] [--realistic-size small] [--merged-step 20]

(from the repository root: ``-m`` with ``PYTHONPATH=.`` runs the checkout's
``tracker``, not an installed one; a part given 0, or ``--realistic-seeds``
with no seed, is skipped.)

Swaps: changes of the true target along one reported name. Fragments: extra
names per true target. Times are CPU time of this process, OpenCV on one
thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import cv2
import numpy as np

from tracker.blobs.detect import detect_blobs
from tracker.render.spots import draw_spots
from tracker.tracking import FrameDetections, TrackingParams
from tracker.tracking.linker import link

FPS = 100.0
SHAPE = (1024, 1280)


def paths(t, k, rng):
    """Truth positions (len(t), k, 2) px at times t (s)."""
    c = rng.uniform([300, 250], [980, 770], (k, 2))
    amp = rng.uniform(40, 160, (k, 2))
    f = rng.uniform(0.8, 1.5, (k, 2))
    ph = rng.uniform(0, 2 * np.pi, (k, 2))
    p = c[None] + amp[None] * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None])
    # Two crossing pairs, 5 px and 8 px apart as they pass (twice per 4 s).
    swing = np.cos(2 * np.pi * t / 4.0)
    p[:, 0] = np.stack([650 + 350 * swing, np.full_like(t, 500.0)], axis=1)
    p[:, 1] = np.stack([650 - 350 * swing, np.full_like(t, 505.0)], axis=1)
    p[:, 2] = np.stack([np.full_like(t, 640.0), 550 + 300 * swing], axis=1)
    p[:, 3] = np.stack([np.full_like(t, 648.0), 550 - 300 * swing], axis=1)
    return p


def bad_rows(tracks, frames, truth, tol=0.4):
    """Detected rows farther than ``tol`` px (but within 5 px) from the nearest true target."""
    row = {f: i for i, f in enumerate(frames)}
    count = 0
    for r in np.flatnonzero(tracks.source == "detected"):
        d = np.hypot(*(truth[row[tracks.frame[r]]] - [tracks.u[r], tracks.v[r]]).T).min()
        count += int(tol < d < 5.0)
    return count


def link_both(fd, blobs, frames, truth, label):
    """Link with positions only and with blob sizes; print one line each."""
    for mode in ("uv", "sizes"):
        if mode == "sizes":
            fd = [FrameDetections(d.frame, d.time, d.uv, diameter=b.diameter, peak=b.peak) for d, b in zip(fd, blobs)]
        t0 = time.process_time()
        tracks = link(fd)
        ms = (time.process_time() - t0) / len(fd) * 1e3
        swaps, frags, _ = score(tracks, frames, truth)
        print(f"{label} {mode:5s}: swaps {swaps}, fragments {frags}, targets {len(tracks.targets)}, "
              f"static {len(tracks.static_spots)}, predicted rows {int((tracks.source == 'predicted').sum())}, "
              f"merged {int(tracks.merged.sum())}, bad {bad_rows(tracks, frames, truth)}, link {ms:.2f} ms/frame")


def score(tracks, frames, truth):
    row = {f: i for i, f in enumerate(frames)}
    idx = np.full(len(tracks), -1)
    for r in range(len(tracks)):
        if tracks.source[r] == "predicted":
            continue
        d = np.hypot(*(truth[row[tracks.frame[r]]] - [tracks.u[r], tracks.v[r]]).T)
        if d.min() < 1.5:
            idx[r] = int(np.argmin(d))
    swaps, names = 0, {}
    for name in tracks.targets:
        seq = idx[(tracks.target == name) & (idx >= 0)]
        swaps += int(np.count_nonzero(np.diff(seq)))
        for k in set(seq.tolist()):
            names.setdefault(k, set()).add(name)
    return swaps, sum(len(v) - 1 for v in names.values()), names


def part1(seconds, k, seed=3):
    rng = np.random.default_rng(seed)
    n = int(seconds * FPS)
    keep = rng.random(n) > 0.01
    frames = np.flatnonzero(keep)
    t = frames / FPS
    truth = paths(t, k, rng)
    hidden = np.zeros((len(frames), k), bool)
    for start in np.arange(0.1, seconds, 0.25):
        j = rng.integers(4, k)  # not the crossing pairs, so crossings are seen
        length = rng.integers(2, 9)
        hidden[(t >= start) & (t < start + length / FPS), j] = True
    statics = np.array([[100.0, 100.0], [1200.0, 900.0]])
    fd = []
    for i in range(len(frames)):
        uv = truth[i][~hidden[i]] + rng.normal(0, 0.15, (int((~hidden[i]).sum()), 2))
        uv = np.vstack([uv, statics + rng.normal(0, 0.15, statics.shape)])
        fd.append(FrameDetections(int(frames[i]), float(t[i]), uv[rng.permutation(len(uv))]))
    print(f"part 1: {len(frames)} frames ({n - len(frames)} dropped), {k} targets, "
          f"{int(hidden.sum())} hidden target-frames, 2 static spots")
    print("model        q (px²/s³|⁵) | swaps fragments targets static predicted  coast-err-px  ms/frame")
    for model, qs in (("velocity", (2e5, 2e6, 2e7)), ("acceleration", (2e7, 2e8, 2e9))):
        for q in qs:
            params = TrackingParams(model=model, process_noise=q)
            t0 = time.process_time()
            tracks = link(fd, params)
            ms = (time.process_time() - t0) / len(fd) * 1e3
            swaps, frags, names = score(tracks, frames, truth)
            pred = tracks.source == "predicted"
            row = {f: i for i, f in enumerate(frames)}
            inv = {nm: k_ for k_, s in names.items() for nm in s}
            errs = [np.hypot(*(truth[row[tracks.frame[r]], inv[tracks.target[r]]] - [tracks.u[r], tracks.v[r]]))
                    for r in np.flatnonzero(pred) if tracks.target[r] in inv]
            err = np.sqrt(np.mean(np.square(errs))) if errs else float("nan")
            print(f"{model:12s} {q:12.0e} | {swaps:5d} {frags:9d} {len(tracks.targets):7d} "
                  f"{len(tracks.static_spots):6d} {int(pred.sum()):9d} {err:13.2f} {ms:9.2f}")


def part2(n_frames, seed=4):
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / FPS
    k = 6
    exposure = np.linspace(-0.25, 0.25, 5) / FPS
    fd, truth, found, blob_cpu = [], [], [], 0.0
    path_rng = np.random.default_rng(seed + 1)
    state = path_rng.bit_generator.state
    for i in range(n_frames):
        path_rng.bit_generator.state = state
        samples = paths(t[i] + exposure, k, path_rng).transpose(1, 0, 2)  # (k, S, 2)
        img = np.full(SHAPE, 45.0, np.float32)
        draw_spots(img, samples, 8.0, 140.0)
        draw_spots(img, np.array([[100.0, 100.0]]), 6.0, 150.0)
        img += rng.normal(0, 3.0, SHAPE).astype(np.float32)
        grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        t0 = time.process_time()
        blobs = detect_blobs(grey)
        blob_cpu += time.process_time() - t0
        fd.append(FrameDetections(i, float(t[i]), blobs.uv))
        found.append(blobs)
        truth.append(samples.mean(axis=1))
    print(f"part 2: {n_frames} rendered 1280x1024 frames, {k} targets (two crossing pairs), 1 reflection, "
          f"detect {blob_cpu / n_frames * 1e3:.2f} ms/frame")
    link_both(fd, found, np.arange(n_frames), np.array(truth), "  ")


def part3(n_frames):
    from tracker.render.standard import standard_trial
    from tracker.render.trial import render_camera

    scene = standard_trial("full")
    for index, cam in enumerate(scene.cameras):
        mask = np.zeros((cam.height, cam.width), np.uint8)
        hull = cv2.convexHull(np.asarray(cam.panel_corners, np.float32).reshape(-1, 2)).astype(np.int32)
        cv2.fillConvexPoly(mask, hull, 1)
        mask = cv2.dilate(mask, np.ones((15, 15), np.uint8)).astype(bool)
        fd, found, truth = [], [], []
        for fr in render_camera(scene, index):
            if fr.calibration:
                continue
            blobs = detect_blobs(fr.image, mask=mask)
            fd.append(FrameDetections(len(fd), fr.time, blobs.uv))
            found.append(blobs)
            truth.append(np.where(fr.visible[:, None], fr.target_uv, 1e6))
            if len(fd) >= n_frames:
                break
        print(f"part 3: standard render camera {index + 1}, {len(fd)} motion frames, {len(scene.targets)} targets")
        link_both(fd, found, np.arange(len(fd)), np.array(truth), "  ")


def part4(seeds, size):
    """The realistic preset: scan, track and name every camera's targets against the render's truth.

    Naming uses the render's true DLT cameras, so the figures are the
    tracking and naming ones whatever the calibration does.
    """
    import tempfile
    from pathlib import Path

    from tracker.render import realistic_trial, render_realistic_trial
    from tracker.stages.naming import name_targets, rename_tracks
    from tracker.camera import TrackParams, track_targets
    from tracker.scan import scan_video

    print(f"part 4: realistic preset ({size}), per seed: tracks per camera (kept + dropped + static spots, both passes) and kept; "
          "names reported; spurious (rows mostly of no marker), identity switches (rows of a second "
          "marker, ≥ 3), fragments (extra names per marker), 2D completeness (visible marker-frames "
          "under the marker's name)")
    for seed in seeds:
        with tempfile.TemporaryDirectory() as folder:
            truth = render_realistic_trial(realistic_trial(seed, size), Path(folder))
            named, raw, kept, dropped, cost = [], [], [], [], 0.0
            for cam, video in zip(truth.cameras, truth.video_paths):
                scan = scan_video(video, cam.name)
                frames = np.flatnonzero(~cam.calibration)
                t0 = time.process_time()
                tracks = track_targets(scan, frames, [], TrackParams())
                cost += (time.process_time() - t0) / len(frames)
                raw.append(len(tracks.targets) + sum(tracks.dropped.values()) + len(tracks.static_spots))
                kept.append(len(tracks.targets))
                dropped.append(dict(tracks.dropped))
                named.append(tracks)
            naming = name_targets([c.dlt() for c in truth.cameras], named, [c.name for c in truth.cameras])
            final = [rename_tracks(t, m) for t, m in zip(named, naming.mapping)]
            spurious, switches, fragments, completeness = realistic_score(truth, final)
        print(f"  seed {seed}: tracks {raw} -> {kept} (dropped {dropped}); {len(naming.cameras_per_target)} names; "
              f"spurious {spurious}, switches {switches}, fragments {fragments}, completeness "
              f"{100 * completeness:.1f} %; track {1000 * cost / len(truth.cameras):.2f} ms/frame")


def realistic_score(truth, tracks_per_camera, tol_px=2.0):
    """Spurious names, identity switches, fragments and 2D completeness of named tracks against the truth."""
    labels: dict[str, list[int]] = {}
    found = visible = 0
    owner_rows = []
    for cam, tracks in zip(truth.cameras, tracks_per_camera):
        measured = tracks.source != "predicted"
        for r in np.flatnonzero(measured):
            f = int(tracks.frame[r])
            d = np.hypot(*(cam.target_uv[f] - [tracks.u[r], tracks.v[r]]).T)
            d[~cam.visible[f]] = np.inf
            k = int(np.argmin(d))
            label = k if d[k] <= tol_px else -1
            labels.setdefault(str(tracks.target[r]), []).append(label)
            owner_rows.append((cam.name, f, label, str(tracks.target[r])))
    owner: dict[int, list[str]] = {}
    spurious = switches = 0
    for name, lab in labels.items():
        values, counts = np.unique(lab, return_counts=True)
        main = int(values[np.argmax(counts)])
        if main < 0:
            spurious += 1
            continue
        owner.setdefault(main, []).append(name)
        switches += int(sum(n >= 3 for v, n in zip(values, counts) if v >= 0 and v != main))
    fragments = sum(len(v) - 1 for v in owner.values()) + sum(k not in owner for k in range(len(truth.target_names)))
    name_of = {k: v[0] for k, v in owner.items()}
    under_name = {(c, f, k) for c, f, k, n in owner_rows if k >= 0 and name_of.get(k) == n}
    for cam in truth.cameras:
        motion = np.flatnonzero(~cam.calibration)
        for f in motion:
            for k in np.flatnonzero(cam.visible[f]):
                visible += 1
                found += (cam.name, int(f), int(k)) in under_name
    return spurious, switches, fragments, found / max(visible, 1)


def third_camera(scene, azimuth_deg, elevation_deg):
    """A camera 280 cm from the structure's centre at 110 frames/s, built from the scene's first camera."""
    from tracker.render import PinholeCamera, look_at

    first = scene.cameras[0]
    aim = scene.structure.points.mean(axis=0)
    azimuth, elevation = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    centre = aim + 280.0 * np.array([np.cos(elevation) * np.cos(azimuth),
                                     np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    model = PinholeCamera(principal_distance_px=first.model.principal_distance_px,
                          principal_point=first.model.principal_point, rotation=look_at(centre, aim), centre=centre)
    return dataclasses.replace(first, name="cam3", model=model, rate_hz=110.0, distractors=np.empty((0, 4)),
                               calibration_start_s=first.calibration_start_s + 0.0031,
                               motion_start_s=first.motion_start_s + 0.0043)


def part5(step_deg):
    """Brightness of single and merged blobs against one target's recent detections, all round the volume.

    A third camera (:func:`third_camera`) looks at ``standard_trial("small", seed=6)`` from every
    ``step_deg`` of azimuth at elevations 10°, 20° and 30°; its motion frames go through
    ``detect_blobs`` (panel masked). By the truth, a blob is a single target's when exactly one
    visible target lies within its diameter (and within 1.5 px), merged when two or more do. A
    target's reference is the brightest (``peak × diameter²``) of its last 5 single detections,
    used when they are steady (faintest ≥ 0.6 × brightest), as the tracker's; a merged blob is
    compared with its nearest target's.
    """
    from tracker.render.standard import standard_trial
    from tracker.render.trial import render_camera

    scene = standard_trial("small", seed=6)
    single, merged, views = [], [], 0
    for elevation in (10.0, 20.0, 30.0):
        for azimuth in np.arange(0.0, 360.0, step_deg):
            cam = third_camera(scene, azimuth, elevation)
            view = dataclasses.replace(scene, cameras=scene.cameras + (cam,))
            mask = np.zeros((cam.height, cam.width), np.uint8)
            hull = cv2.convexHull(np.asarray(cam.panel_corners, np.float32).reshape(-1, 2)).astype(np.int32)
            cv2.fillConvexPoly(mask, hull, 1)
            mask = cv2.dilate(mask, np.ones((15, 15), np.uint8)).astype(bool)
            history: dict[int, list[float]] = {}
            for fr in render_camera(view, len(view.cameras) - 1):
                if fr.calibration:
                    continue
                blobs = detect_blobs(fr.image, mask=mask)
                truth = np.where(fr.visible[:, None], fr.target_uv, np.inf)
                for uv, brightness, diameter in zip(blobs.uv, blobs.peak * blobs.diameter**2, blobs.diameter):
                    d = np.hypot(*(truth - uv).T)
                    near = np.flatnonzero(d <= max(diameter, 1.5))
                    if len(near) == 0:
                        continue
                    k = int(np.argmin(d))
                    last = history.get(k, [])[-5:]
                    reference = max(last) if len(last) == 5 and min(last) >= 0.6 * max(last) else None
                    if len(near) >= 2:
                        if reference is not None:
                            merged.append(brightness / reference)
                    elif d[k] <= 1.5:
                        if reference is not None:
                            single.append(brightness / reference)
                        history.setdefault(k, []).append(brightness)
            views += 1
    single, merged = np.array(single), np.array(merged)
    print(f"part 5: {views} views of a third camera round standard_trial('small', seed=6), brightness / reference:")
    print(f"  single {single.size}: max {single.max():.2f}, 99.9 % {np.quantile(single, 0.999):.2f}, "
          f"99 % {np.quantile(single, 0.99):.2f}")
    if merged.size:
        print(f"  merged {merged.size}: min {merged.min():.2f}, 10 % {np.quantile(merged, 0.1):.2f}, "
              f"median {np.median(merged):.2f}, max {merged.max():.2f}; "
              f"{100 * np.mean(merged > TrackingParams().merge_brightness):.0f} % above merge_brightness")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--targets", type=int, default=8)
    ap.add_argument("--render-frames", type=int, default=100)
    ap.add_argument("--standard-frames", type=int, default=200)
    ap.add_argument("--realistic-seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--realistic-size", choices=("small", "full"), default="small")
    ap.add_argument("--merged-step", type=float, default=0.0, help="part 5's azimuth step, degrees (0: skip)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.seconds:
        part1(args.seconds, args.targets)
    if args.render_frames:
        part2(args.render_frames)
    if args.standard_frames:
        part3(args.standard_frames)
    if args.realistic_seeds:
        part4(args.realistic_seeds, args.realistic_size)
    if args.merged_step:
        part5(args.merged_step)


if __name__ == "__main__":
    main()
