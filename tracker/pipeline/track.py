"""``cine3d track``: one camera's part alone (the thesis's GO2, automated).

Reads the lights, finds and identifies the control points in the
calibration frames and tracks the targets of one video, writing
``timestamps.csv`` and ``tracks2d.csv`` (control points under their structure
names in the calibration frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from solver.structure import THESIS_STRUCTURE, Structure
from tracker.camera import CameraResult, TrackParams
from tracker.corrections import Corrections
from tracker.pipeline.inputs import check_videos
from tracker.pipeline.cameras import run_cameras
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.process import finished

__all__ = ["TrackOptions", "run_track"]


@dataclass(frozen=True)
class TrackOptions:
    """Everything ``cine3d track`` was asked to do.

    Attributes
    ----------
    video : Path
        The camera's video.
    structure : Structure
        Control points (default: the thesis's Table 3, cm).
    corrections : Corrections or None
    track : TrackParams
    show_progress : bool
    structure_path : Path or None
        The file ``structure`` was read from (None: the default), for the run manifest.
    rolling_shutter : tuple
        ``(None | "auto" | seconds,)``: how the camera's lights are read
        (``--rolling-shutter``; empty: a global shutter).
    """

    video: Path
    structure: Structure = THESIS_STRUCTURE
    corrections: Corrections | None = None
    track: TrackParams = field(default_factory=TrackParams)
    show_progress: bool = True
    structure_path: Path | None = None
    rolling_shutter: tuple = ()


def run_track(options: TrackOptions, trial) -> CameraResult:
    """Track one video and write its timestamps.csv and tracks2d.csv into ``trial``."""
    from tracker.pipeline import outputs

    process = ProcessOptions(videos=(options.video,), out=trial.path, structure=options.structure,
                             corrections=options.corrections, track=options.track,
                             show_progress=options.show_progress, structure_path=options.structure_path,
                             rolling_shutter=options.rolling_shutter)
    names = check_videos(process.videos, None, options.corrections, at_least=1)
    record = process.manifest_record()
    record["options"] = {"rolling_shutter": list(options.rolling_shutter)} if options.rolling_shutter else {}
    with trial.open_run("track", cameras=names, **record):
        outcomes = run_cameras(process, names, trial)
        finished(outcomes, "identify")
        (result,) = finished(outcomes, "track")
        outputs.write_2d(trial, [result], [result.tracks], options.structure)
    return result
