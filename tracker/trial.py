"""The one place that knows the output folder (``--out DIR``).

Every artefact a run writes or reads has its ``save_…`` / ``load_…`` on
:class:`TrialFolder` (and :meth:`~TrialFolder.exists`), in the types of
:mod:`tracker.artefacts`; the caches too (:meth:`~TrialFolder.scan_cache`, :meth:`~TrialFolder.tracks_cache`).
:class:`MemoryTrial` is the in-memory twin with the same methods, for
tests. Layout of a trial folder::

    DIR/timestamps.csv       every camera's frame times
    DIR/tracks2d.csv         every camera's 2D rows
    DIR/calibration.json     per-camera DLT calibration
    DIR/points3d.csv         3D trajectories
    DIR/points3d.c3d         the same for biomechanics software
    DIR/points3d.trc         the same for OpenSim (mm, y up)
    DIR/angles.csv           ankle angles (with --jca)
    DIR/report.txt           what was done, figures, WARNING lines
    DIR/<name>.png           plots
    DIR/stages/              the caches a re-run reuses: the scans and each camera's tracks
        <camera>.scan.npz, <camera>.calscan.npz, <camera>.tracks.npz, calibration.npz
    DIR/manifest.json        the run that made the set: inputs, options, files

A run (:meth:`TrialFolder.open_run`) writes its outputs into a staging
folder and switches them in as one set at its end
(:mod:`tracker.formats.output_set`), under a lock on the folder. The
caches are addressed by content: a scan's key is the fingerprint
(:func:`tracker.provenance.fingerprint`) of the video's
:func:`~tracker.provenance.file_fingerprint` and the scan options; a
camera's tracks' key that of everything its identification and tracking
read (its scans' keys, its corrections rows, the structure, its lens, the
options, the code). Every file is written whole or not at all
(:mod:`tracker.formats.atomic`).
"""

from __future__ import annotations

import abc
import contextlib
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from tracker.artefacts import AnglesResult, Points3D, Timeline, Tracks2D
from tracker.errors import ConfigError, OutputError
from tracker.formats.angles_csv import read_angles_csv, write_angles_csv
from tracker.formats.atomic import atomic_write_bytes, atomic_write_text
from tracker.formats.c3d import write_points_c3d
from tracker.formats.calibration_json import Calibration, read_calibration_json, write_calibration_json
from tracker.formats.output_set import JOURNAL, NEW, OLD, FolderLock, read_json, recover, remove_tree, sibling, switch_in
from tracker.formats.points3d_csv import read_points3d_csv, write_points3d_csv
from tracker.formats.scan_npz import ScanCache
from tracker.formats.stage_npz import StageCache
from tracker.formats.timestamps_csv import read_timestamps_csv, write_timestamps_csv
from tracker.formats.tracks2d_csv import read_tracks2d_csv, write_tracks2d_csv
from tracker.formats.trc import write_points_trc
from tracker.provenance import FileFingerprints, canonical, code_version, file_sha256, fingerprint, run_manifest

__all__ = ["TrialFolder", "MemoryTrial", "FILE_NAMES"]

logger = logging.getLogger(__name__)

FILE_NAMES: dict[str, str] = {
    "timestamps": "timestamps.csv",
    "tracks2d": "tracks2d.csv",
    "calibration": "calibration.json",
    "points3d": "points3d.csv",
    "points3d_c3d": "points3d.c3d",
    "points3d_trc": "points3d.trc",
    "angles": "angles.csv",
    "report": "report.txt",
    "manifest": "manifest.json",
}
"""Artefact -> file name in the trial folder (SPEC §5; ``manifest`` is the run manifest, docs/files.md)."""

STAGES_FOLDER = "stages"
RUN_MANIFEST = FILE_NAMES["manifest"]
RUN_MANIFEST_FORMAT = 1


def _absolute(path: str | os.PathLike[str] | None) -> str | None:
    return None if path is None else str(Path(path).resolve())


def _is_output_name(name: str, listed: set[str]) -> bool:
    """Whether a folder entry is a run's output (dropped when a new set comes in)."""
    return (name in listed or name in FILE_NAMES.values()
            or (name.endswith(".png") and (name.startswith("trajectories_") or name == "angles.png")))


class _Artefacts(abc.ABC):
    """The artefact methods, written once over a few storage primitives.

    Subclasses say where bytes go (``_save``/``_load``/``_exists``), where
    the scan cache lives (``_stage_file``) and how a run's outputs are
    staged (``_staged``); the formats are the format modules' own writers
    and readers in both cases.
    """

    # --- storage primitives (subclasses) ---------------------------------
    @abc.abstractmethod
    def _save(self, key: str, writer, value) -> None:
        """Store ``value`` under relative path ``key`` using ``writer(path, value)``."""

    @abc.abstractmethod
    def _load(self, key: str, reader):
        """Return ``reader(path)`` of what is stored under ``key``."""

    @abc.abstractmethod
    def _exists(self, key: str) -> bool:
        """Whether something is stored under ``key``."""

    @abc.abstractmethod
    def _stage_file(self, name: str) -> Path:
        """A file of the ``stages/`` cache, on disk (a worker process writes it)."""

    @abc.abstractmethod
    def _staged(self):
        """Context manager of one run's staging; yields ``commit(build)``, ``build(files) -> manifest``."""

    def exists(self, name: str) -> bool:
        """Whether the folder holds artefact ``name`` (a key of :data:`FILE_NAMES`) or plot ``name`` (``angles.png``).

        Raises
        ------
        KeyError
            ``name`` is neither.
        """
        key = FILE_NAMES.get(name, name)
        if key not in FILE_NAMES.values() and not key.endswith(".png"):
            raise KeyError(f"{name!r} is neither an artefact of FILE_NAMES nor a plot's .png file")
        return self._exists(key)

    # --- timestamps and 2D tracks ------------------------------------------
    def save_timestamps(self, timelines: Mapping[str, Timeline]) -> None:
        """Write ``timestamps.csv``: camera name -> its timeline, in camera order."""
        self._save(FILE_NAMES["timestamps"], write_timestamps_csv, timelines)

    def load_timestamps(self) -> dict[str, Timeline]:
        """Read ``timestamps.csv`` (see :func:`~tracker.formats.timestamps_csv.read_timestamps_csv`
        for the fields the file does not hold)."""
        return self._load(FILE_NAMES["timestamps"], read_timestamps_csv)

    def save_tracks2d(self, tracks: Mapping[str, Tracks2D]) -> None:
        """Write ``tracks2d.csv``: camera name -> its rows, in camera order."""
        self._save(FILE_NAMES["tracks2d"], write_tracks2d_csv, tracks)

    def load_tracks2d(self) -> dict[str, Tracks2D]:
        """Read ``tracks2d.csv``: camera name -> its rows (:meth:`Tracks2D.from_rows`)."""
        return self._load(FILE_NAMES["tracks2d"], read_tracks2d_csv)

    # --- calibration, 3D, angles -------------------------------------------
    def save_calibration(self, calibration: Calibration) -> None:
        """Write ``calibration.json``."""
        self._save(FILE_NAMES["calibration"], write_calibration_json, calibration)

    def load_calibration(self) -> Calibration:
        """Read ``calibration.json`` back, rebuilding the DLT cameras."""
        return self._load(FILE_NAMES["calibration"], read_calibration_json)

    def save_points3d(self, points: Points3D, unit: str = "cm", *, c3d: bool = True) -> None:
        """Write ``points3d.csv`` and, with ``c3d`` and at least 2 samples, ``points3d.c3d`` and ``points3d.trc``.

        Parameters
        ----------
        points : Points3D
        unit : str
            The structure's length unit (the C3D and the TRC convert it to mm).
        c3d : bool
            Also write the C3D and the TRC (their times must be uniform).
        """
        self._save(FILE_NAMES["points3d"], write_points3d_csv, points)
        if c3d and len(points.times) >= 2:
            self._save(FILE_NAMES["points3d_c3d"], lambda path, p: write_points_c3d(
                path, p.times, p.names, p.points, p.residual, unit), points)
            self._save(FILE_NAMES["points3d_trc"],
                       lambda path, p: write_points_trc(path, p.times, p.names, p.points, unit), points)

    def load_points3d(self, cameras: Sequence[str] | None = None) -> Points3D:
        """Read ``points3d.csv`` (``cameras``: the run's, the order of ``dropped``; see
        :func:`~tracker.formats.points3d_csv.read_points3d_csv`)."""
        return self._load(FILE_NAMES["points3d"], lambda path: read_points3d_csv(path, cameras))

    def save_angles(self, angles: AnglesResult) -> None:
        """Write ``angles.csv``."""
        self._save(FILE_NAMES["angles"], write_angles_csv, angles)

    def load_angles(self) -> AnglesResult:
        """Read ``angles.csv``."""
        return self._load(FILE_NAMES["angles"], read_angles_csv)

    # --- report and plots ----------------------------------------------------
    def save_report(self, text: str) -> None:
        """Write ``report.txt`` (see :func:`tracker.report.report.render_report`)."""
        self._save(FILE_NAMES["report"], atomic_write_text, str(text))

    def load_report(self) -> str:
        """The text of ``report.txt``."""
        return self._load(FILE_NAMES["report"], lambda path: Path(path).read_text(encoding="utf-8"))

    @staticmethod
    def _plot_key(name: str) -> str:
        return name if name.endswith(".png") else f"{name}.png"

    def save_plot(self, name: str, png: bytes) -> None:
        """Write the PNG bytes ``png`` as ``<name>.png`` (see :mod:`tracker.report.plots`)."""
        self._save(self._plot_key(name), atomic_write_bytes, bytes(png))

    # --- the scan cache ------------------------------------------------------
    def scan_cache(self, camera: str, video: str | os.PathLike[str], options: str, *,
                   calibration: bool = False, content: str | None = None) -> ScanCache:
        """The cache of ``camera``'s scan of ``video`` made with scan options ``options``.

        The cache key is the :func:`~tracker.provenance.fingerprint` of the
        video's content and ``options``; the video's content fingerprint is
        noted for the run manifest.

        Parameters
        ----------
        camera : str
        video : path-like
        options : str
            The scan options' identity (``repr`` of the scan parameters).
        calibration : bool
            The camera's separate calibration video (``<camera>.calscan.npz``)
            rather than its motion video (``<camera>.scan.npz``).
        content : str, optional
            The video's :func:`~tracker.provenance.file_fingerprint` when it
            is known already (e.g. from the run manifest); else it is computed.

        Raises
        ------
        ConfigError
            ``content`` not given and the video cannot be read.
        """
        where = str(Path(video).resolve())
        content = content or self.__dict__.setdefault("_files", FileFingerprints()).of(where)
        self.__dict__.setdefault("_fingerprints", {})[where] = content
        name = f"{camera}.{'calscan' if calibration else 'scan'}.npz"
        return ScanCache(self._stage_file(name), camera, fingerprint(content, options))

    def tracks_cache(self, camera: str, scans: Sequence[ScanCache], *, manual: Sequence, structure, params,
                     lens=None) -> StageCache:
        """The cache of ``camera``'s identification and tracks (:mod:`tracker.formats.stage_npz`).

        Its key is the fingerprint of all they are made from, each in full
        (:func:`~tracker.provenance.canonical`): ``scans`` (the camera's
        motion scan's cache, then its calibration scan's) by their keys,
        ``manual`` (its rows of the corrections file), the ``structure``,
        its ``lens`` (``process --lens``), the options ``params``
        (TrackParams), and the code (:func:`~tracker.provenance.code_version`).
        """
        key = fingerprint("tracks", [scan.key for scan in scans], canonical(list(manual)), canonical(structure),
                          canonical(lens), canonical(params), code_version())
        return StageCache(self._stage_file(f"{camera}.tracks.npz"), camera, key)

    def calibration_cache(self, cameras: Sequence[str], control_points: Sequence, structure) -> StageCache:
        """The cache of every camera's DLT fit and the leave-out validation (``stages/calibration.npz``).

        Keyed by what they are made from: the cameras' names and identified
        control points (``control_points``, each (M, 2) px), the
        ``structure`` and the code; so an edit of the targets' corrections
        leaves it valid.
        """
        key = fingerprint("calibration", list(cameras), canonical(list(control_points)), canonical(structure),
                          code_version())
        return StageCache(self._stage_file("calibration.npz"), "calibration", key)

    def has_tracks_cache(self, camera: str) -> bool:
        """Whether ``camera`` has a tracks cache file at all (whatever its key; nothing is read)."""
        return self._stage_file(f"{camera}.tracks.npz").is_file()

    # --- the run and its manifest --------------------------------------------
    @contextlib.contextmanager
    def open_run(
        self,
        command: str,
        videos: Sequence[str | os.PathLike[str]],
        *,
        cameras: Sequence[str],
        calibration_videos: Sequence[str | os.PathLike[str]] | None = None,
        corrections: str | os.PathLike[str] | None = None,
        structure: str | os.PathLike[str] | None = None,
        jca: str | os.PathLike[str] | None = None,
        options: dict | None = None,
    ) -> Iterator[None]:
        """One run: the outputs saved in the block become the folder's set, whole, at its end.

        Outputs saved in the block go to a staging area; leaving the block
        without an exception writes ``manifest.json`` (:meth:`load_manifest`)
        and switches the set in at once, dropping the files of an earlier
        run that this run did not make. An exception (Ctrl-C too) discards
        the staged outputs and leaves the earlier set as it was. The
        ``stages/`` cache is written in place throughout. On disk a second
        run into the same folder is refused while this one holds it.

        Parameters
        ----------
        command : {"process", "track", "demo"}
        videos : sequence of path
            The motion videos, in camera order.
        cameras : sequence of str
            The cameras' names, in the same order.
        calibration_videos : sequence of path, optional
        corrections, structure, jca : path, optional
            The person's input files (None: not given / the default).
        options : dict, optional
            The run's options (JSON-able).

        Raises
        ------
        OutputError
            Another run holds the folder, or the set cannot be written or
            switched in (the earlier set stays).
        """
        run = {
            "command": command,
            "videos": [_absolute(v) for v in videos],
            "calibration_videos": None if calibration_videos is None else [_absolute(v) for v in calibration_videos],
            "cameras": list(cameras),
            "corrections": _absolute(corrections),
            "structure": _absolute(structure),
            "jca": _absolute(jca),
            "options": dict(options or {}),
        }
        with self._staged() as commit:
            yield
            commit(lambda files: self._run_manifest(run, files))

    def _run_manifest(self, run: dict, files: dict[str, str]) -> dict[str, Any]:
        """The manifest of ``run`` whose set holds ``files`` (relative name -> SHA-256)."""
        return run_manifest(run, files, self.__dict__.get("_fingerprints", {}), RUN_MANIFEST_FORMAT)

    def load_manifest(self) -> dict[str, Any]:
        """The run manifest ``manifest.json`` of the set in the folder (docs/files.md).

        Raises
        ------
        ConfigError
            If there is none (no run finished here) or it is unreadable.
        """
        manifest = self._load(RUN_MANIFEST, lambda path: read_json(Path(path)))
        if manifest is None or manifest.get("format") != RUN_MANIFEST_FORMAT:
            raise ConfigError(f"{RUN_MANIFEST} of the output folder is unreadable; run cine3d process again")
        return manifest


class TrialFolder(_Artefacts):
    """A trial's output folder on disk.

    Parameters
    ----------
    path : path-like
        The folder (``--out DIR``); created with its ``stages/`` sub-folder.

    Raises
    ------
    OutputError
        If the folder cannot be created or written.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.stages = self.path / STAGES_FOLDER
        self._recover_if_interrupted()  # first: it may put stages/ back
        try:
            self.stages.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(
                f"cannot create output folder {self.path}: {err.strerror}; "
                "choose an --out folder you can write"
            ) from err
        if not os.access(self.stages, os.W_OK | os.X_OK):
            raise OutputError(f"output folder {self.path} is not writable; choose an --out folder you can write")
        self._staging: Path | None = None  # where a run's outputs go until they are switched in

    def __repr__(self) -> str:
        return f"TrialFolder({str(self.path)!r})"

    def _stage_file(self, name: str) -> Path:
        return self.stages / name

    def _where(self, key: str) -> Path:
        """The file of ``key``: in the staging folder while a run is open."""
        return (self.path if self._staging is None else self._staging) / key

    def _save(self, key: str, writer, value) -> None:
        writer(self._where(key), value)

    def _load(self, key: str, reader):
        path = self._where(key)
        if not path.exists():
            raise ConfigError(f"{path} does not exist; run cine3d process (or track) to make it first")
        return reader(path)

    def _exists(self, key: str) -> bool:
        return self._where(key).is_file()

    def _recover_if_interrupted(self) -> None:
        """Bring back one whole set now if a run was stopped mid-switch (unless a run holds the folder)."""
        folder = self.path.resolve()
        if not folder.parent.is_dir() or not any(sibling(folder, s).exists() for s in (NEW, OLD, JOURNAL)):
            return
        with contextlib.suppress(OutputError), FolderLock(folder):
            recover(folder, RUN_MANIFEST)

    @contextlib.contextmanager
    def _staged(self):
        folder = self.path.resolve()
        with FolderLock(folder):
            recover(folder, RUN_MANIFEST)
            staging = sibling(folder, NEW)
            try:
                staging.mkdir()
            except OSError as err:
                raise OutputError(
                    f"cannot make the staging folder {staging}: {err.strerror}; "
                    "choose an --out folder whose parent folder you can write"
                ) from err
            self._staging = staging
            try:
                yield lambda build: self._switch_in(folder, staging, build)
            finally:
                self._staging = None
                remove_tree(staging)

    def _switch_in(self, folder: Path, staging: Path, build) -> None:
        """Write the manifest of the staged files, then make them the folder's set."""
        files = {str(p.relative_to(staging)): file_sha256(p) for p in sorted(staging.rglob("*")) if p.is_file()}
        manifest = build(files)
        atomic_write_text(staging / RUN_MANIFEST, json.dumps(manifest, indent=2) + "\n")
        earlier = read_json(folder / RUN_MANIFEST) or {}
        listed = {name.split("/")[0] for name in earlier.get("files", {})}
        switch_in(folder, staging, manifest["run_id"], lambda name: _is_output_name(name, listed))
        logger.debug("switched in run %s: %d files in %s", manifest["run_id"], len(files), folder)


class MemoryTrial(_Artefacts):
    """The in-memory twin of :class:`TrialFolder`, for tests.

    Artefacts are kept as the bytes their writers produce (so a save/load
    round trip exercises the real formats) in :attr:`files`, keyed by their
    name in a trial folder. The scan cache, which worker processes write,
    lives in a private temporary folder removed with the object.
    """

    def __init__(self) -> None:
        self.files: dict[str, bytes] = {}
        self._scratch: tempfile.TemporaryDirectory | None = None
        self._produced: set[str] | None = None  # the outputs saved by the open run

    def __repr__(self) -> str:
        return f"MemoryTrial({len(self.files)} files)"

    def _stage_file(self, name: str) -> Path:
        if self._scratch is None:
            self._scratch = tempfile.TemporaryDirectory(prefix="cine3d-memorytrial-")
        return Path(self._scratch.name) / name

    def _save(self, key: str, writer, value) -> None:
        with tempfile.TemporaryDirectory(prefix="cine3d-memorytrial-") as folder:
            path = Path(folder) / key
            writer(path, value)
            self.files[key] = path.read_bytes()
        if self._produced is not None:
            self._produced.add(key)

    def _load(self, key: str, reader):
        if key not in self.files:
            raise ConfigError(f"{key} was not saved in this MemoryTrial; run cine3d process (or track) to make it first")
        with tempfile.TemporaryDirectory(prefix="cine3d-memorytrial-") as folder:
            path = Path(folder) / key
            path.write_bytes(self.files[key])
            return reader(path)

    def _exists(self, key: str) -> bool:
        return key in self.files

    @contextlib.contextmanager
    def _staged(self):
        before = dict(self.files)
        self._produced = set()

        def commit(build) -> None:
            produced = {key: self.files[key] for key in sorted(self._produced)}
            manifest = build({key: hashlib.sha256(data).hexdigest() for key, data in produced.items()})
            self.files = {**produced, RUN_MANIFEST: (json.dumps(manifest, indent=2) + "\n").encode()}

        try:
            yield commit
        except BaseException:
            self.files = before
            raise
        finally:
            self._produced = None
