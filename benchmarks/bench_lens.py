"""3D accuracy with lenses: measured on a board (``cine3d lens``) or fitted from the structure alone.

    python -m benchmarks.bench_lens [--size full|small] [--seconds 1] [--keep DIR] [--only action|barrel|poses]

Two trials, each rendered with the lens and without it (the same trial,
same seed, for the reference error):

1. **Action camera**: the standard trial with a third camera
   (:func:`tracker.render.action.with_action_camera`: 90° horizontal field,
   f = 640 px at 1280 × 1024, k1 = −0.25, k2 = 0.08, 85 cm from the volume's
   centre). Its lens is measured by ``cine3d lens`` on a rendered board
   video of the same camera (:mod:`tracker.render.board`, 9 × 7 squares of
   25 mm, 60 frames) and given to ``process --lens cam3=LENS.json``; then the
   same trial is processed with the lens terms fitted from the structure
   alone, twice: automatically (the control points named through fitted lens
   terms, :mod:`tracker.identify.distorted`), and with cam3's twelve control
   points placed in the corrections file (from the render's truth: what a
   person does when told to).
2. **k1 = −0.2** on both cameras of the standard trial: each camera's lens
   from its own board video, and from the structure alone.
3. **Random poses** (``--poses``, no video): wide-lens cameras drawn at
   random around the structure, their control points identified from noisy
   image points; how many are named right, refused, misnamed.

Each figure is the 3D RMS error inside the control volume against the
render's truth (:func:`tracker.pipeline.demo.compare_with_truth`), cm.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def _render(scene, folder: Path):
    from tracker.render import render_trial

    if (folder / "truth.json").exists():
        from tracker.render import load_truth

        return load_truth(folder)
    return render_trial(scene, folder)


def _measure_lens(camera, folder: Path, frames: int):
    """``cine3d lens`` on a board video of ``camera``: (LensFile path, LensCalibration, true lens)."""
    from tracker.render.board import BoardFilm, render_board_video
    from tracker.pipeline.lens import run_lens

    film = BoardFilm(camera.model, camera.width, camera.height, frames=frames, seed=7)
    video = folder / f"{camera.name}_board.mkv"
    truth = render_board_video(film, video)
    out = folder / f"{camera.name}_lens.json"
    found = run_lens(video, film.board_spec, "pinhole", out)
    print(f"  python -m tracker.cli lens {video.name} --board {film.board_spec} --out {out.name}")
    true = truth.lens.named_terms
    print(f"    {camera.name}: k1 {found.lens.named_terms['k1']:.4f} (true {true['k1']:g}), "
          f"k2 {found.lens.named_terms['k2']:.4f} (true {true['k2']:g}), f {found.lens.fx:.1f} px "
          f"(true {truth.lens.fx:g}), {found.rms_px:.3f} px RMS, {len(found.frames_used)} views")
    return out, found


def _process(truth, folder: Path, lens_files=(), placed=()):
    """3D RMS (cm) of ``process`` on the rendered trial, with ``--lens`` files and placed control points."""
    from tracker.corrections import read_corrections
    from tracker.formats.lens_json import read_lens_json
    from tracker.pipeline.demo import compare_with_truth, write_demo_inputs
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    folder.mkdir(parents=True, exist_ok=True)
    corrections, _ = write_demo_inputs(folder, truth)
    if placed:
        rows = []
        for camera in truth.cameras:
            if camera.name in placed:
                first = int(camera.calibration.nonzero()[0][0])
                rows += [f"{camera.name},{first},{name},{u:.3f},{v:.3f}"
                         for name, (u, v) in zip(truth.structure.names, camera.control_points_uv)]
        with open(corrections, "a") as handle:
            handle.write("\n".join(rows) + "\n")
    names = [Path(v).stem for v in truth.video_paths]
    lenses = tuple(read_lens_json(dict(lens_files)[n]) if n in dict(lens_files) else None for n in names)
    out = folder / "out"
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out, show_progress=False,
                             corrections=read_corrections(corrections), lenses=lenses if lens_files else ())
    result = run_process(options, TrialFolder(out))
    models = ", ".join(f"{n} {f.model}" for n, f in zip(names, result.lenses))
    return compare_with_truth(result, truth, options.structure).rms_error, models


def _action(args, root: Path) -> None:
    from tracker.render import standard_trial
    from tracker.render.action import with_action_camera

    print("action camera (cam3: f = half the width, k1 -0.25, k2 0.08), three cameras:")
    base = standard_trial(args.size, seed=0, motion_seconds=args.seconds)
    lensed = with_action_camera(base, -0.25, 0.08)
    plain = with_action_camera(base, 0.0, 0.0)
    truth = _render(lensed, root / "action" / "videos")
    lens_file, _ = _measure_lens(lensed.cameras[2], root / "action", args.board_frames)
    board, models = _process(truth, root / "action" / "board", [("cam3", lens_file)])
    print(f"    process --lens cam3=LENS.json: 3D RMS {board:.4f} cm ({models})")
    automatic, models = _process(truth, root / "action" / "automatic")
    print(f"    structure alone, automatic (no lens file, no placed points): 3D RMS {automatic:.4f} cm "
          f"({models})")
    structure, models = _process(truth, root / "action" / "structure", placed=("cam3",))
    print(f"    structure alone (cam3's control points placed): 3D RMS {structure:.4f} cm ({models})")
    reference, _ = _process(_render(plain, root / "action_plain" / "videos"), root / "action_plain")
    print(f"    the same trial without distortion: 3D RMS {reference:.4f} cm")
    print(f"    ratios to it: board {board / reference:.2f}, automatic {automatic / reference:.2f}, "
          f"placed {structure / reference:.2f}")


def _barrel(args, root: Path) -> None:
    from tracker.render import standard_trial

    print("k1 -0.2 on both cameras, the standard trial:")
    lensed = standard_trial(args.size, seed=0, motion_seconds=args.seconds, distortion=(-0.2, 0.0))
    plain = standard_trial(args.size, seed=0, motion_seconds=args.seconds)
    truth = _render(lensed, root / "barrel" / "videos")
    files = [(camera.name, _measure_lens(camera, root / "barrel", args.board_frames)[0]) for camera in lensed.cameras]
    board, models = _process(truth, root / "barrel" / "board", files)
    print(f"    process --lens (both cameras): 3D RMS {board:.4f} cm ({models})")
    structure, models = _process(truth, root / "barrel" / "structure")
    print(f"    structure alone: 3D RMS {structure:.4f} cm ({models})")
    reference, _ = _process(_render(plain, root / "barrel_plain" / "videos"), root / "barrel_plain")
    print(f"    the same trial without distortion: 3D RMS {reference:.4f} cm")
    print(f"    ratios to it: board {board / reference:.2f}, structure {structure / reference:.2f}")


def wide_lens_camera(rng, points):
    """A wide lens close to the structure: f 0.4-0.6 x 1280 px, 70-110 cm away, k1 -0.35..-0.1, k2 0..0.1.

    Parameters
    ----------
    rng : numpy.random.Generator
    points : ndarray of shape (M, 3)
        The structure, cm.

    Returns
    -------
    DLTCamera
        With the ``LensDistortion`` about its principal point.
    """
    import numpy as np

    from solver import DLTCamera, LensDistortion
    from tracker.render.cameras import look_at

    target = points.mean(axis=0) + rng.uniform(-5, 5, 3)
    azimuth, elevation = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(-20, 50))
    centre = target + rng.uniform(70, 110) * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    f_px = rng.uniform(0.4, 0.6) * 1280
    pp = np.array([640.0, 512.0]) + rng.uniform(-20, 20, 2)
    rotation = look_at(centre, target, roll_deg=rng.uniform(-10, 10))
    ideal = DLTCamera.from_pinhole([[f_px, 0, pp[0]], [0, f_px, pp[1]], [0, 0, 1]], rotation, -rotation @ centre)
    lens = LensDistortion(tuple(pp), f_px, k1=rng.uniform(-0.35, -0.1), k2=rng.uniform(0.0, 0.1))
    return DLTCamera.from_coefficients(ideal.coefficients, distortion=lens)


def random_pose(seed: int):
    """One wide-lens camera at a random pose seeing the thesis structure, with noise, hidden beads, spurious points.

    Returns
    -------
    image : ndarray of shape (N, 2)
        The seen beads' noisy pixels, then 0–2 spurious points, px.
    truth : ndarray of shape (12, 2)
        Every bead's true pixel, px.
    seen : ndarray of shape (12,), bool
    noise : float
        The pixel noise's standard deviation, px.
    """
    import numpy as np

    from solver import THESIS_STRUCTURE, project

    points = THESIS_STRUCTURE.points
    rng = np.random.default_rng(seed)
    truth = project(wide_lens_camera(rng, points), points)
    noise = rng.uniform(0.03, 0.3)
    seen = rng.permutation(12) >= int(rng.integers(0, 3))
    spurious = rng.uniform(truth.min(axis=0) - 40, truth.max(axis=0) + 40, (int(rng.integers(0, 3)), 2))
    return np.concatenate([truth[seen] + rng.normal(0, noise, (seen.sum(), 2)), spurious]), truth, seen, noise


def _poses(args) -> None:
    """Control points of wide-lens cameras at random poses named from the structure alone (no video)."""
    import numpy as np

    from solver import THESIS_STRUCTURE, CalibrationError
    from tracker.identify.identify import identify_control_points

    counts = {"right": 0, "refused": 0, "misnamed": 0}
    for seed in range(args.poses):
        image, truth, seen, noise = random_pose(seed)
        try:
            found = identify_control_points(image, THESIS_STRUCTURE)
        except CalibrationError:
            counts["refused"] += 1
            continue
        named = found.matched
        right = not (named & ~seen).any() and np.all(np.abs(found.uv[named] - truth[named]) < 4 * noise)
        counts["right" if right else "misnamed"] += 1
    print(f"wide-lens cameras at {args.poses} random poses (f 0.4-0.6 x 1280 px, 70-110 cm, k1 -0.35..-0.1, "
          f"k2 0..0.1, noise 0.03-0.3 px, 0-2 hidden, 0-2 spurious): {counts['right']} named right, "
          f"{counts['refused']} refused, {counts['misnamed']} misnamed")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("small", "full"), default="full")
    parser.add_argument("--seconds", type=float, default=1.0, help="motion length, s")
    parser.add_argument("--board-frames", type=int, default=60, help="frames of each board video")
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it (a later run reuses the renders)")
    parser.add_argument("--only", choices=("action", "barrel", "poses"), help="run one part")
    parser.add_argument("--poses", type=int, default=40, help="random wide-lens poses identified")
    args = parser.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        if args.only in (None, "action"):
            _action(args, root)
        if args.only in (None, "barrel"):
            _barrel(args, root)
        if args.only in (None, "poses"):
            _poses(args)
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
