"""``cine3d process``: the whole chain, GO2 → TMAT01 → COPY3D.01 → JCA.

Stages, each writing its result into the output folder:

1. per camera, one job on this process or a worker: scan the video once
   (lights + blobs; cached, :mod:`tracker.scan`), then calibration frames,
   control-point identification and target tracking (:mod:`tracker.camera`)
   — :mod:`tracker.pipeline.cameras`;
2. DLT calibration and leave-out validation of the control points —
   :mod:`tracker.stages.validate`;
3. cross-camera naming — :mod:`tracker.stages.naming`;
4. time matching, intersection, filtering — :mod:`tracker.stages.reconstruct`;
5. ankle angles (with a JCA file) — :mod:`tracker.stages.angles`;
6. report (:mod:`tracker.report`) and outputs (:mod:`tracker.pipeline.outputs`),
   the plots drawn in a worker process while this one writes the rest.

Only stage 1 is slow; everything after it runs from the cached scans, so
editing the corrections file and re-running never decodes again. This
module is where the run's worker pool is known: it decides what the
workers do besides the cameras (the leave-out validation, the plots).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from solver.distortion import LensFit, fit_lens
from solver.dlt import DLTCamera
from solver.errors import CalibrationError, Cine3dError
from solver.structure import Structure
from tracker.artefacts import Tracks2D
from tracker.camera import CameraIdentification, CameraResult
from tracker.errors import ConfigError, TimingError
from tracker.formats.scan_npz import CacheMiss
from tracker.parallel import NotedCall, WorkerPool, run_soon
from tracker.pipeline import outputs
from tracker.pipeline.cameras import CameraOutcome, cameras_need_work, run_cameras
from tracker.pipeline.inputs import check_videos
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.pool import camera_pool
from tracker.report import warnings
from tracker.report.plots import import_matplotlib
from tracker.report.report import Report, timed_stage
from tracker.stages import damage, validate
from tracker.stages.angles import AnglesResult, compute_angles
from tracker.stages.evidence import check_calibration_order
from tracker.stages.lenses import calibrate_with_lens, ideal_identifications
from tracker.stages.naming import TargetNaming, name_targets, rename_tracks
from tracker.stages.targets import NamingParams
from tracker.stages.reconstruct import Points3D, reconstruct
from tracker.stages.shutter import Shutter, resolve_shutters, rolling_hint, row_timed

log = logging.getLogger(__name__)

__all__ = ["ProcessResult", "finished", "check_inputs", "run_process"]


@dataclass(frozen=True)
class ProcessResult:
    """What a run produced (all of it is also in the output folder)."""

    cameras: tuple[str, ...]
    camera_results: tuple[CameraResult, ...]
    dlt: tuple[DLTCamera, ...]
    validation: dict
    naming: TargetNaming | None
    points: Points3D | None
    angles: AnglesResult | None
    report: Report
    lenses: tuple[LensFit, ...] = ()
    shutters: tuple[Shutter, ...] = ()

    @property
    def warnings(self) -> list[str]:
        return self.report.warnings


def finished(outcomes: Sequence[CameraOutcome], phase: str) -> list:
    """Every camera's result of ``phase``, raising the first camera's error in it.

    Parameters
    ----------
    outcomes : sequence of CameraOutcome
    phase : {"identify", "track"}

    Returns
    -------
    list of CameraIdentification (``"identify"``) or CameraResult (``"track"``)

    Raises
    ------
    Cine3dError
        The error a camera's job met in ``phase`` (or in identification,
        which stops its tracking), unchanged.
    """
    for outcome in outcomes:
        if outcome.phase == phase or (outcome.phase == "identify" and phase == "track"):
            raise outcome.error
    return [o.calibrated if phase == "identify" else o.result for o in outcomes]


def _with_rolling_hint(outcomes: Sequence[CameraOutcome], options: ProcessOptions, phase: str) -> list:
    """:func:`finished`, a camera's error followed by :func:`rolling_hint` when it was read as global by default.

    A rolling shutter read as a global one stops a run in identification or
    tracking (its frames look unsteady); the user then learns of the option.
    """
    try:
        return finished(outcomes, phase)
    except Cine3dError as error:
        asked = options.rolling_shutter or (None,) * len(outcomes)
        for outcome, requested in zip(outcomes, asked):
            hint = rolling_hint(outcome.motion.camera, outcome.motion.timeline) if requested is None else ""
            if outcome.error is error and hint:
                raise type(error)(f"{error}; {hint}") from None
        raise


def _calibrate(calibrated: Sequence[CameraIdentification], names, structure: Structure, lenses=()) -> list:
    """Every camera's DLT, with the lens distortion terms its control points support (:func:`fit_lens`).

    A camera with a lens file (``lenses``) is calibrated through it instead (:mod:`tracker.stages.lenses`).
    """
    fits = []
    for index, (name, cal) in enumerate(zip(names, calibrated)):
        if lenses and lenses[index] is not None:
            fits.append(calibrate_with_lens(name, structure.points, cal.identification.uv, lenses[index]))
            continue
        try:
            fits.append(fit_lens(structure.points, cal.identification.uv))
        except CalibrationError as error:
            raise CalibrationError(f"{name}: {error}") from None
    return fits


def _calibration(calibrated: Sequence[CameraIdentification], names, options: ProcessOptions, trial, pool):
    """Every camera's DLT fit and the leave-out validation (a Future), and the cache to save them in (or None).

    Both come from ``trial``'s cache when the control points, structure and
    code are those they were made from (cameras with a lens file are always
    calibrated anew). The leave-out validation feeds only the report and
    calibration.json: an idle worker works it out while this process names
    and reconstructs.
    """
    cache = None if any(options.lenses) else trial.calibration_cache(
        names, [cal.identification.uv for cal in calibrated], options.structure)
    if cache is not None and cache.matches():
        try:
            lenses, validation = cache.load()
        except (CacheMiss, TypeError, ValueError) as miss:
            log.info("calibrating again: %s", miss)
        else:
            log.info("reusing the calibration and its validation")
            return list(lenses), run_soon(None, lambda: validation), None
    lenses = _calibrate(calibrated, names, options.structure, options.lenses)
    validating = run_soon(pool, validate.validate_calibration, ideal_identifications(calibrated, options.lenses),
                          options.structure, when_idle=True)
    return lenses, validating, cache


def check_inputs(options: ProcessOptions) -> tuple[str, ...]:
    """The checks a run makes before any work (:func:`tracker.pipeline.inputs.check_videos`): the cameras' names.

    A caller runs them before it creates the output folder, so that a run
    refused here leaves nothing behind.
    """
    return check_videos(options.videos, options.calibration_videos, options.corrections)


def run_process(options: ProcessOptions, trial, *, pool: WorkerPool | None = None,
                command: str = "process") -> ProcessResult:
    """Run the whole chain and write every output into ``trial``'s folder.

    Parameters
    ----------
    options : ProcessOptions
    trial : TrialFolder or MemoryTrial
        The output folder (:mod:`tracker.trial`).
    pool : WorkerPool, optional
        Worker processes to use (:func:`tracker.pipeline.pool.camera_pool`);
        without it the run starts its own, unless every camera's scans and
        tracks are cached (:func:`~tracker.pipeline.cameras.cameras_need_work`):
        then everything runs here. A caller that opens the pool early lets
        the workers import while it does.
    command : str
        The command named in the run manifest (``"demo"`` from the demo).

    Raises
    ------
    Cine3dError
        For any user-caused problem, with a one-line message.
    """
    names = check_inputs(options)
    # One output set: written whole at the end, or the earlier one stays.
    with trial.open_run(command, cameras=names, **options.manifest_record()):
        if pool is not None:
            return _run_stages(options, names, trial, pool)
        busy = cameras_need_work(options, names, trial)
        with camera_pool(len(names) if busy else 0, options.workers) as pool:
            return _run_stages(options, names, trial, pool)


def _run_stages(options: ProcessOptions, names: Sequence[str], trial, pool: WorkerPool | None) -> ProcessResult:
    """The stages of :func:`run_process`, with ``pool``'s workers helping where they can."""
    report = Report()
    # The plots are drawn at the end: a lane imports matplotlib as soon as it
    # has no camera left, while another finishes its own.
    plots_here = NotedCall(import_matplotlib)
    outcomes = _scan_stage(options, names, trial, pool, plots_here, report)
    with timed_stage("calibrate", report) as calibrate_stage:
        calibrated = _with_rolling_hint(outcomes, options, "identify")
        lenses, validating, to_cache = _calibration(calibrated, names, options, trial, pool)
        dlt = [fit.camera for fit in lenses]
        warnings.calibration(calibrate_stage, names, calibrated, dlt, lenses)
    with timed_stage("track", report) as stage:
        results = _with_rolling_hint(outcomes, options, "track")
        warnings.tracking(stage, results)
        shutters = resolve_shutters(options.rolling_shutter, [r.motion.timeline for r in results],
                                    [r.motion.shape[0] for r in results], names)
        warnings.shutters(stage, results, shutters)
    naming, named, points = _cross_camera_stages(options, names, results, dlt, report, shutters)
    angles = None
    if options.jca is not None:
        with timed_stage("angles", report) as stage:
            angles = compute_angles(points, options.jca)
            warnings.angles(stage, angles)
    validation = validating.result()
    if to_cache is not None:
        to_cache.save((lenses, validation))  # after the validation: both or neither
    warnings.validation(calibrate_stage, validation)
    result = ProcessResult(
        cameras=names,
        camera_results=tuple(results),
        dlt=tuple(dlt),
        validation=validation,
        naming=naming,
        points=points,
        angles=angles,
        report=report,
        lenses=tuple(lenses),
        shutters=shutters,
    )
    with timed_stage("write", report):
        drawing = _draw_plots(outputs.plot_jobs(result, options.structure), pool, plots_here.ran_here)
        outputs.write_all(trial, result, named, options, plots=drawing)
    return result


def _scan_stage(options: ProcessOptions, names, trial, pool, then, report: Report) -> list[CameraOutcome]:
    """Every camera's job (scan, identification, tracking, in the same lanes), timed as ``scan``."""
    with timed_stage("scan", report) as stage:
        outcomes = run_cameras(options, names, trial, pool=pool, then=then)
        motion = [o.motion for o in outcomes]
        calibration = [o.calibration for o in outcomes] if options.calibration_videos is not None else None
        if calibration is not None:
            check_calibration_order(motion, calibration, names, options.calibration_videos)
        warnings.scans(stage, motion, calibration)
        every_scan = motion + (calibration or [])
        for text in damage.damaged_warnings(every_scan) + damage.untimed_warnings(every_scan):
            stage.warn(text)
    return outcomes


def _cross_camera_stages(options: ProcessOptions, names, results, dlt, report: Report, shutters):
    """Naming and reconstruction: (naming, each camera's named tracks, points).

    Both see a rolling-shutter camera's observations at their own image rows' times
    (:mod:`tracker.stages.shutter`); the tracks written keep the frames' times.
    """
    with timed_stage("name", report) as stage:
        # Rows without a time (untimed frames, see tracker.lights.assemble) are written, and name their
        # targets, but are never matched in time.
        timed = [_timed(r.tracks) for r in results]
        row_tracks = [row_timed(r.tracks, shutter) for r, shutter in zip(results, shutters)]
        naming = name_targets(dlt, row_tracks, names, _naming_params(options, results))
        named = [rename_tracks(r.tracks, naming.mapping[i]) for i, r in enumerate(results)]
        warnings.naming(stage, naming, names, named)
    with timed_stage("reconstruct", report) as stage:
        _check_shared_time(results, names, options.reconstruct.time_step_s)
        points = reconstruct(dlt, [rename_tracks(t, naming.mapping[i]) for i, t in enumerate(timed)],
                             options.reconstruct, camera_names=names, shutters=shutters)
        warnings.points(stage, points, options.structure, options.reconstruct.cutoff_hz, cameras=names)
        for text in damage.suspect_3d_warnings(points, results, named):
            stage.warn(text)
    return naming, named, points


def _draw_plots(jobs: Sequence[Callable[[], dict]], pool: WorkerPool | None,
                imported_here: bool) -> list[Callable[[], dict]]:
    """The plots' drawing calls for :func:`tracker.pipeline.outputs.write_all`, the slow ones handed to ``pool``.

    Without a pool everything is drawn here. With it, a worker draws the
    trajectories (started now, while this process writes the tables); the
    angles too, unless matplotlib is imported here already (this process
    was idle at the end of the scan), when they are drawn here alongside.
    """
    if pool is None:
        return list(jobs)
    n_remote = 1 if imported_here else len(jobs)
    remote = [pool.submit(job) for job in jobs[:n_remote]]
    return list(jobs[n_remote:]) + [future.result for future in remote]


def _naming_params(options: ProcessOptions, results: Sequence[CameraResult]) -> NamingParams:
    """The naming options, with the number of targets the corrections file states when none was given.

    A person who names targets in a camera's first motion frame names every
    marker there is (SPEC §4's use: the corrections name the targets); the
    most names given in one camera's first motion frame are that number.
    """
    if options.naming.targets is not None or options.corrections is None:
        return options.naming
    stated = 0
    for i, r in enumerate(results):
        if len(r.motion_frames) == 0:
            continue
        first = int(r.motion_frames[0])
        rows = [] if options.corrections is None else options.corrections.for_camera(r.camera, i + 1)
        named = {m.target for m in rows if m.frame == first and m.target not in options.structure.names}
        stated = max(stated, len(named))
    return dataclasses.replace(options.naming, targets=stated) if stated else options.naming


def _timed(tracks: Tracks2D) -> Tracks2D:
    """The rows of ``tracks`` that have a time."""
    keep = np.isfinite(tracks.time)
    return tracks if keep.all() else tracks.rows(keep)


def _check_shared_time(results: Sequence[CameraResult], names: Sequence[str], step: float | None = None) -> None:
    """Raise when no two cameras' motion frames share any time on the lights, or ``step`` is longer than it."""
    spans, listing = [], []
    for name, r in zip(names, results):
        t = r.motion.timeline.time[r.motion_frames]
        t = t[np.isfinite(t)]
        if len(t):
            spans.append((t.min(), t.max()))
            listing.append(f"{name} {t.min():.3f}–{t.max():.3f} s")
        else:
            listing.append(f"{name} no timed motion frames")
    starts = sorted(s for s, _ in spans)
    stops = sorted(e for _, e in spans)
    if len(spans) < 2 or starts[1] > stops[-2]:
        raise TimingError(
            f"the videos share no time on the timing lights ({', '.join(listing)}); "
            "give videos of the same trial, filmed at the same time"
        )
    shared = stops[-2] - starts[1]
    if step is not None and step > shared / 2:
        raise ConfigError(
            f"--time-step {step:g} s leaves fewer than 3 samples in the {shared:.3g} s the cameras share "
            f"({starts[1]:.3f}–{stops[-2]:.3f} s); give a step shorter than {shared / 2:.3g} s"
        )
