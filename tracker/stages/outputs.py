"""Write a run's results into the trial folder (SPEC §5).

Hands the stages' values (:mod:`tracker.artefacts`) to the trial folder,
which writes each file whole or not at all; the one thing added here is the
control points' rows in the calibration frames, which ``tracks2d.csv``
holds before each camera's targets. Nothing here computes anything new.
"""

from __future__ import annotations

import concurrent.futures
import functools
import sys

import numpy as np

from solver.structure import Structure
from tracker.artefacts import Tracks2D
from tracker.formats.calibration_json import Calibration, CameraCalibration
from tracker.stages.checks import lens_figures
from tracker.stages.plots import render_angles, render_trajectories
from tracker.stages.track import CameraResult, control_point_rows

__all__ = ["tracks2d_rows", "write_2d", "write_all"]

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
    for r, camera, lens in zip(result.camera_results, result.dlt, lenses):
        ident = r.identification
        sections.append(CameraCalibration(
            name=r.camera,
            camera=camera,
            image_points=ident.uv,
            calibration_frames=int(len(r.calibration_frames)),
            runner_up_rms=float(ident.runner_up_rms),
            validation={"leave_out": result.validation},
            lens=lens,
        ))
    return Calibration(structure=structure, cameras=tuple(sections))


def write_all(trial, result, named_tracks, options, *, plotter=None) -> None:
    """Every output file of ``cine3d process``.

    With ``plotter`` (a :class:`tracker.stages.workers.WorkerPool`), its
    worker draws the plots while this process writes the tables; the angles
    plot is drawn here too if matplotlib is imported here already.
    """
    structure = options.structure
    remote, here = _plan_plots(result, structure, plotter)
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
    drawn = [draw() for draw in here] + [future.result() for future in remote]
    for plots in drawn:
        for name, png in plots.items():
            trial.save_plot(name, png)


def _plan_plots(result, structure: Structure, plotter) -> tuple[list[concurrent.futures.Future], list]:
    """The plots to draw: Futures of ``{name: PNG}`` handed to ``plotter``, and calls to make here.

    Without ``plotter`` everything is drawn here. With it, the worker draws
    the trajectories; the angles too, unless matplotlib is imported here
    already (this process was idle at the end of the scan), when they are
    drawn here alongside.
    """
    jobs = []
    points = result.points
    if len(points.times):
        jobs.append(functools.partial(_trajectory_plots, points.times, points.names, points.filtered,
                                      structure.points))
    if result.angles is not None:
        jobs.append(functools.partial(_angle_plots, result.angles))
    if plotter is None:
        return [], jobs
    n_remote = 1 if "matplotlib.backends.backend_agg" in sys.modules else len(jobs)
    remote = [plotter.submit(job) for job in jobs[:n_remote]]
    return remote, jobs[n_remote:]


def _trajectory_plots(times, names, points, structure_points) -> dict[str, bytes]:
    views = render_trajectories(times, names, points, structure_points=structure_points)
    return {f"trajectories_{view}": png for view, png in views.items()}


def _angle_plots(angles) -> dict[str, bytes]:
    def columns(a):
        return np.column_stack([a.dorsi_plantar, a.inversion_eversion, a.medial_lateral])

    return {"angles": render_angles(angles.times, columns(angles.unfiltered), columns(angles.filtered))}
