"""The options of a run: what ``cine3d process`` (and ``track``, ``demo``, ``review``, ``batch``) was asked to do.

One frozen dataclass holds the inputs and each stage's own options object
(:class:`~tracker.camera.TrackParams`, :class:`~tracker.stages.naming.NamingParams`,
:class:`~tracker.stages.reconstruct.ReconstructParams`); the stages take
their own part of it, never loose keyword arguments. :func:`load_options`
builds it from the ``process`` command's parsed arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from solver.structure import THESIS_STRUCTURE, Structure
from tracker.camera import TrackParams
from tracker.corrections import Corrections
from tracker.errors import ConfigError
from tracker.pipeline.inputs import (
    UserFiles,
    check_numbers,
    check_targets,
    check_time_step,
    read_lens_files,
    read_rolling_shutter,
    read_user_files,
    show_progress,
)
from tracker.stages.targets import NamingParams
from tracker.stages.lenses import lens_manifest
from tracker.stages.reconstruct import ReconstructParams

__all__ = ["ProcessOptions", "load_options"]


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
        :func:`tracker.parallel.spare_cores`).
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
    rolling_shutter: tuple = ()  # per camera, None, "auto" or seconds (--rolling-shutter: tracker.stages.shutter)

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
                        **lens_manifest(self.lenses),
                        **({"rolling_shutter": list(self.rolling_shutter)} if self.rolling_shutter else {})},
        }


def load_options(args: argparse.Namespace, files: UserFiles | None = None):
    """``ProcessOptions`` from the ``process`` command's arguments.

    Parameters
    ----------
    args : argparse.Namespace
    files : UserFiles, optional
        The user's files as :func:`tracker.pipeline.commands.read_process_inputs` read them; without
        them the options and files are read and checked here (not the
        videos: :func:`tracker.pipeline.process.check_inputs` does).
    """
    if files is None:
        check_numbers(args.cutoff, args.time_step)
        check_time_step(args.time_step, args.videos)
        files = read_user_files(args.structure, args.corrections, args.jca)
        check_targets(getattr(args, "targets", None))
        files = dataclasses.replace(files, lenses=read_lens_files(getattr(args, "lens", None), args.videos),
                                    rolling_shutter=read_rolling_shutter(getattr(args, "rolling_shutter", None),
                                                                         args.videos))
    try:
        reconstruct = ReconstructParams(
            time_step_s=args.time_step, cutoff_hz=args.cutoff, method=args.time_matching
        )
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return ProcessOptions(
        videos=tuple(args.videos),
        out=args.out,
        structure=files.structure,
        calibration_videos=tuple(args.calibration_videos) if args.calibration_videos else None,
        corrections=files.corrections,
        jca=files.jca,
        reconstruct=reconstruct,
        naming=NamingParams(targets=getattr(args, "targets", None)),
        show_progress=show_progress(args),
        workers=getattr(args, "workers", None),
        structure_path=files.structure_path,
        lenses=files.lenses,
        rolling_shutter=files.rolling_shutter,
    )
