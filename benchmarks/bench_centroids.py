"""2D centroid error of the realistic preset's targets against the render's truth, per camera and target, by cause.

    python -m benchmarks.bench_centroids [--size small|full] [--frames 40] [--seeds 0,1,2] [--even-light] [--raw]

Renders the first ``--frames`` motion frames of each camera of each scene
(:func:`tracker.render.realistic_trial`, 1.2 s of motion), through JPEG at
the scene's quality 65 unless ``--raw``, runs :func:`detect_blobs_batch`
(batches of 16, the scan's), matches each visible target to the nearest
blob within 3 px and prints per camera and target: the mean error vector
(bias, px), its component along the key light's direction in the image
(+ = towards the light), the scatter about the mean and the RMS. The
causes are told apart by switching one off: ``--even-light`` draws every
pom-pom with the light's one-sided part removed (the same mean level),
``--raw`` skips the compression; the targets on the shoe (A, B: dark shoe,
bare skin, the sole) against those on the shank (C–F) show the background's
part; the blur column is the target's image travel during the exposure.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tracker.blobs import BlobParams, detect_blobs_batch
from tracker.lights import PanelLocation, panel_mask


def even_light() -> None:
    """Draw every pom-pom without the one-sided part of the light (at the side-lit ball's mean level)."""
    import tracker.render.subject as subject

    side_lit = subject._pom_pom

    def evenly_lit(centre, radius, look, origin, rays, axes, light):
        flat = dict(light, direction=np.zeros(3, np.float32))
        alpha, grey, depth = side_lit(centre, radius, look, origin, rays, axes, flat)
        mean = (light["ambient"] + light["key"] * 0.85) / (light["ambient"] + light["key"] * 0.7)
        return alpha, grey * np.float32(mean), depth

    subject._pom_pom = evenly_lit


def camera_rows(lab, index: int, frames: int, raw: bool) -> list[tuple]:
    """(camera, target, du, dv, along the light, blur px) of one camera's matched targets."""
    from tracker.render.lab import LabCamera
    from tracker.render.motion import target_positions

    camera = LabCamera(lab, index)
    setup = camera.camera
    mask = panel_mask((setup.height, setup.width), PanelLocation.from_corners(setup.panel_corners))
    images, truths = [], []
    for k in range(setup.calibration_frames, min(len(camera.times), setup.calibration_frames + frames)):
        frame = camera.frame(k)
        image = frame.image
        if not raw:
            jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, lab.quality or 65])[1]
            image = cv2.imdecode(jpeg, cv2.IMREAD_GRAYSCALE)
        images.append(image)
        truths.append((camera.times[k], frame.target_uv, frame.visible))
    blobs = [b for s in range(0, len(images), 16) for b in detect_blobs_batch(images[s : s + 16], BlobParams(), mask)]
    model, rows = setup.model, []
    light = lab.light["direction"].astype(float)
    for found, (t, uv, visible) in zip(blobs, truths):
        if not len(found):
            continue
        ends = target_positions(lab.scene.bodies, lab.scene.targets, [t - setup.exposure_s / 2, t + setup.exposure_s / 2])
        middle = ends.mean(axis=0)
        towards = model.project(middle + light) - model.project(middle)
        towards /= np.linalg.norm(towards, axis=1, keepdims=True)
        blur = np.linalg.norm(model.project(ends[1]) - model.project(ends[0]), axis=1)
        tree = cKDTree(found.uv)
        for i in np.flatnonzero(visible):
            distance, j = tree.query(uv[i])
            if distance < 3:
                error = found.uv[j] - uv[i]
                rows.append((index, i, error[0], error[1], float(error @ towards[i]), blur[i]))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("small", "full"), default="small")
    parser.add_argument("--frames", type=int, default=40, help="motion frames per camera")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--even-light", action="store_true", help="pom-poms without the light's one-sided part")
    parser.add_argument("--raw", action="store_true", help="frames before compression")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    from tracker.render.realistic import realistic_trial

    if args.even_light:
        even_light()
    print(f"realistic {args.size}, first {args.frames} motion frames, {'raw' if args.raw else 'JPEG'}, "
          f"{'even' if args.even_light else 'one-sided'} light on the pom-poms")
    print("seed camera target | n | bias du dv px | along light px | scatter px | RMS px | blur px")
    everything = []
    for seed in (int(s) for s in args.seeds.split(",")):
        lab = realistic_trial(seed, args.size, motion_seconds=1.2)
        names = [t.name for t in lab.scene.targets]
        for index in range(len(lab.scene.cameras)):
            rows = np.array(camera_rows(lab, index, args.frames, args.raw)).reshape(-1, 6)
            for target in range(len(names)):
                r = rows[rows[:, 1] == target]
                if not len(r):
                    continue
                bias, scatter = r[:, 2:4].mean(axis=0), np.hypot(*r[:, 2:4].std(axis=0))
                print(f"{seed} {index + 1} {names[target]} | {len(r)} | {bias[0]:+.3f} {bias[1]:+.3f} | "
                      f"{r[:, 4].mean():+.3f} | {scatter:.3f} | {np.sqrt((r[:, 2:4] ** 2).sum(1).mean()):.3f} | "
                      f"{r[:, 5].mean():.1f}")
            everything.append(np.column_stack([np.full(len(rows), seed), rows]))
    r = np.concatenate(everything)
    shoe = np.isin(r[:, 2], [0, 1])
    rms = lambda m: np.sqrt((r[m, 3:5] ** 2).sum(1).mean())  # noqa: E731
    print(f"all: RMS {rms(np.ones(len(r), bool)):.3f} px (A, B {rms(shoe):.3f}; C-F {rms(~shoe):.3f}), "
          f"mean along the light {r[:, 5].mean():+.3f} px")


if __name__ == "__main__":
    main()
