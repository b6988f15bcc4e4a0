"""Write a run's results into the trial folder (SPEC §5).

Converts the stages' values into the file tables of :mod:`tracker.formats`
and hands them to the trial folder, which writes each file whole or not at
all. Nothing here computes anything new.
"""

from __future__ import annotations

import concurrent.futures
import functools
import sys
from typing import Sequence

import numpy as np

from solver.structure import Structure
from tracker.formats.calibration_json import Calibration, CameraCalibration
from tracker.stages.checks import lens_figures
from tracker.formats.csv_rows import AnglesTable, Points3DTable, TimestampsTable, Tracks2DTable
from tracker.stages.plots import render_angles, render_trajectories
from tracker.stages.track import CameraResult, control_point_rows

__all__ = ["timestamps_table", "tracks2d_table", "write_2d", "write_all"]


def timestamps_table(results: Sequence[CameraResult]) -> TimestampsTable:
    """Every frame of every camera's motion video with its time from the lights."""
    tables = []
    for r in results:
        t = r.motion.timeline
        tables.append(TimestampsTable.for_camera(r.camera, t.time, t.confidence, t.segment, t.flag))
    return TimestampsTable.concatenate(tables)


def tracks2d_table(results: Sequence[CameraResult], named_tracks, structure: Structure) -> Tracks2DTable:
    """Control points in the calibration frames, then the named targets, per camera.

    With separate calibration videos the control points' frames are those of
    the calibration video (see docs/decisions.md).
    """
    tables = []
    for r, tracks in zip(results, named_tracks):
        rows = control_point_rows(r.calibration, r.calibration_frames, r.identification, structure, r.fixed)
        if rows:
            frame, time, target, u, v, source = (np.array(c, dtype=object) for c in zip(*rows))
            tables.append(Tracks2DTable(np.full(len(rows), r.camera, dtype=object), frame.astype(int),
                                        time.astype(float), target, u.astype(float), v.astype(float), source))
        n = len(tracks.frame)
        tables.append(Tracks2DTable(np.full(n, r.camera, dtype=object), tracks.frame, tracks.time,
                                    tracks.target, tracks.u, tracks.v, tracks.source))
    return Tracks2DTable.concatenate(tables)


def write_2d(trial, results, named_tracks, structure: Structure) -> None:
    """``timestamps.csv`` and ``tracks2d.csv`` (all that ``cine3d track`` writes)."""
    trial.save_timestamps(timestamps_table(results))
    trial.save_tracks2d(tracks2d_table(results, named_tracks, structure))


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


def _points_table(points, cameras) -> Points3DTable:
    dropped = None if points.dropped is None else _dropped_names(points.dropped, cameras)
    return Points3DTable(time=points.times, names=points.names, points=points.points,
                         residual=points.residual, n_cameras=points.n_cameras, filtered=points.filtered,
                         sigma=points.sigma, dropped=dropped)


def _dropped_names(dropped: np.ndarray, cameras: Sequence[str]) -> np.ndarray:
    """(T, P) cells of ``points3d.csv``'s ``dropped``: camera names joined by ``;``, ``""`` for none."""
    out = np.full(dropped.shape[:2], "", dtype=object)
    for t, p in zip(*np.nonzero(dropped.any(axis=-1))):
        out[t, p] = ";".join(name for name, gone in zip(cameras, dropped[t, p]) if gone)
    return out


def _angles_table(angles) -> AnglesTable:
    def stack(a):
        return np.column_stack([a.dorsi_plantar, a.inversion_eversion, a.medial_lateral])

    return AnglesTable(time=angles.times, unfiltered=stack(angles.unfiltered), filtered=stack(angles.filtered))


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
    trial.save_points3d(_points_table(result.points, result.cameras), unit=structure.unit)
    if result.angles is not None:
        trial.save_angles(_angles_table(result.angles))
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
        angles = _angles_table(result.angles)
        jobs.append(functools.partial(_angle_plots, angles.time, angles.unfiltered, angles.filtered))
    if plotter is None:
        return [], jobs
    n_remote = 1 if "matplotlib.backends.backend_agg" in sys.modules else len(jobs)
    remote = [plotter.submit(job) for job in jobs[:n_remote]]
    return remote, jobs[n_remote:]


def _trajectory_plots(times, names, points, structure_points) -> dict[str, bytes]:
    views = render_trajectories(times, names, points, structure_points=structure_points)
    return {f"trajectories_{view}": png for view, png in views.items()}


def _angle_plots(times, unfiltered, filtered) -> dict[str, bytes]:
    return {"angles": render_angles(times, unfiltered, filtered)}
