"""``cine3d process``: the whole chain, GO2 → TMAT01 → COPY3D.01 → JCA.

Stages, each writing its result into the output folder:

1. scan every video once (lights + blobs; cached) — :mod:`tracker.stages.scanning`;
2. per camera, in the same process right after its scan: calibration
   frames, control-point identification, target tracking —
   :mod:`tracker.stages.track` (this process and one worker process per
   further core each take a camera at a time);
3. DLT calibration and leave-out validation of the control points —
   :mod:`solver.validation`;
4. cross-camera naming — :mod:`tracker.stages.naming`;
5. time matching, intersection, filtering — :mod:`tracker.stages.reconstruct`;
6. ankle angles (with a JCA file) — :mod:`tracker.stages.angles`;
7. report and plots (the plots in a worker process, while this one writes
   the rest).

Only stage 1 is slow; everything after it runs from the cached scans, so
editing the corrections file and re-running never decodes again.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from solver.distortion import LensFit, fit_lens
from solver.dlt import DLTCamera
from solver.errors import CalibrationError
from solver.structure import THESIS_STRUCTURE, Structure
from tracker.corrections import Corrections
from tracker.errors import ConfigError, TimingError
from tracker.stages import checks, damage, describe
from tracker.stages.angles import AnglesResult, compute_angles
from tracker.stages.evidence import check_calibration_order
from tracker.stages.lenses import calibrate_with_lens, ideal_identifications, lens_manifest
from tracker.stages.naming import NamingParams, TargetNaming, name_targets, rename_tracks
from tracker.stages.plots import import_matplotlib
from tracker.stages.report import Report, timed_stage
from tracker.stages.reconstruct import Points3D, ReconstructParams, reconstruct
from tracker.stages.scanning import CameraOutcome, scan_and_track
from tracker.stages.workers import WorkerPool, run_soon, spare_cores, worker_pool
from tracker.stages.track import CameraIdentification, CameraResult, TrackParams
from tracker.artefacts import Tracks2D
from tracker.video import VideoReader

log = logging.getLogger(__name__)

__all__ = [
    "ProcessOptions",
    "ProcessResult",
    "camera_names",
    "run_cameras",
    "finished",
    "check_inputs",
    "run_process",
]


@dataclass(frozen=True)
class ProcessOptions:
    """Everything ``cine3d process`` was asked to do.

    Attributes
    ----------
    videos : tuple of Path
        One video per camera, ≥ 2 (1 for ``track``).
    out : Path
        Output folder.
    structure : Structure
        Control points (default: the thesis's Table 3, cm).
    calibration_videos : tuple of Path or None
        A separate calibration video per camera.
    corrections : Corrections or None
    jca : JCAConfig or None
    track : TrackParams
    naming : NamingParams
    reconstruct : ReconstructParams
    show_progress : bool
    workers : int or None
        Worker processes to start (``--workers N``): 0 runs everything in
        this process — what a batch worker, itself one of a pool, must do —
        None one per usable core beyond this process's (see
        :func:`tracker.stages.workers.spare_cores`).
    structure_path : Path or None
        The file ``structure`` was read from (None: the default), for the run manifest.
    """

    videos: tuple[Path, ...]
    out: Path
    structure: Structure = THESIS_STRUCTURE
    calibration_videos: tuple[Path, ...] | None = None
    corrections: Corrections | None = None
    jca: object | None = None
    track: TrackParams = field(default_factory=TrackParams)
    naming: NamingParams = field(default_factory=NamingParams)
    reconstruct: ReconstructParams = field(default_factory=ReconstructParams)
    show_progress: bool = True
    workers: int | None = None
    structure_path: Path | None = None
    lenses: tuple = ()  # per camera, a LensFile or None (process --lens: tracker.stages.lenses)

    def manifest_record(self) -> dict:
        """The inputs and options for :meth:`tracker.trial.TrialFolder.open_run`."""
        r = self.reconstruct
        return {
            "videos": self.videos,
            "calibration_videos": self.calibration_videos,
            "corrections": None if self.corrections is None else self.corrections.source,
            "structure": self.structure_path,
            "jca": None if self.jca is None else self.jca.source,
            "options": {"time_step_s": r.time_step_s, "cutoff_hz": r.cutoff_hz, "time_matching": r.method,
                        **lens_manifest(self.lenses)},
        }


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

    @property
    def warnings(self) -> list[str]:
        return self.report.warnings


def camera_names(videos: Sequence[Path]) -> tuple[str, ...]:
    """Camera names: the videos' file stems (SPEC §2), which must differ."""
    names = tuple(Path(v).stem for v in videos)
    seen = {}
    for i, name in enumerate(names):
        if name in seen:
            raise ConfigError(
                f"videos {videos[seen[name]]} and {videos[i]} both give the camera name {name!r}; "
                "rename one file so every camera has its own name"
            )
        seen[name] = i
    return names


def _manual_for(corrections: Corrections | None, camera: str, index: int):
    if corrections is None:
        return []
    return corrections.for_camera(camera, index)


def run_cameras(
    options: ProcessOptions,
    names: Sequence[str],
    trial,
    *,
    pool: WorkerPool | None = None,
    then: Callable[[], object] | None = None,
) -> list[CameraOutcome]:
    """Every camera's scan, identification and tracking, the cameras in parallel.

    Parameters
    ----------
    options : ProcessOptions
    names : sequence of str
        The cameras' names (:func:`camera_names`).
    trial : TrialFolder or MemoryTrial
        Holds the scan caches.
    pool : WorkerPool, optional
        Worker processes that take cameras alongside this process
        (:func:`tracker.stages.scanning.run_camera_jobs`); without it every
        camera runs here.
    then : callable, optional
        Handed to the workers once no camera is left for them.

    Returns
    -------
    list of CameraOutcome
        Per camera; pass them to :func:`finished` to raise their errors.

    Raises
    ------
    VideoError, TimingError
        A video or its timing lights cannot be read.
    CorrectionsError
        A correction for a pixel outside the image (before any scan) or a
        frame the video does not have (after the scans).
    """
    corrections = options.corrections
    if corrections is not None:
        corrections.check_pixels(names, [frame_size(v) for v in options.videos])
    manual = [_manual_for(corrections, name, i + 1) for i, name in enumerate(names)]
    outcomes = scan_and_track(
        options.videos, options.calibration_videos, names, manual, options.structure, options.track, trial,
        show_progress=options.show_progress, pool=pool, then=then,
        lenses=tuple(None if found is None else found.lens for found in options.lenses),
    )
    if corrections is not None:
        corrections.check_frames(names, [max(o.motion.n_frames, o.calibration.n_frames if o.calibration else 0)
                                         for o in outcomes])
    return outcomes


def frame_size(video: Path) -> tuple[int, int]:
    """(width, height) of a video's frames, px, as its container says."""
    from tracker.video import VideoReader

    with VideoReader(video) as reader:
        return reader.info.width, reader.info.height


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


def check_inputs(options: ProcessOptions) -> tuple[str, ...]:
    """The checks a run makes before any work: the cameras' names, or the user's mistake.

    A caller runs them before it creates the output folder, so that a run
    refused here leaves nothing behind.

    Returns
    -------
    tuple of str
        The cameras' names (:func:`camera_names`).

    Raises
    ------
    ConfigError
        Fewer than two videos, calibration videos that do not pair with
        them, corrections naming a camera not in the trial.
    VideoError
        A video is missing, empty or not one OpenCV can open (its
        container is opened, no frame decoded).
    """
    if len(options.videos) < 2:
        raise ConfigError("cine3d process needs videos of at least two cameras; for one camera use cine3d track")
    if options.calibration_videos is not None and len(options.calibration_videos) != len(options.videos):
        raise ConfigError(
            f"--calibration-videos got {len(options.calibration_videos)} files for {len(options.videos)} "
            "cameras; give one calibration video per camera, in the same order"
        )
    names = camera_names(options.videos)
    if options.corrections is not None:
        options.corrections.check_cameras(names)
    for video in options.videos + (options.calibration_videos or ()):
        VideoReader(video).close()
    return names


def run_process(options: ProcessOptions, trial, *, pool: WorkerPool | None = None,
                command: str = "process") -> ProcessResult:
    """Run the whole chain and write every output into ``trial``'s folder.

    Parameters
    ----------
    options : ProcessOptions
    trial : TrialFolder or MemoryTrial
        The output folder (:mod:`tracker.trial`).
    pool : WorkerPool, optional
        Worker processes to use (one per core beyond this process's, see
        :func:`tracker.stages.workers.spare_cores`); without it the run
        starts its own. A caller that opens the pool early lets the workers
        import while it does.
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
        with worker_pool(spare_cores(len(names), options.workers)) as pool:
            return _run_stages(options, names, trial, pool)


def _run_stages(options: ProcessOptions, names: Sequence[str], trial, pool: WorkerPool | None) -> ProcessResult:
    """The stages of :func:`run_process`, with ``pool``'s workers helping where they can."""
    from tracker.stages import outputs

    report = Report()
    with timed_stage("scan", report) as stage:  # identification and tracking too, in the same lanes
        # The plots are drawn at the end: a lane imports matplotlib as soon as
        # it has no camera left, while another finishes its own.
        outcomes = run_cameras(options, names, trial, pool=pool, then=import_matplotlib)
        calibration = [o.calibration for o in outcomes] if options.calibration_videos is not None else None
        if calibration is not None:
            check_calibration_order([o.motion for o in outcomes], calibration, names, options.calibration_videos)
        describe.scans(stage, [o.motion for o in outcomes], calibration)
        every_scan = [o.motion for o in outcomes] + (calibration or [])
        for text in damage.damaged_warnings(every_scan) + damage.untimed_warnings(every_scan):
            stage.warn(text)
    with timed_stage("calibrate", report) as calibrate_stage:
        calibrated = finished(outcomes, "identify")
        lenses = _calibrate(calibrated, names, options.structure, options.lenses)
        dlt = [fit.camera for fit in lenses]
        describe.calibration(calibrate_stage, names, calibrated, dlt, lenses)
        # The leave-out validation feeds only the report and calibration.json:
        # an idle worker works it out while this process names and reconstructs.
        validating = run_soon(pool, checks.validate_calibration, ideal_identifications(calibrated, options.lenses),
                              options.structure, when_idle=True)
    with timed_stage("track", report) as stage:
        results = finished(outcomes, "track")
        describe.tracking(stage, results)
    with timed_stage("name", report) as stage:
        # Rows without a time (untimed frames, see tracker.timeline) are written, and name their
        # targets, but are never matched in time.
        timed = [_timed(r.tracks) for r in results]
        naming = name_targets(dlt, [r.tracks for r in results], names, _naming_params(options, results))
        named = [rename_tracks(r.tracks, naming.mapping[i]) for i, r in enumerate(results)]
        describe.naming(stage, naming, names, named)
    with timed_stage("reconstruct", report) as stage:
        _check_shared_time(results, names, options.reconstruct.time_step_s)
        points = reconstruct(dlt, [rename_tracks(t, naming.mapping[i]) for i, t in enumerate(timed)],
                             options.reconstruct, camera_names=names)
        describe.points(stage, points, options.structure, options.reconstruct.cutoff_hz, cameras=names)
        for text in damage.suspect_3d_warnings(points, results, named):
            stage.warn(text)
    angles = None
    if options.jca is not None:
        with timed_stage("angles", report) as stage:
            angles = compute_angles(points, options.jca)
            describe.angles(stage, angles)
    validation = validating.result()
    describe.validation(calibrate_stage, validation)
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
    )
    with timed_stage("write", report):
        outputs.write_all(trial, result, named, options, plotter=pool)
    return result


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
        rows = _manual_for(options.corrections, r.camera, i + 1)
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
