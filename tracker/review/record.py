"""What a ``cine3d process`` output folder says about its own run.

:func:`read_run_record` is the one place that knows where: the cameras in
command-line order (``report.txt``), each camera's videos (the scan caches
``stages/<camera>.scan.npz`` and ``stages/<camera>.calscan.npz`` record the
file each was made from), and the inputs a person gave beside the outputs
(``corrections.csv``, ``structure.csv``, ``jca.toml`` in the folder).
:func:`check_videos` then tells whether the videos are still the ones the
run scanned (the fingerprints of ``stages/manifest.json``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.errors import ConfigError, VideoError

__all__ = ["RunCamera", "RunRecord", "read_run_record", "check_videos", "process_options", "ReviewError"]


class ReviewError(ConfigError):
    """The folder is not a reviewable cine3d output, or no longer matches its videos."""


@dataclass(frozen=True)
class RunCamera:
    """One camera of a run.

    Attributes
    ----------
    name : str
    video : Path
        The motion video (with the calibration sequence unless ``calibration_video``).
    scan : Path
        Its scan cache.
    calibration_video : Path or None
    calibration_scan : Path or None
    """

    name: str
    video: Path
    scan: Path
    calibration_video: Path | None = None
    calibration_scan: Path | None = None


@dataclass(frozen=True)
class RunRecord:
    """How a trial folder was made: enough to show it and to run it again.

    Attributes
    ----------
    folder : Path
    cameras : tuple of RunCamera
        In command-line order (a camera's 1-based position names it too).
    corrections : Path or None
        The corrections file of the run, if the folder names one.
    structure : Path or None
        The structure CSV (None: the thesis structure).
    jca : Path or None
        The JCA file (None: no angles).
    """

    folder: Path
    cameras: tuple[RunCamera, ...]
    corrections: Path | None
    structure: Path | None
    jca: Path | None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)


_REQUIRED = ("report.txt", "tracks2d.csv", "timestamps.csv", "calibration.json")


def _scan_video(path: Path) -> Path:
    """The video a scan cache was made from (its ``meta`` array: camera, path)."""
    try:
        with np.load(path, allow_pickle=True) as data:
            return Path(str(data["meta"][1]))
    except (OSError, KeyError, ValueError, IndexError) as err:
        raise ReviewError(f"{path}: unreadable scan cache ({err}); run cine3d process on the folder again") from None


def _report_cameras(report: Path) -> list[str]:
    for line in report.read_text(encoding="utf-8").splitlines():
        match = re.match(r"cameras:\s*(.+)$", line)
        if match:
            return [name.strip() for name in match.group(1).split(",") if name.strip()]
    raise ReviewError(f"{report}: no 'cameras:' line; it is not a cine3d process report, run cine3d process again")


def read_run_record(folder: str | Path) -> RunRecord:
    """The record of the run that made ``folder``.

    Raises
    ------
    ReviewError
        ``folder`` is not a ``cine3d process`` output folder (a file of
        SPEC §5 or a camera's scan cache is missing), naming what is missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ReviewError(f"{folder}: no such folder; give the --out folder of a cine3d process run")
    missing = [name for name in _REQUIRED if not (folder / name).is_file()]
    if missing:
        raise ReviewError(f"{folder}: not a cine3d process output folder (no {', '.join(missing)}); "
                          "give the --out folder of a cine3d process run")
    cameras = []
    for name in _report_cameras(folder / "report.txt"):
        scan = folder / "stages" / f"{name}.scan.npz"
        if not scan.is_file():
            raise ReviewError(f"{folder}: no scan of camera {name} ({scan}); run cine3d process on the folder again")
        calibration = folder / "stages" / f"{name}.calscan.npz"
        cameras.append(RunCamera(
            name=name, video=_scan_video(scan), scan=scan,
            calibration_video=_scan_video(calibration) if calibration.is_file() else None,
            calibration_scan=calibration if calibration.is_file() else None,
        ))
    if len(cameras) < 2:
        raise ReviewError(f"{folder}: the run had {len(cameras)} camera(s); cine3d review shows cine3d process "
                          "folders of two or more cameras")

    def beside(name: str) -> Path | None:
        return folder / name if (folder / name).is_file() else None

    return RunRecord(
        folder=folder,
        cameras=tuple(cameras),
        corrections=beside("corrections.csv"),
        structure=beside("structure.csv"),
        jca=beside("jca.toml") if (folder / "angles.csv").is_file() else None,
    )


def check_videos(record: RunRecord) -> None:
    """Raise unless every video of the run is where it was and unchanged since its scan.

    The scan stage recorded a fingerprint of each video (path, size,
    modification time, its first and last MiB, the scan options) in
    ``stages/manifest.json``; a video that is gone or whose fingerprint
    differs means the outputs no longer describe it.

    Raises
    ------
    ReviewError
        Naming every such video and saying the run must be redone.
    """
    from tracker.stages.scanning import video_fingerprint
    from tracker.stages.track import TrackParams
    from tracker.trial import TrialFolder

    trial = TrialFolder(record.folder)
    params = TrackParams()
    problems = []
    for camera in record.cameras:
        pairs = [("scan", camera.video)]
        if camera.calibration_video is not None:
            pairs.append(("calscan", camera.calibration_video))
        for kind, video in pairs:
            if not video.is_file():
                problems.append(f"{video} (camera {camera.name}) is gone")
                continue
            try:
                fresh = trial.is_fresh(f"{kind}.{camera.name}", video_fingerprint(video, params))
            except VideoError:
                fresh = False
            if not fresh:
                problems.append(f"{video} (camera {camera.name}) changed since the run")
    if problems:
        raise ReviewError(f"{record.folder}: {'; '.join(problems)}; run cine3d process on the videos again "
                          "before reviewing")


def process_options(record: RunRecord, corrections: Path | None):
    """The ``ProcessOptions`` that run the record's ``process`` again, with ``corrections``.

    The scans are cached in the folder, so the run decodes nothing
    (:mod:`tracker.stages.scanning`).

    Parameters
    ----------
    record : RunRecord
    corrections : Path or None
        The corrections file to apply (None, or a file that does not exist
        yet: none).
    """
    from tracker.corrections import read_corrections
    from tracker.formats.jca_toml import read_jca_toml
    from tracker.formats.structure_csv import read_structure_csv
    from tracker.stages.process import ProcessOptions
    from solver.structure import THESIS_STRUCTURE

    structure = read_structure_csv(record.structure) if record.structure else THESIS_STRUCTURE
    calibration = [c.calibration_video for c in record.cameras]
    return ProcessOptions(
        videos=tuple(c.video for c in record.cameras),
        out=record.folder,
        structure=structure,
        calibration_videos=tuple(calibration) if all(calibration) else None,
        corrections=read_corrections(corrections, record.names) if corrections and corrections.is_file() else None,
        jca=read_jca_toml(record.jca, length_unit=structure.unit) if record.jca else None,
        show_progress=False,
    )
