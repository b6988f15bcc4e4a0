"""``cine3d demo``: render a trial, process it, say how close it came.

``--scene standard`` (default) renders the standard trial, ``--scene
realistic`` the same trial filmed in a lab room
(:func:`tracker.render.realistic_trial`: posters and clutter, a bare leg and
a dark shoe, a second leg passing in front of one camera, mains flicker,
noise, MJPEG at quality 65).

The standard trial (:func:`tracker.render.standard_trial`): two
unsynchronized cameras at different rates (``--cameras N``: 2 to 6, by
:func:`tracker.render.multi_camera_trial`), the calibration sequence then the
motion, six targets on foot and shank, timing lights. The demo writes, as a
person would once, a corrections file that names the six targets in the
first motion frame of camera 1 and a JCA file that gives their roles, then
runs ``process`` with them and compares the result with the render's truth.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.jca import ankle_angles
from tracker.corrections import read_corrections
from tracker.errors import InputError
from tracker.formats.atomic import atomic_write_text
from tracker.formats.jca_toml import read_jca_toml
from tracker.stages.validate import outside_volume
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.pool import camera_pool
from tracker.pipeline.process import run_process

log = logging.getLogger(__name__)

__all__ = ["DemoOptions", "DemoComparison", "compare_with_truth", "write_demo_inputs", "render_demo_trial", "run_demo"]


@dataclass(frozen=True)
class DemoComparison:
    """How the processed trial compares with the render's truth.

    Attributes
    ----------
    rms_error : float
        3D RMS error over all samples inside the control volume (structure unit).
    rms_error_all : float
        The same over every sample.
    per_target : dict
        ``{name: RMS error}``.
    coverage : float
        Fraction of base samples where the truth has the target visible in
        ≥ 2 cameras and a 3D value came out.
    invented : int
        3D values at times fewer than two cameras saw the target.
    angle_rms_deg : dict
        ``{angle: RMS difference}`` of the filtered angles from the angles
        of the true trajectories.
    unknown : tuple of str
        Reported targets the render does not have (not scored).
    """

    rms_error: float
    rms_error_all: float
    per_target: dict
    coverage: float
    invented: int
    angle_rms_deg: dict
    unknown: tuple = ()


def _rms(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if len(values) else float("nan")


def _seen_by_two(truth, times: np.ndarray) -> np.ndarray:
    """(T, P) True where the truth had the target visible to ≥ 2 cameras at ``times``."""
    counts = 0
    for camera in truth.cameras:
        frame_times = camera.frame_times
        motion = ~camera.calibration
        t = frame_times[motion]
        visible = camera.visible[motion]
        order = np.argsort(t)
        t, visible = t[order], visible[order]
        before = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
        after = np.clip(before + 1, 0, len(t) - 1)
        inside = (times >= t[0]) & (times <= t[-1])
        counts = counts + (visible[before] & visible[after] & inside[:, None]).astype(int)
    return counts >= 2


def compare_with_truth(result, truth, structure, jca=None) -> DemoComparison:
    """Compare a ``process`` result with the render's truth (targets the render does not have are listed, not scored)."""
    points = result.points
    known = [p for p, n in enumerate(points.names) if n in truth.target_names]
    names = tuple(points.names[p] for p in known)
    order = [truth.target_names.index(n) for n in names]
    true = truth.target_positions(points.times)[:, order, :]
    measured = points.points[:, known, :]
    error = np.linalg.norm(measured - true, axis=2)  # (T, P)
    inside = outside_volume(true, structure) == 0
    seen = _seen_by_two(truth, points.times)[:, order]
    has = np.isfinite(measured[..., 0])
    angle_rms = {}
    if jca is not None and result.angles is not None:
        names = list(names)
        foot = true[:, [names.index(jca.roles[r]) for r in "ABC"]]
        shank = true[:, [names.index(jca.roles[r]) for r in "DEF"]]
        true_angles = ankle_angles(foot, shank, jca.params)
        for name in ("dorsi_plantar", "inversion_eversion", "medial_lateral"):
            angle_rms[name] = _rms(getattr(result.angles.filtered, name) - getattr(true_angles, name))
    return DemoComparison(
        rms_error=_rms(error[inside]),
        rms_error_all=_rms(error),
        per_target={n: _rms(error[:, p]) for p, n in enumerate(names)},
        coverage=float(has[seen].mean()) if seen.any() else float("nan"),
        invented=int((has & ~seen).sum()),
        angle_rms_deg=angle_rms,
        unknown=tuple(n for n in points.names if n not in truth.target_names),
    )


def write_demo_inputs(folder: Path, truth) -> tuple[Path, Path]:
    """The corrections file naming the targets once, and the JCA file.

    Returns
    -------
    (corrections path, jca path)
    """
    camera = truth.cameras[0]
    first = int(np.flatnonzero(~camera.calibration)[0])
    lines = ["camera,frame,target,u,v"]
    for p, name in enumerate(truth.target_names):
        if camera.visible[first, p]:
            u, v = camera.target_uv[first, p]
            lines.append(f"{camera.name},{first},{name},{u:.3f},{v:.3f}")
    corrections = folder / "corrections.csv"
    atomic_write_text(corrections, "\n".join(lines) + "\n")
    jca = truth.jca
    def body(section, roles, width, offset):
        lines = [f"[{section}]"] + [f'{r} = "{r}"' for r in roles] + [f"width_cm = {width}"]
        if offset is not None:
            lines.append(f"offset_cm = {offset}")
        return "\n".join(lines) + "\n"

    text = (f'side = "{jca.side}"\n\n' + body("foot", "ABC", jca.foot_width, jca.foot_offset) + "\n"
            + body("shank", "DEF", jca.shank_width, jca.shank_offset))
    jca_path = folder / "jca.toml"
    atomic_write_text(jca_path, text)
    return corrections, jca_path


@dataclass(frozen=True)
class DemoOptions:
    """What ``cine3d demo`` was asked to do.

    Attributes
    ----------
    out : Path
        Output folder; the render goes into ``out/videos``.
    size : {"full", "small"}
        1280×1024 cameras, or a quick 320×256 run.
    scene : {"standard", "realistic"}
        The idealized render, or the same trial filmed in a lab room.
    seed : int
        Seed of the render.
    show_progress : bool
    cameras : int
        Cameras filming the standard scene, 2–6 (checked here, before
        anything is written).
    """

    out: Path
    size: str = "full"
    scene: str = "standard"
    seed: int = 0
    show_progress: bool = True
    cameras: int = 2

    def __post_init__(self) -> None:
        from tracker.render.multi import check_camera_count

        check_camera_count(self.cameras)
        if self.scene != "standard" and self.cameras != 2:
            raise InputError(f"demo: --cameras applies to --scene standard; the {self.scene} scene has 2 cameras")


def render_demo_trial(videos: Path, options: DemoOptions):
    """Render the demo's trial into ``videos``; return its :class:`~tracker.render.TrialTruth`."""
    from tracker.render import multi_camera_trial, realistic_trial, render_realistic_trial, render_trial

    log.info("rendering the %s trial (%s, seed %d) into %s", options.scene, options.size, options.seed, videos)
    if options.scene == "realistic":
        return render_realistic_trial(realistic_trial(options.seed, options.size), videos,
                                      show_progress=options.show_progress)
    if options.scene != "standard":
        raise InputError(f"demo: unknown scene {options.scene!r}; use 'standard' or 'realistic'")
    # MJPG: what lab cameras write; decodes ~8x faster than FFV1.
    return render_trial(multi_camera_trial(options.cameras, options.size, seed=options.seed, codec="MJPG"), videos,
                        show_progress=options.show_progress)


def run_demo(options: DemoOptions) -> str:
    """Render the demo's trial into ``options.out / "videos"``, process it into ``options.out``.

    Returns
    -------
    str
        What to tell the user: where everything is and how close it came.
    """
    from tracker.trial import TrialFolder

    out = options.out
    trial = TrialFolder(out)
    videos = out / "videos"
    videos.mkdir(parents=True, exist_ok=True)
    with camera_pool(2) as pool:  # the workers import while the trial renders
        truth = render_demo_trial(videos, options)
        corrections_path, jca_path = write_demo_inputs(out, truth)
        jca = read_jca_toml(jca_path)
        process = ProcessOptions(
            videos=tuple(truth.video_paths),
            out=out,
            corrections=read_corrections(corrections_path),
            jca=jca,
            show_progress=options.show_progress,
        )
        result = run_process(process, trial, pool=pool, command="demo")
    comparison = compare_with_truth(result, truth, process.structure, jca)
    return _demo_text(out, result, comparison, truth)


def _demo_text(out: Path, result, c: DemoComparison, truth) -> str:
    lines = [
        f"cine3d demo: rendered {len(truth.cameras)} cameras "
        + ", ".join(f"{cam.name} {cam.rate_hz:g} frames/s" for cam in truth.cameras)
        + f" into {out / 'videos'} and processed them into {out}",
        "",
        "how close to the render's truth:",
        f"  3D RMS error inside the control volume: {c.rms_error:.4f} cm (all samples: {c.rms_error_all:.4f} cm)",
        "  per target: " + ", ".join(f"{n} {e:.4f}" for n, e in c.per_target.items()) + " cm",
        f"  samples seen by ≥ 2 cameras that have a 3D value: {100 * c.coverage:.2f} %; "
        f"3D values where fewer than 2 cameras saw the target: {c.invented}",
    ]
    if c.unknown:
        lines.append(f"  {len(c.unknown)} reported target(s) the render does not have (spurious): {', '.join(c.unknown)}")
    if c.angle_rms_deg:
        lines.append("  ankle angles (filtered) RMS vs truth: "
                     + ", ".join(f"{k} {v:.3f}°" for k, v in c.angle_rms_deg.items()))
    for name, camera in zip(result.cameras, result.dlt):
        lines.append(f"  {name}: control points {camera.rms:.3f} px RMS")
    lines += [
        "",
        "outputs:",
        f"  {out / 'timestamps.csv'}   every frame's time from the lights",
        f"  {out / 'tracks2d.csv'}     2D positions (detected / predicted / manual)",
        f"  {out / 'calibration.json'} DLT coefficients, residuals, validation",
        f"  {out / 'points3d.csv'}     3D trajectories (and points3d.c3d)",
        f"  {out / 'angles.csv'}       ankle angles, unfiltered and filtered",
        f"  {out / 'report.txt'}       what was done, with {len(result.warnings)} WARNING line(s)",
        f"  {out / '*.png'}            trajectories and angles plots",
        f"  inputs a person would write: {out / 'corrections.csv'}, {out / 'jca.toml'}",
    ]
    return "\n".join(lines)
