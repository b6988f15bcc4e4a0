"""Write a run's results into the trial folder (SPEC §5).

Hands the stages' values (:mod:`tracker.artefacts`) to the trial folder,
which writes each file whole or not at all; the one thing added here is the
control points' rows in the calibration frames, which ``tracks2d.csv``
holds before each camera's targets. Nothing here computes anything new.
"""

from __future__ import annotations

import functools
from typing import Callable, Sequence

import numpy as np

from solver.structure import Structure
from tracker.artefacts import Tracks2D
from tracker.formats.calibration_json import Calibration, CameraCalibration
from tracker.stages.shutter import shutter_record
from tracker.stages.validate import lens_figures
from tracker.report.plots import render_angles, render_trajectories
from tracker.camera import CameraResult, control_point_rows

__all__ = ["tracks2d_rows", "write_2d", "write_all", "plot_jobs"]

_COLUMNS = ("frame", "time", "target", "u", "v", "source")


def tracks2d_rows(result: CameraResult, tracks: Tracks2D, structure: Structure) -> Tracks2D:
    """One camera's ``tracks2d.csv`` rows: its control points in the calibration frames, then ``tracks``.

    With separate calibration videos the control points' frames are those of
    the calibration video (see docs/decisions.md).
    """
    rows = control_point_rows(result.calibration, result.calibration_frames, result.identification, structure,
                              result.fixed)
    if not rows:
        return tracks
    frame, time, target, u, v, source = (np.array(c, dtype=object) for c in zip(*rows))
    points = Tracks2D.from_rows(frame.astype(int), time.astype(float), target, u.astype(float), v.astype(float),
                                source)
    return Tracks2D.from_rows(*(np.concatenate([getattr(points, c), getattr(tracks, c)]) for c in _COLUMNS))


def write_2d(trial, results, named_tracks, structure: Structure) -> None:
    """``timestamps.csv`` and ``tracks2d.csv`` (all that ``cine3d track`` writes)."""
    trial.save_timestamps({r.camera: r.motion.timeline for r in results})
    trial.save_tracks2d({r.camera: tracks2d_rows(r, tracks, structure) for r, tracks in zip(results, named_tracks)})


def _calibration(result, structure: Structure) -> Calibration:
    sections = []
    lenses = [lens_figures(fit) for fit in result.lenses] or [{}] * len(result.dlt)
    # A global shutter by default keeps the camera's record as it is; any other is said.
    shutters = [shutter_record(s) if s.rolling or s.source != "default" else {} for s in result.shutters]
    for r, camera, lens, shutter in zip(result.camera_results, result.dlt, lenses,
                                        shutters or [{}] * len(result.dlt)):
        ident = r.identification
        sections.append(CameraCalibration(
            name=r.camera,
            camera=camera,
            image_points=ident.uv,
            calibration_frames=int(len(r.calibration_frames)),
            runner_up_rms=float(ident.runner_up_rms),
            validation={"leave_out": result.validation},
            lens=lens,
            shutter=shutter,
        ))
    return Calibration(structure=structure, cameras=tuple(sections))


def write_all(trial, result, named_tracks, options, *, plots: Sequence[Callable[[], dict[str, bytes]]] = ()) -> None:
    """Every output file of ``cine3d process``.

    ``plots`` are called once the tables are written, each returning
    ``{name: PNG}`` (:func:`plot_jobs`, or what a worker drew of them).
    """
    structure = options.structure
    write_2d(trial, result.camera_results, named_tracks, structure)
    trial.save_calibration(_calibration(result, structure))
    trial.save_points3d(result.points, unit=structure.unit)
    if result.angles is not None:
        trial.save_angles(result.angles)
    trial.save_report(result.report.render(header={
        "cameras": ", ".join(result.cameras),
        "videos": ", ".join(str(v) for v in options.videos),
        "structure": f"{len(structure.names)} control points",
    }))
    for draw in plots:
        for name, png in draw().items():
            trial.save_plot(name, png)


def plot_jobs(result, structure: Structure) -> list[Callable[[], dict[str, bytes]]]:
    """The plots of a run, as calls returning ``{name: PNG}``: the trajectories, then the angles (picklable)."""
    jobs = []
    points = result.points
    if len(points.times):
        jobs.append(functools.partial(_trajectory_plots, points.times, points.names, points.filtered,
                                      structure.points))
    if result.angles is not None:
        jobs.append(functools.partial(_angle_plots, result.angles))
    return jobs


def _trajectory_plots(times, names, points, structure_points) -> dict[str, bytes]:
    views = render_trajectories(times, names, points, structure_points=structure_points)
    return {f"trajectories_{view}": png for view, png in views.items()}


def _angle_plots(angles) -> dict[str, bytes]:
    def columns(a):
        return np.column_stack([a.dorsi_plantar, a.inversion_eversion, a.medial_lateral])

    return {"angles": render_angles(angles.times, columns(angles.unfiltered), columns(angles.filtered))}
