"""Full-size blob detection figures: centroid error, completeness, false detections, ms/frame.

Frames are 1280 × 1024, a dark textured background (level 50, gradient,
Gaussian-smoothed texture of std ``--texture`` grey levels at 6 px scale),
``--targets`` soft discs (``draw_spots``, FWHM 3–20 px, peak 60–180 grey levels
above background, motion blur along a random direction of ``--blur`` × the
diameter), two static distractor spots, Gaussian noise σ. Each configuration
runs on the same frames with the plain aperture centroid and with the Gaussian
refinement.

    python -m benchmarks.bench_blobs [--frames 40] [--targets 12] [--render-frames 60]

A second part runs the project's own standard render
(``tracker.render.standard_trial("full")``: 1280 × 1024, six ≈ 5 px targets,
texture std 8, two distractors, the timing-light panel masked) at noise
σ = 2 and 5 against its exact truth.

Timing is CPU time of this process (``time.process_time``) with OpenCV held to
one thread, so it reads as "ms on one core" even on a shared machine.

    python -m benchmarks.bench_blobs --batch-frames VIDEO_OR_FRAMES.npz [--repeats 3]

times :func:`detect_blobs` frame by frame against :func:`detect_blobs_batch`
in batches of 4, 8 and 16 on the same frames, in one run, repeated, and checks
that every frame's blobs are the same both ways. The frames are 100 motion
frames of a video (e.g. ``cam2.mkv`` of a ``bench_process --keep DIR`` render,
the panel masked) or an ``.npz`` with ``frames`` (B, H, W) uint8 and
optionally ``mask`` (H, W) bool.

    python -m benchmarks.bench_blobs --busy 40

measures markers on busy backgrounds (:mod:`tracker.render.busy`): a 7 px
marker 4–8 px from a bright step (on its dark side and on its bright side),
on a brick photograph, fuzzy pom-poms (fibres; evenly lit or from one side)
on a flat background and 7 px from a step.

    python -m benchmarks.bench_blobs --realistic small [--seeds 0,1,2] [--motion 2.5] [--render-frames 250]

measures centroids against the truth of realistic scenes
(:mod:`tracker.render.realistic`, frames through JPEG at quality 65 as its
MJPEG writer), and how many detections per frame the static spots of the
frames (:mod:`tracker.tracking.static_spots`) take away.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tracker.blobs import BlobParams
from tracker.blobs.detect import detect_blobs, detect_blobs_batch
from tracker.lights import PanelLocation, panel_mask
from tracker.render.busy import brick_crop, pompom, step_edge
from tracker.render.spots import draw_spots

SHAPE = (1024, 1280)


def frame(rng, sigma, n, texture, blur):
    h, w = SHAPE
    tex = cv2.GaussianBlur(rng.normal(0, 1, SHAPE).astype(np.float32), (0, 0), 6.0)
    tex *= texture / tex.std()
    yy, xx = np.mgrid[0:h, 0:w]
    img = (50 + tex + 10 * xx / w + 5 * yy / h).astype(np.float32)
    pts: list[np.ndarray] = []
    while len(pts) < n + 2:
        p = rng.uniform([30, 30], [w - 30, h - 30])
        if all(np.hypot(*(p - q)) > 40 for q in pts):
            pts.append(p)
    centres, spots = np.array(pts[:n]), np.array(pts[n:])
    diam = rng.uniform(3, 20, n)
    peak = rng.uniform(60, 180, n)
    ang = rng.uniform(0, np.pi, n)
    s = np.linspace(-0.5, 0.5, 9)
    direction = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    samples = centres[:, None, :] + ((blur * diam)[:, None, None] * s[None, :, None]) * direction[:, None, :]
    draw_spots(img, samples, diam, peak)
    draw_spots(img, spots, 6.0, 150.0)
    img += rng.normal(0, sigma, SHAPE).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), samples.mean(axis=1), spots


def run(sigma, frames, n, texture, blur, seed=1):
    rng = np.random.default_rng(seed)
    images = [frame(rng, sigma, n, texture, blur) for _ in range(frames)]
    out = {}
    for refine in ("centroid", "gaussian"):
        params = BlobParams(refine=refine)
        errs, found, false, cpu = [], 0, 0, 0.0
        for img, truth, spots in images:
            t0 = time.process_time()
            blobs = detect_blobs(img, params)
            cpu += time.process_time() - t0
            d, _ = cKDTree(blobs.uv).query(truth)
            hit = d < 1.5
            found += int(hit.sum())
            errs.append(d[hit])
            d_all, _ = cKDTree(np.vstack([truth, spots])).query(blobs.uv)
            false += int((d_all > 3.0).sum())
        e = np.concatenate(errs)
        out[refine] = (np.sqrt(np.mean(e**2)), np.percentile(e, 99), found / (frames * n), false / frames,
                       cpu / frames * 1e3)
    return out


def standard_render(sigma, n_frames):
    """RMS, p99, found, false/frame and ms/frame on the standard render's first motion frames."""
    from tracker.render.standard import standard_trial
    from tracker.render.trial import render_camera

    scene = standard_trial("full", noise_sigma=sigma)
    cam = scene.cameras[0]
    mask = panel_mask((cam.height, cam.width), PanelLocation.from_corners(cam.panel_corners))
    errs, found, total, false, cpu, n = [], 0, 0, 0, 0.0, 0
    for fr in render_camera(scene, 0):
        if fr.calibration:
            continue
        t0 = time.process_time()
        blobs = detect_blobs(fr.image, mask=mask)
        cpu += time.process_time() - t0
        truth = fr.target_uv[fr.visible]
        n += 1
        total += len(truth)
        if len(blobs) and len(truth):
            d, _ = cKDTree(blobs.uv).query(truth)
            hit = d < 1.5
            found += int(hit.sum())
            errs.append(d[hit])
        if len(blobs):
            known = np.vstack([truth, cam.distractors[:, :2]])
            d_all, _ = cKDTree(known).query(blobs.uv)
            false += int((d_all > 3.0).sum())
        if n >= n_frames:
            break
    e = np.concatenate(errs)
    return np.sqrt(np.mean(e**2)), np.percentile(e, 99), found / total, false / n, cpu / n * 1e3, n


def busy_case(rng, case, centre):
    """One 128 × 128 frame (float32) of a busy-background ``case`` with its marker at ``centre``."""
    kind, _, arg = case.partition(" ")
    if kind == "edge":  # a 7 px marker, a 110-grey-level step ``arg`` px from its centre
        img = step_edge((128, 128), centre, float(arg), rng.uniform(0, 2 * np.pi))
        draw_spots(img, centre[None], 7.0, 150.0)
    elif kind == "bright-side":  # on the bright side of the step, the dark region beyond it
        img = step_edge((128, 128), centre, float(arg), rng.uniform(0, 2 * np.pi), dark=150.0, bright=40.0)
        draw_spots(img, centre[None], 7.0, 100.0)
    elif kind == "brick":  # brick photograph, texture std ``arg`` grey levels
        img = brick_crop(rng, std=float(arg))
        draw_spots(img, centre[None], 7.0, 150.0)
    else:  # pompom flat|edge even|side: 9 px, fibres, 7 px from a step or not, light from one side or not
        where, light = arg.split()
        img = np.full((128, 128), 40.0, np.float32) if where == "flat" else step_edge(
            (128, 128), centre, 7.0, rng.uniform(0, 2 * np.pi))
        pompom(img, centre, 4.5, 160.0, rng, None if light == "even" else 90.0)
    return img


BUSY_CASES = ("edge 4", "edge 5", "edge 6", "edge 8", "bright-side 5", "brick 6", "brick 12",
              "pompom flat even", "pompom edge even", "pompom flat side", "pompom edge side")


def busy_backgrounds(frames):
    """Per case of BUSY_CASES: RMS, max error px, found, other blobs per frame, diameter spread (std/mean).

    Each with ``BlobParams()`` and with ``BlobParams(follow_steps=False)``.
    """
    print(f"busy backgrounds, {frames} frames of 128x128 per case, noise 2:")
    print("case | follow_steps | RMS px | max px | found | other blobs/frame | diameter std/mean")
    for case, follow in ((c, f) for c in BUSY_CASES for f in (True, False)):
        params = BlobParams(follow_steps=follow)
        rng = np.random.default_rng(11)
        errors, diameters, others = [], [], 0
        for _ in range(frames):
            centre = np.array([64.3, 63.7]) + rng.uniform(-0.5, 0.5, 2)
            img = busy_case(rng, case, centre) + rng.normal(0, 2.0, (128, 128))
            blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8), params)
            d = np.hypot(*(blobs.uv - centre).T) if len(blobs) else np.array([np.inf])
            if d.min() < 3:
                errors.append(d.min())
                diameters.append(blobs.diameter[d.argmin()])
            others += int((d >= 3).sum())
        e = np.array(errors) if errors else np.array([np.nan])
        print(f"{case} | {follow} | {np.sqrt(np.mean(e**2)):.3f} | {e.max():.3f} | {100 * len(e) / frames:.0f} % | "
              f"{others / frames:.2f} | {np.std(diameters) / np.mean(diameters) if diameters else np.nan:.3f}")


def realistic(size, seeds, n_frames, motion_s, cameras):
    """Centroid error and detections per frame on realistic scenes, with and without ``follow_steps``."""
    from tracker.render.lab import LabCamera
    from tracker.render.realistic import realistic_trial

    print(f"realistic {size}, {motion_s} s of motion, first {n_frames} motion frames, JPEG quality 65:")
    print("seed camera follow_steps | frames | found | RMS px | p95 px | blobs/frame | static spots | left/frame | "
          "targets on a spot")
    for seed in seeds:
        lab = realistic_trial(seed, size, motion_seconds=motion_s)
        for index in range(min(cameras, len(lab.scene.cameras))):
            camera = LabCamera(lab, index)
            setup = camera.camera
            mask = panel_mask((setup.height, setup.width), PanelLocation.from_corners(setup.panel_corners))
            frames, truths = [], []
            for k in range(setup.calibration_frames, min(len(camera.times), setup.calibration_frames + n_frames)):
                fr = camera.frame(k)
                jpeg = cv2.imencode(".jpg", fr.image, [cv2.IMWRITE_JPEG_QUALITY, 65])[1]
                frames.append(cv2.imdecode(jpeg, cv2.IMREAD_GRAYSCALE))
                truths.append(fr.target_uv[fr.visible])
            for follow in (True, False):
                blobs = [b for s in range(0, len(frames), 16)
                         for b in detect_blobs_batch(frames[s : s + 16], BlobParams(follow_steps=follow), mask)]
                realistic_row(f"{seed} {index + 1} {follow}", blobs, truths, camera.times[setup.calibration_frames :])


def realistic_row(name, blobs, truths, times):
    """One row of :func:`realistic`: the frames' ``blobs`` against ``truths`` (per frame (n, 2) px)."""
    from tracker.tracking import StaticParams, at_static_spots, static_spots

    uvs = [b.uv for b in blobs]
    spots = static_spots(uvs, times[: len(blobs)])
    flags = at_static_spots(uvs, spots, StaticParams().radius_px)
    errors, total, on_spot = [], 0, 0
    for b, truth, flag in zip(blobs, truths, flags):
        total += len(truth)
        if len(b) and len(truth):
            d, j = cKDTree(b.uv).query(truth)
            errors.append(d[d < 3])
            on_spot += int(flag[j[d < 3]].sum())
    e = np.concatenate(errors)
    print(f"{name} | {len(blobs)} | {100 * len(e) / total:.1f} % | {np.sqrt(np.mean(e**2)):.3f} | "
          f"{np.percentile(e, 95):.3f} | {np.mean([len(b) for b in blobs]):.1f} | {len(spots)} | "
          f"{np.mean([(~f).sum() for f in flags]):.1f} | {on_spot}")


BLOB_FIELDS = ("uv", "diameter", "peak", "elongation", "flux", "contrast", "noise_sigma")


def largest_difference(batched, alone):
    """Largest |Δuv| px and relative difference of the other fields; inf if the blob counts differ."""
    if len(batched) != len(alone):
        return np.inf, np.inf
    duv = float(np.abs(batched.uv - alone.uv).max(initial=0.0))
    rel = max(
        float(np.max(np.abs(np.subtract(getattr(batched, f), getattr(alone, f)))
                     / np.maximum(np.abs(getattr(alone, f)), 1e-300), initial=0.0))
        for f in BLOB_FIELDS[1:]
    )
    return duv, rel


def batch_frames(path, count: int = 100, first: int = 300, step: int = 3):
    """Frames (list of (H, W) uint8) and mask for :func:`batch_timing`.

    From an ``.npz`` (``frames``, optional ``mask``), or from a video: every
    ``step``-th frame from ``first`` on (the motion, past the calibration
    sequence), ``count`` of them, with the timing-light panel masked.
    """
    if str(path).endswith(".npz"):
        data = np.load(path)
        return [np.ascontiguousarray(f) for f in data["frames"]], data.get("mask")
    from tracker.lights import find_panel
    from tracker.video import VideoReader

    frames = []
    with VideoReader(path) as video:
        for index, grey in video.frames():
            if index == 0:
                mask = panel_mask(grey.shape, find_panel(grey))
            if index >= first and (index - first) % step == 0:
                frames.append(grey)
            if len(frames) == count:
                break
    return frames, mask


def batch_timing(path, repeats, sizes=(4, 8, 16)):
    """ms/frame of detect_blobs frame by frame and of detect_blobs_batch per batch size, and equality."""
    frames, mask = batch_frames(path)
    alone = [detect_blobs(f, mask=mask) for f in frames]
    same, duv, rel = True, 0.0, 0.0
    for size in sizes:
        batched = [
            b for s in range(0, len(frames), size) for b in detect_blobs_batch(frames[s : s + size], mask=mask)
        ]
        for got, expected in zip(batched, alone):
            d = largest_difference(got, expected)
            duv, rel = max(duv, d[0]), max(rel, d[1])
            same &= all(np.array_equal(getattr(got, f), getattr(expected, f)) for f in BLOB_FIELDS)
    print(f"{len(frames)} frames {frames[0].shape[1]}x{frames[0].shape[0]}, "
          f"{sum(map(len, alone)) / len(frames):.1f} blobs/frame; batch vs alone: bit-identical {same}, "
          f"max |duv| {duv:.1e} px, max rel {rel:.1e}")
    print("run | per frame ms | " + " | ".join(f"batch {s} ms (ratio)" for s in sizes))
    for run in range(repeats):
        t0 = time.process_time()
        for f in frames:
            detect_blobs(f, mask=mask)
        single = (time.process_time() - t0) / len(frames) * 1e3
        row = [f"{single:.2f}"]
        for size in sizes:
            t0 = time.process_time()
            for s in range(0, len(frames), size):
                detect_blobs_batch(frames[s : s + size], mask=mask)
            ms = (time.process_time() - t0) / len(frames) * 1e3
            row.append(f"{ms:.2f} ({ms / single:.2f})")
        print(f"{run + 1} | " + " | ".join(row))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--targets", type=int, default=12)
    ap.add_argument("--render-frames", type=int, default=60)
    ap.add_argument("--batch-frames", help="time batches on 100 frames of this video, or of this .npz (frames, mask), only")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--busy", type=int, metavar="FRAMES", help="only the busy-background cases, FRAMES each")
    ap.add_argument("--realistic", metavar="SIZE", choices=("small", "full"), help="only realistic scenes")
    ap.add_argument("--seeds", default="0,1,2", help="realistic scenes' seeds")
    ap.add_argument("--motion", type=float, default=2.5, help="realistic scenes' motion, s")
    ap.add_argument("--cameras", type=int, default=2, help="realistic scenes' cameras measured")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.batch_frames:
        batch_timing(args.batch_frames, args.repeats)
        return
    if args.busy:
        busy_backgrounds(args.busy)
        return
    if args.realistic:
        seeds = [int(x) for x in args.seeds.split(",")]
        realistic(args.realistic, seeds, args.render_frames, args.motion, args.cameras)
        return
    print(f"{args.frames} frames 1280x1024, {args.targets} targets + 2 distractors per frame")
    print("sigma texture blur refine   | rms px  p99 px  found   false/frame  ms/frame")
    for sigma in (2.0, 5.0):
        for texture, blur in ((3.0, 0.0), (3.0, 0.5), (0.0, 0.0), (6.0, 0.0)):
            res = run(sigma, args.frames, args.targets, texture, blur)
            for refine, (rms, p99, found, false, ms) in res.items():
                print(f"{sigma:5.1f} {texture:7.1f} {blur:4.1f} {refine:9s}| {rms:6.3f} {p99:7.3f} "
                      f"{100 * found:6.2f}% {false:11.2f} {ms:9.2f}")
    if args.render_frames:
        print("standard render (full), camera 1, first motion frames:")
        for sigma in (2.0, 5.0):
            rms, p99, found, false, ms, n = standard_render(sigma, args.render_frames)
            print(f"  sigma {sigma}: {n} frames, rms {rms:.3f} px, p99 {p99:.3f} px, found {100 * found:.2f}%, "
                  f"false {false:.2f}/frame, {ms:.2f} ms/frame")


if __name__ == "__main__":
    main()
