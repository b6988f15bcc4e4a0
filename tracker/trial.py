"""The one place that knows the output folder (``--out DIR``).

Every artefact a stage reads or writes has a ``save_…`` / ``load_…`` /
``…_exists`` on :class:`TrialFolder`; :class:`MemoryTrial` is the in-memory
twin with the same methods, for tests. Layout of a trial folder::

    DIR/timestamps.csv       every camera's frame times (merged)
    DIR/tracks2d.csv         every camera's 2D tracks (merged)
    DIR/calibration.json     per-camera DLT calibration
    DIR/points3d.csv         3D trajectories
    DIR/points3d.c3d         the same for biomechanics software
    DIR/points3d.trc         the same for OpenSim (mm, y up)
    DIR/angles.csv           ankle angles (with --jca)
    DIR/report.txt           what was done, figures, WARNING lines
    DIR/<name>.png           plots
    DIR/stages/              per-camera intermediate files a re-run reuses:
        <camera>.timestamps.csv, <camera>.tracks2d.csv, <name>.npz, ...
        manifest.json        per stage: the fingerprint of its inputs
    DIR/manifest.json        the run that made the set: inputs, options, files

A run (:meth:`TrialFolder.open_run`) writes its outputs into a staging
folder and switches them in as one set at its end
(:mod:`tracker.formats.output_set`), under a lock on the folder.

The manifest makes re-runs cheap: a stage computes a fingerprint of its
inputs (video identity, options, corrections digest: see
:func:`file_fingerprint` and :func:`fingerprint`), asks
:meth:`TrialFolder.is_fresh` and, after writing its output,
:meth:`TrialFolder.record`. Every file is written whole or not at all
(:mod:`tracker.formats.atomic`).
"""

from __future__ import annotations

import abc
import contextlib
import hashlib
import io
import json
import logging
import os
import tempfile
from collections.abc import Iterator, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from tracker.errors import ConfigError, OutputError
from tracker.formats.atomic import atomic_write_bytes, atomic_write_text
from tracker.formats.c3d import write_points_c3d
from tracker.formats.trc import write_points_trc
from tracker.formats.output_set import JOURNAL, NEW, OLD, FolderLock, read_json, recover, remove_tree, sibling, switch_in
from tracker.formats.calibration_json import Calibration, read_calibration_json, write_calibration_json
from tracker.provenance import file_fingerprint, file_sha256, fingerprint, run_manifest
from tracker.formats.csv_rows import (
    AnglesTable,
    Points3DTable,
    TimestampsTable,
    Tracks2DTable,
    read_angles_csv,
    read_points3d_csv,
    read_timestamps_csv,
    read_tracks2d_csv,
    write_angles_csv,
    write_points3d_csv,
    write_timestamps_csv,
    write_tracks2d_csv,
)

__all__ = ["TrialFolder", "MemoryTrial", "FILE_NAMES", "file_fingerprint", "fingerprint"]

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
}
"""Artefact -> file name in the trial folder (SPEC §5)."""

STAGES_FOLDER = "stages"
MANIFEST = "manifest.json"  # in stages/: per stage, the fingerprint of its inputs
RUN_MANIFEST = "manifest.json"  # in the folder itself: the run that made the set (docs/files.md)
RUN_MANIFEST_FORMAT = 1


def _absolute(path: str | os.PathLike[str] | None) -> str | None:
    return None if path is None else str(Path(path).resolve())


def _is_output_name(name: str, listed: set[str]) -> bool:
    """Whether a folder entry is a run's output (dropped when a new set comes in)."""
    return (name in listed or name == RUN_MANIFEST or name in FILE_NAMES.values()
            or (name.endswith(".png") and (name.startswith("trajectories_") or name == "angles.png")))


def _digest(value: Any) -> str:
    """A stored fingerprint: strings as given, anything else hashed."""
    return value if isinstance(value, str) else fingerprint(value)


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


class _Artefacts(abc.ABC):
    """The artefact methods, written once over a few storage primitives.

    Subclasses say where bytes go (``_save``/``_load``/``_exists``) and
    where the manifest lives; the formats are the format modules' own
    writers and readers in both cases.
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
    def _manifest(self) -> dict[str, Any]:
        """A copy of the manifest (stage -> entry)."""

    @abc.abstractmethod
    def _write_manifest(self, manifest: dict[str, Any]) -> None:
        """Replace the manifest."""

    # --- keys ------------------------------------------------------------
    @staticmethod
    def _key(artefact: str, camera: str | None = None) -> str:
        name = FILE_NAMES[artefact]
        return name if camera is None else f"{STAGES_FOLDER}/{camera}.{name}"

    # --- timestamps ------------------------------------------------------
    def save_timestamps(self, table: TimestampsTable, camera: str | None = None) -> None:
        """Write ``timestamps.csv`` (merged) or one camera's ``stages/<camera>.timestamps.csv``."""
        self._save(self._key("timestamps", camera), write_timestamps_csv, table)

    def load_timestamps(self, camera: str | None = None) -> TimestampsTable:
        """Read what :meth:`save_timestamps` wrote."""
        return self._load(self._key("timestamps", camera), read_timestamps_csv)

    def timestamps_exists(self, camera: str | None = None) -> bool:
        return self._exists(self._key("timestamps", camera))

    # --- tracks2d --------------------------------------------------------
    def save_tracks2d(self, table: Tracks2DTable, camera: str | None = None) -> None:
        """Write ``tracks2d.csv`` (merged) or one camera's ``stages/<camera>.tracks2d.csv``."""
        self._save(self._key("tracks2d", camera), write_tracks2d_csv, table)

    def load_tracks2d(self, camera: str | None = None) -> Tracks2DTable:
        """Read what :meth:`save_tracks2d` wrote."""
        return self._load(self._key("tracks2d", camera), read_tracks2d_csv)

    def tracks2d_exists(self, camera: str | None = None) -> bool:
        return self._exists(self._key("tracks2d", camera))

    # --- calibration -----------------------------------------------------
    def save_calibration(self, calibration: Calibration) -> None:
        """Write ``calibration.json``."""
        self._save(self._key("calibration"), write_calibration_json, calibration)

    def load_calibration(self) -> Calibration:
        """Read ``calibration.json`` back, rebuilding the DLT cameras."""
        return self._load(self._key("calibration"), read_calibration_json)

    def calibration_exists(self) -> bool:
        return self._exists(self._key("calibration"))

    # --- points3d --------------------------------------------------------
    def save_points3d(self, table: Points3DTable, unit: str = "cm", *, c3d: bool = True) -> None:
        """Write ``points3d.csv`` and, with ``c3d`` and at least 2 samples, ``points3d.c3d`` and ``points3d.trc``.

        Parameters
        ----------
        table : Points3DTable
        unit : str
            The structure's length unit (the C3D converts it to mm).
        c3d : bool
            Also write the C3D and the TRC (their times must be uniform).
        """
        self._save(self._key("points3d"), write_points3d_csv, table)
        if c3d and table.time.shape[0] >= 2:
            self._save(
                self._key("points3d_c3d"),
                lambda path, t: write_points_c3d(path, t.time, t.names, t.points, t.residual, unit),
                table,
            )
            self._save(self._key("points3d_trc"),
                       lambda path, t: write_points_trc(path, t.time, t.names, t.points, unit), table)

    def load_points3d(self) -> Points3DTable:
        """Read ``points3d.csv``."""
        return self._load(self._key("points3d"), read_points3d_csv)

    def points3d_exists(self) -> bool:
        return self._exists(self._key("points3d"))

    def points3d_c3d_exists(self) -> bool:
        return self._exists(self._key("points3d_c3d"))

    def points3d_trc_exists(self) -> bool:
        return self._exists(self._key("points3d_trc"))

    # --- angles ----------------------------------------------------------
    def save_angles(self, table: AnglesTable) -> None:
        """Write ``angles.csv``."""
        self._save(self._key("angles"), write_angles_csv, table)

    def load_angles(self) -> AnglesTable:
        """Read ``angles.csv``."""
        return self._load(self._key("angles"), read_angles_csv)

    def angles_exists(self) -> bool:
        return self._exists(self._key("angles"))

    # --- report ----------------------------------------------------------
    def save_report(self, text: str) -> None:
        """Write ``report.txt`` (see :func:`tracker.stages.report.render_report`)."""
        self._save(self._key("report"), atomic_write_text, str(text))

    def load_report(self) -> str:
        """The text of ``report.txt``."""
        return self._load(self._key("report"), lambda path: Path(path).read_text(encoding="utf-8"))

    def report_exists(self) -> bool:
        return self._exists(self._key("report"))

    # --- plots -----------------------------------------------------------
    @staticmethod
    def _plot_key(name: str) -> str:
        return name if name.endswith(".png") else f"{name}.png"

    def save_plot(self, name: str, png: bytes) -> None:
        """Write the PNG bytes ``png`` as ``<name>.png`` (see :mod:`tracker.stages.plots`)."""
        self._save(self._plot_key(name), atomic_write_bytes, bytes(png))

    def load_plot(self, name: str) -> bytes:
        """The PNG bytes of plot ``name``."""
        return self._load(self._plot_key(name), lambda path: Path(path).read_bytes())

    def plot_exists(self, name: str) -> bool:
        return self._exists(self._plot_key(name))

    # --- intermediate stage arrays ----------------------------------------
    @staticmethod
    def _stage_key(name: str) -> str:
        return f"{STAGES_FOLDER}/{name if name.endswith('.npz') else name + '.npz'}"

    def save_stage_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Write named arrays as ``stages/<name>.npz`` (e.g. ``cam1.detections``)."""
        self._save(self._stage_key(name), atomic_write_bytes, _npz_bytes(arrays))

    def load_stage_arrays(self, name: str) -> dict[str, np.ndarray]:
        """The arrays :meth:`save_stage_arrays` wrote (object arrays allowed)."""
        def read(path):
            with np.load(path, allow_pickle=True) as data:
                return {key: data[key] for key in data.files}
        return self._load(self._stage_key(name), read)

    def stage_arrays_exists(self, name: str) -> bool:
        return self._exists(self._stage_key(name))

    # --- manifest --------------------------------------------------------
    def is_fresh(self, stage: str, fingerprint_: Any) -> bool:
        """Whether ``stage``'s recorded inputs equal ``fingerprint_``.

        Parameters
        ----------
        stage : str
            A stage output's name, e.g. ``scan.cam1``.
        fingerprint_ : str or JSON-able
            The fingerprint of the inputs this run would use.
        """
        entry = self._manifest().get(stage)
        return isinstance(entry, dict) and entry.get("fingerprint") == _digest(fingerprint_)

    def record(self, stage: str, fingerprint_: Any) -> None:
        """Remember that ``stage`` was made from inputs ``fingerprint_``."""
        manifest = self._manifest()
        manifest[stage] = {
            "fingerprint": _digest(fingerprint_),
            "recorded": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        self._write_manifest(manifest)

    def forget(self, stage: str) -> None:
        """Drop ``stage`` from the manifest (its output will be re-made)."""
        manifest = self._manifest()
        if manifest.pop(stage, None) is not None:
            self._write_manifest(manifest)

    # --- the run and its manifest ----------------------------------------
    def note_video(self, path: str | os.PathLike[str], fingerprint_: str) -> None:
        """Remember the :func:`file_fingerprint` of a video this run reads (for the run manifest)."""
        self.__dict__.setdefault("_fingerprints", {})[str(Path(path).resolve())] = fingerprint_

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

    @abc.abstractmethod
    def _staged(self):
        """Context manager of one run's staging; yields ``commit(build)``, ``build(files) -> manifest``."""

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

    def manifest_exists(self) -> bool:
        return self._exists(RUN_MANIFEST)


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

    def file_path(self, artefact: str, camera: str | None = None) -> Path:
        """Where an artefact of :data:`FILE_NAMES` lives (merged or one camera's)."""
        return self.path / self._key(artefact, camera)

    def stage_path(self, name: str) -> Path:
        """A path in ``stages/`` for a stage's own intermediate file."""
        return self.stages / name

    def plot_path(self, name: str) -> Path:
        """Where plot ``name`` lives (``.png`` added when missing)."""
        return self.path / self._plot_key(name)

    def _where(self, key: str) -> Path:
        """The file of ``key``: in the staging folder while a run is open (``stages/`` always in place)."""
        if self._staging is not None and not key.startswith(STAGES_FOLDER + "/"):
            return self._staging / key
        return self.path / key

    def _save(self, key: str, writer, value) -> None:
        writer(self._where(key), value)

    def _load(self, key: str, reader):
        path = self._where(key)
        if not path.exists():
            raise ConfigError(f"{path} does not exist; run the stage that makes it first")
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

    def _manifest(self) -> dict[str, Any]:
        path = self.stages / MANIFEST
        if not path.exists():
            return {}
        try:
            manifest = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            logger.warning("ignoring unreadable %s (%s): every stage will run again", path, err)
            return {}
        return manifest if isinstance(manifest, dict) else {}

    def _write_manifest(self, manifest: dict[str, Any]) -> None:
        atomic_write_text(self.stages / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")


class MemoryTrial(_Artefacts):
    """The in-memory twin of :class:`TrialFolder`, for tests.

    Artefacts are kept as the bytes their writers produce (so a save/load
    round trip exercises the real formats) in :attr:`files`, keyed by their
    relative path in a trial folder. :meth:`stage_path` and
    :meth:`plot_path` give paths in a private temporary folder for libraries
    that must write to a path; it is removed with the object.
    """

    def __init__(self) -> None:
        self.files: dict[str, bytes] = {}
        self.manifest: dict[str, Any] = {}
        self._scratch: tempfile.TemporaryDirectory | None = None
        self._produced: set[str] | None = None  # the outputs saved by the open run

    def __repr__(self) -> str:
        return f"MemoryTrial({len(self.files)} files)"

    @property
    def path(self) -> Path:
        """The private scratch folder (created on first use)."""
        if self._scratch is None:
            self._scratch = tempfile.TemporaryDirectory(prefix="cine3d-memorytrial-")
            (Path(self._scratch.name) / STAGES_FOLDER).mkdir()
        return Path(self._scratch.name)

    def file_path(self, artefact: str, camera: str | None = None) -> Path:
        return self.path / self._key(artefact, camera)

    def stage_path(self, name: str) -> Path:
        return self.path / STAGES_FOLDER / name

    def plot_path(self, name: str) -> Path:
        return self.path / self._plot_key(name)

    def _save(self, key: str, writer, value) -> None:
        with tempfile.TemporaryDirectory(prefix="cine3d-memorytrial-") as folder:
            path = Path(folder) / Path(key).name
            writer(path, value)
            self.files[key] = path.read_bytes()
        if self._produced is not None:
            self._produced.add(key)

    def _load(self, key: str, reader):
        if key not in self.files:
            raise ConfigError(f"{key} was not saved in this MemoryTrial; run the stage that makes it first")
        with tempfile.TemporaryDirectory(prefix="cine3d-memorytrial-") as folder:
            path = Path(folder) / Path(key).name
            path.write_bytes(self.files[key])
            return reader(path)

    def _exists(self, key: str) -> bool:
        return key in self.files

    def _manifest(self) -> dict[str, Any]:
        return json.loads(json.dumps(self.manifest))

    def _write_manifest(self, manifest: dict[str, Any]) -> None:
        self.manifest = json.loads(json.dumps(manifest))

    @contextlib.contextmanager
    def _staged(self):
        before = dict(self.files)
        self._produced = set()

        def commit(build) -> None:
            produced = {key: self.files[key] for key in sorted(self._produced)}
            manifest = build({key: hashlib.sha256(data).hexdigest() for key, data in produced.items()})
            cache = {key: data for key, data in self.files.items() if key.startswith(STAGES_FOLDER + "/")}
            self.files = {**cache, **produced, RUN_MANIFEST: (json.dumps(manifest, indent=2) + "\n").encode()}

        try:
            yield commit
        except BaseException:
            cache = {key: data for key, data in self.files.items() if key.startswith(STAGES_FOLDER + "/")}
            self.files = {**{k: v for k, v in before.items() if not k.startswith(STAGES_FOLDER + "/")}, **cache}
            raise
        finally:
            self._produced = None
