"""``cine3d process`` on realistic renders, with no input but the videos, scored against their truth.

    python -m benchmarks.bench_realistic [--scenes 3] [--seconds 2] [--size full|small] [--codec MJPG|H264] [--placed-beads] [--keep DIR]

Renders ``--scenes`` realistic trials (seeds 0, 1, …; :func:`tracker.render.realistic_trial`)
and the idealized standard trial of the same size and length, runs ``process``
on each with nothing but the videos (no corrections, no JCA file), and
measures, per scene, the figures of issue 8:

- **spurious targets**: reported targets that are not within 2 cm of one true
  target for most of their samples;
- **identity switches**: changes of the true target a reported target sits on
  (within 2 cm) along its samples, plus the extra reported targets a true
  target is split into;
- **coverage**: % of samples seen by ≥ 2 cameras (truth) that have a 3D value
  under the right name, and **3D RMS** (cm, inside the control volume) — the
  reported targets renamed to the true targets they match, then scored by the
  demo's :func:`~tracker.pipeline.demo.compare_with_truth`, as in
  ``bench_process``;
- **time error**: RMS and largest error of every frame's time in
  ``timestamps.csv`` against the render's truth, ms;
- **run time** as a ratio to the run on the standard trial.

With ``--placed-beads`` each realistic scene is run a second time with a
corrections file that places every bead in view at its true position (the
issue's "with CP rows for every bead, calibration succeeds in every scene").

A run that fails says so (``calibration failed: …``, the pipeline's own
message) and the scene's other figures are left out; the benchmark goes on.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

#: A reported target is on a true target when within this distance, cm.
MATCH_CM = 2.0


def render(folder: Path, scene: str, seed: int, size: str, seconds: float, codec: str = "MJPG"):
    """Render (or reuse, if ``folder`` holds one) a trial; return its truth."""
    from tracker.render import load_truth, realistic_trial, render_realistic_trial, render_trial, standard_trial

    if (folder / "truth.json").exists():
        return load_truth(folder)
    if scene == "standard":
        return render_trial(standard_trial(size, motion_seconds=seconds, codec=codec), folder)
    return render_realistic_trial(realistic_trial(seed, size, motion_seconds=seconds, codec=codec), folder)


def bead_rows(truth, path: Path) -> Path:
    """A corrections file placing every bead in view at its true position in each camera's first frame."""
    from tracker.formats.atomic import atomic_write_text

    lines = ["camera,frame,target,u,v"]
    for camera in truth.cameras:
        first = int(np.flatnonzero(camera.calibration)[0])
        for name, (u, v) in zip(truth.structure.names, camera.control_points_uv):
            if 0 <= u <= camera.width - 1 and 0 <= v <= camera.height - 1:
                lines.append(f"{camera.name},{first},{name},{u:.3f},{v:.3f}")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def process(truth, out: Path, corrections: Path | None = None) -> tuple[object | None, float, str]:
    """Run ``process`` on the videos (and a corrections file, if given); (result or None, seconds, failure message or '')."""
    from solver.errors import Cine3dError
    from tracker.corrections import read_corrections
    from tracker.pipeline.options import ProcessOptions
    from tracker.pipeline.process import run_process
    from tracker.trial import TrialFolder

    shutil.rmtree(out, ignore_errors=True)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out, show_progress=False,
                             corrections=None if corrections is None else read_corrections(corrections))
    start = time.perf_counter()
    try:
        result = run_process(options, TrialFolder(out))
    except Cine3dError as error:
        return None, time.perf_counter() - start, f"{_stage_of(str(error))} failed: {error}"
    return result, time.perf_counter() - start, ""


def _stage_of(message: str) -> str:
    lowered = message.lower()
    for word, stage in (("control point", "calibration"), ("calibration", "calibration"), ("structure", "calibration"),
                        ("light", "timing"), ("nam", "naming"), ("track", "tracking")):
        if word in lowered:
            return stage
    return "process"


def match_targets(points, truth) -> dict:
    """Which true target each reported target is, spurious ones, identity switches.

    Parameters
    ----------
    points : Points3D
        ``names`` (P,), ``times`` (T,) s, ``points`` (T, P, 3) cm.
    truth : TrialTruth

    Returns
    -------
    dict
        ``identity`` {reported name: true name or None}, ``spurious``,
        ``switches`` (label changes along reported targets), ``splits``
        (extra reported targets per true target, summed).
    """
    true = truth.target_positions(points.times)  # (T, N, 3)
    distance = np.linalg.norm(points.points[:, :, None, :] - true[:, None, :, :], axis=3)  # (T, P, N)
    finite = np.isfinite(distance).all(axis=2)
    label = np.where(finite, np.argmin(np.nan_to_num(distance, nan=np.inf), axis=2), -1)
    near = np.take_along_axis(np.nan_to_num(distance, nan=np.inf), np.maximum(label, 0)[..., None], axis=2)[..., 0] < MATCH_CM
    label = np.where(finite & near, label, -1)
    identity, switches = {}, 0
    for p, name in enumerate(points.names):
        seen = label[:, p][finite[:, p]]
        on = seen[seen >= 0]
        counts = np.bincount(on, minlength=len(truth.target_names)) if len(on) else np.zeros(len(truth.target_names), int)
        identity[name] = truth.target_names[int(np.argmax(counts))] if len(seen) and counts.max() > len(seen) / 2 else None
        switches += int(np.count_nonzero(np.diff(on))) if len(on) > 1 else 0
    matched = [n for n in identity.values() if n is not None]
    splits = sum(matched.count(n) - 1 for n in set(matched))
    return {"identity": identity, "spurious": sum(n is None for n in identity.values()), "switches": switches, "splits": splits}


def renamed(points, identity: dict, truth) -> SimpleNamespace:
    """The reported 3D points under the true names they match (split targets merged; spurious dropped)."""
    columns = np.full((len(points.times), len(truth.target_names), 3), np.nan)
    for p, name in enumerate(points.names):
        true_name = identity.get(name)
        if true_name is None:
            continue
        q = truth.target_names.index(true_name)
        empty = np.isnan(columns[:, q, 0])
        columns[empty, q] = points.points[empty, p]
    return SimpleNamespace(points=SimpleNamespace(names=tuple(truth.target_names), times=points.times, points=columns), angles=None)


def time_errors_ms(out: Path, truth) -> tuple[float, float, list[str]]:
    """RMS and largest error of the frames' times in ``timestamps.csv``, ms, and the frames off by > 1 ms.

    When the run stopped before writing it, the lights are read again the way
    ``bench_lights`` reads them (the same reader and timeline as ``process``).
    """
    from solver.errors import Cine3dError
    from tracker.trial import TrialFolder

    try:
        timelines = TrialFolder(out).load_timestamps()
    except (Cine3dError, OSError):
        from benchmarks.bench_lights import time_camera

        found = [time_camera(path, camera) for path, camera in zip(truth.video_paths, truth.cameras)]
        return float(np.sqrt(np.mean([f["rms_ms"] ** 2 for f in found]))), max(f["max_ms"] for f in found), []
    errors, off = [], []
    for camera in truth.cameras:
        timeline = timelines[Path(camera.video).stem]
        error = (timeline.time - camera.frame_times) * 1000.0
        error -= np.round(error / 10000.0) * 10000.0  # the clock's 10 s wrap
        flags = timeline.flag
        off += [f"{camera.name} frame {k} {error[k]:+.1f} ms ({flags[k] or 'not flagged'})" for k in np.flatnonzero(np.abs(error) > 1.0)]
        errors.append(error)
    error = np.concatenate(errors)
    error = error[np.isfinite(error)]
    return float(np.sqrt(np.mean(error**2))), float(np.abs(error).max()), off


def score(result, truth, out: Path, seconds: float) -> dict:
    """Every figure of one run."""
    from solver.structure import THESIS_STRUCTURE
    from tracker.pipeline.demo import compare_with_truth

    rms_ms, max_ms, off = time_errors_ms(out, truth)
    figures = {"time_rms_ms": rms_ms, "time_max_ms": max_ms, "time_off": off, "run_s": seconds}
    if result is None or result.points is None:
        return figures
    match = match_targets(result.points, truth)
    comparison = compare_with_truth(renamed(result.points, match["identity"], truth), truth, THESIS_STRUCTURE)
    figures.update(targets=len(result.points.names), spurious=match["spurious"], switches=match["switches"] + match["splits"],
                   coverage=100 * comparison.coverage, rms_cm=comparison.rms_error, samples=len(result.points.times))
    return figures


def _line(name: str, failure: str, f: dict, reference_s: float) -> str:
    timing = f"time error {f['time_rms_ms']:.3f} ms RMS ({f['time_max_ms']:.3f} max)"
    if f["time_off"]:
        timing += "; off by > 1 ms: " + ", ".join(f["time_off"])
    ratio = f"run {f['run_s']:.1f} s = {f['run_s'] / reference_s:.2f} × the standard trial's"
    if failure:
        return f"{name}: {failure}\n    {timing}; stopped after {f['run_s']:.1f} s"
    if "targets" not in f:
        return f"{name}: no 3D targets came out; {timing}; {ratio}"
    return (f"{name}: {f['targets']} targets reported, {f['spurious']} spurious, {f['switches']} identity switches, "
            f"{f['coverage']:.1f} % of samples seen by ≥ 2 cameras have a 3D value, 3D RMS {f['rms_cm']:.4f} cm\n"
            f"    {timing}; {ratio}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=3, help="realistic scenes (seeds 0 … N-1)")
    parser.add_argument("--seconds", type=float, default=2.0, help="motion length, s")
    parser.add_argument("--size", choices=("full", "small"), default="full")
    parser.add_argument("--codec", choices=("MJPG", "H264"), default="MJPG",
                        help="MJPG at JPEG quality 65 (default) or H264 at CRF 26 (needs imageio-ffmpeg)")
    parser.add_argument("--placed-beads", action="store_true",
                        help="also run each realistic scene with a corrections file placing every bead (issue 8: calibration must succeed)")
    parser.add_argument("--keep", type=Path, help="render into this folder and keep it (a later run reuses the renders)")
    args = parser.parse_args()

    folder = args.keep or Path(tempfile.mkdtemp(prefix="cine3d-bench-realistic-"))
    logging.getLogger("tracker").setLevel(logging.ERROR)  # the pipeline's warnings are in each run's report.txt
    runs = [("standard", 0)] + [("realistic", seed) for seed in range(args.scenes)]
    reference_s = None
    for scene, seed in runs:
        name = "standard" if scene == "standard" else f"realistic seed {seed}"
        start = time.perf_counter()
        truth = render(folder / f"{scene}{seed}" / "videos", scene, seed, args.size, args.seconds, args.codec)
        render_s = time.perf_counter() - start
        result, run_s, failure = process(truth, folder / f"{scene}{seed}" / "out")
        figures = score(result, truth, folder / f"{scene}{seed}" / "out", run_s)
        reference_s = reference_s or run_s
        line = _line(name, failure, figures, reference_s) + f" (rendered in {render_s:.1f} s)"
        print(line, flush=True)
        if args.placed_beads and scene == "realistic":
            rows = bead_rows(truth, folder / f"{scene}{seed}" / "beads.csv")
            result, run_s, failure = process(truth, folder / f"{scene}{seed}" / "out_beads", rows)
            figures = score(result, truth, folder / f"{scene}{seed}" / "out_beads", run_s)
            print(_line(f"{name}, every bead placed", failure, figures, reference_s), flush=True)
    print(f"\n{args.size}, {args.seconds:g} s of motion, {args.codec}, {args.scenes} realistic scenes; renders in {folder}")
    if args.keep is None:
        shutil.rmtree(folder)


if __name__ == "__main__":
    main()
