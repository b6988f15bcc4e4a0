"""``cine3d track``: one camera's part alone (the thesis's GO2, automated).

Reads the lights, finds and identifies the control points in the
calibration frames and tracks the targets of one video, writing
``timestamps.csv`` and ``tracks2d.csv`` (control points under their structure
names in the calibration frames).
"""

from __future__ import annotations

from pathlib import Path

from solver.structure import THESIS_STRUCTURE, Structure
from tracker.pipeline.process import ProcessOptions, camera_names, finished, run_cameras
from tracker.camera import CameraResult

__all__ = ["run_track"]


def run_track(
    video: Path,
    trial,
    *,
    structure: Structure = THESIS_STRUCTURE,
    corrections=None,
    show_progress: bool = True,
    structure_path: Path | None = None,
) -> CameraResult:
    """Track one video and write its timestamps.csv and tracks2d.csv into ``trial``."""
    from tracker.pipeline import outputs

    options = ProcessOptions(videos=(video,), out=trial.path, structure=structure, corrections=corrections,
                             show_progress=show_progress, structure_path=structure_path)
    names = camera_names([video])
    if corrections is not None:
        corrections.check_cameras(names)
    record = options.manifest_record()
    record["options"] = {}
    with trial.open_run("track", cameras=names, **record):
        outcomes = run_cameras(options, names, trial)
        finished(outcomes, "identify")
        (result,) = finished(outcomes, "track")
        outputs.write_2d(trial, [result], [result.tracks], structure)
    return result
