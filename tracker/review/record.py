"""What a ``cine3d process`` output folder says about its own run.

:func:`read_run_record` is the one place that knows where: the run manifest
``DIR/manifest.json`` (:meth:`tracker.trial.TrialFolder.load_manifest`,
docs/files.md) names the cameras in command-line order, each camera's
videos with their content fingerprints, the person's input files
(corrections, structure, JCA) and the run's options; the scan caches
``stages/<camera>.scan.npz`` (and ``.calscan.npz``) hold every frame's blobs.
:func:`check_videos` tells whether the videos are still the ones the run
read, and :func:`load_scans` reads the caches made from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from tracker.errors import ConfigError

__all__ = ["RunCamera", "RunRecord", "read_run_record", "check_videos", "load_scans", "process_options",
           "ReviewError"]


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
    fingerprint : str
        Its content fingerprint when the run read it (:func:`tracker.provenance.file_fingerprint`).
    calibration_video : Path or None
    calibration_fingerprint : str or None
    """

    name: str
    video: Path
    fingerprint: str
    calibration_video: Path | None = None
    calibration_fingerprint: str | None = None


@dataclass(frozen=True)
class RunRecord:
    """How a trial folder was made: enough to show it and to run it again.

    Attributes
    ----------
    folder : Path
    cameras : tuple of RunCamera
        In command-line order (a camera's 1-based position names it too).
    corrections : Path or None
        The corrections file of the run (None: it had none).
    structure : Path or None
        The structure CSV (None: the thesis structure).
    jca : Path or None
        The JCA file (None: no angles).
    options : dict
        The run's reconstruction options (``time_step_s``, ``cutoff_hz``, ``time_matching``; ``rolling_shutter``
        when it was given).
    """

    folder: Path
    cameras: tuple[RunCamera, ...]
    corrections: Path | None
    structure: Path | None
    jca: Path | None
    options: dict = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)


_REQUIRED = ("manifest", "tracks2d", "timestamps", "calibration", "report")  # keys of tracker.trial.FILE_NAMES


def _path(value) -> Path | None:
    return None if value in (None, "") else Path(value)


def read_run_record(folder: str | Path) -> RunRecord:
    """The record of the run that made ``folder`` (its ``manifest.json``).

    Raises
    ------
    ReviewError
        ``folder`` is not a ``cine3d process`` output folder (a file of
        SPEC §5 or the manifest is missing or unreadable, the run was not
        ``process`` or had fewer than two cameras), naming what is wrong.
    """
    from tracker.trial import FILE_NAMES, TrialFolder

    folder = Path(folder)
    if not folder.is_dir():
        raise ReviewError(f"{folder}: no such folder; give the --out folder of a cine3d process run")
    # Checked before TrialFolder(folder), which would make stages/ in any folder.
    missing = [FILE_NAMES[name] for name in _REQUIRED if not (folder / FILE_NAMES[name]).is_file()]
    if missing:
        raise ReviewError(f"{folder}: not a cine3d process output folder (no {', '.join(missing)}); "
                          "give the --out folder of a cine3d process run, or run it again with this cine3d")
    manifest = TrialFolder(folder).load_manifest()
    try:
        cameras = tuple(
            RunCamera(name=c["name"], video=Path(c["video"]), fingerprint=c["fingerprint"],
                      calibration_video=_path(c.get("calibration_video")),
                      calibration_fingerprint=c.get("calibration_fingerprint"))
            for c in manifest["cameras"])
        record = RunRecord(folder=folder, cameras=cameras, corrections=_path(manifest.get("corrections")),
                           structure=_path(manifest.get("structure")), jca=_path(manifest.get("jca")),
                           options=dict(manifest.get("options") or {}))
    except (KeyError, TypeError) as err:
        raise ReviewError(f"{folder / 'manifest.json'}: incomplete ({err}); run cine3d process again") from None
    if manifest.get("command") not in ("process", "demo") or len(cameras) < 2:
        raise ReviewError(f"{folder}: made by cine3d {manifest.get('command')} with {len(cameras)} camera(s); "
                          "cine3d review shows cine3d process folders of two or more cameras")
    return record


def check_videos(record: RunRecord) -> None:
    """Raise unless every video of the run is where it was, with the content it had.

    Raises
    ------
    ReviewError
        Naming every video that is gone or changed, and saying the run must
        be redone.
    """
    from tracker.provenance import file_fingerprint

    problems = []
    for camera in record.cameras:
        pairs = [(camera.video, camera.fingerprint)]
        if camera.calibration_video is not None:
            pairs.append((camera.calibration_video, camera.calibration_fingerprint))
        for video, expected in pairs:
            if not video.is_file():
                problems.append(f"{video} (camera {camera.name}) is gone")
            elif file_fingerprint(video) != expected:
                problems.append(f"{video} (camera {camera.name}) changed since the run")
    if problems:
        raise ReviewError(f"{record.folder}: {'; '.join(problems)}; run cine3d process on the videos again "
                          "before reviewing")


def load_scans(record: RunRecord) -> dict:
    """Each camera's motion scan (its blobs per frame) from the folder's cache.

    Raises
    ------
    ReviewError
        A cache is missing or was not made from the run's video.
    """
    from tracker.camera import TrackParams
    from tracker.formats.scan_npz import CacheMiss
    from tracker.pipeline.cameras import scan_options
    from tracker.stages.shutter import scan_readouts
    from tracker.trial import TrialFolder

    trial = TrialFolder(record.folder)
    scans = {}
    readouts = scan_readouts(record.options.get("rolling_shutter") or (), len(record.cameras))
    for camera, readout in zip(record.cameras, readouts):
        cache = trial.scan_cache(camera.name, camera.video, scan_options(TrackParams(), readout),
                                 content=camera.fingerprint)
        try:
            scans[camera.name] = cache.load()
        except CacheMiss as miss:
            raise ReviewError(f"{cache.path}: {miss}; run cine3d process on the folder again") from None
    return scans


def process_options(record: RunRecord, corrections: Path | None):
    """The ``ProcessOptions`` that run the record's ``process`` again, with ``corrections``.

    The scans are cached in the folder, so the run decodes nothing
    (:mod:`tracker.pipeline.cameras`).

    Parameters
    ----------
    record : RunRecord
    corrections : Path or None
        The corrections file to apply (None, or a file that does not exist
        yet: none).
    """
    from solver.structure import THESIS_STRUCTURE
    from tracker.corrections import read_corrections
    from tracker.formats.jca_toml import read_jca_toml
    from tracker.formats.structure_csv import read_structure_csv
    from tracker.pipeline.options import ProcessOptions
    from tracker.stages.reconstruct import ReconstructParams

    structure = read_structure_csv(record.structure) if record.structure else THESIS_STRUCTURE
    calibration = [c.calibration_video for c in record.cameras]
    o = record.options
    try:
        reconstruct = ReconstructParams(time_step_s=o.get("time_step_s"), cutoff_hz=o.get("cutoff_hz"),
                                        method=o.get("time_matching", "cubic"))
    except ValueError as error:
        raise ReviewError(f"{record.folder / 'manifest.json'}: {error}; run cine3d process again") from None
    return ProcessOptions(
        videos=tuple(c.video for c in record.cameras),
        out=record.folder,
        structure=structure,
        structure_path=record.structure,
        calibration_videos=tuple(calibration) if all(calibration) else None,
        corrections=read_corrections(corrections, record.names) if corrections and corrections.is_file() else None,
        jca=read_jca_toml(record.jca, length_unit=structure.unit) if record.jca else None,
        reconstruct=reconstruct,
        show_progress=False,
        rolling_shutter=tuple(o.get("rolling_shutter") or ()),  # the run's --rolling-shutter, as given
    )
