"""What identifies a run's inputs: fingerprints of files and values, and the cine3d version.

:func:`file_fingerprint` is the one fingerprint of a file in cine3d (the scan
cache's key and the run manifest's record of each video); :func:`fingerprint`
hashes JSON-able values (options, a corrections digest), :func:`canonical`
makes any option, structure or correction JSON-able without losing a bit,
and :func:`code_version` names the code that made a cached result.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import os
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from tracker.errors import ConfigError

__all__ = ["fingerprint", "canonical", "file_fingerprint", "FileFingerprints", "file_sha256", "cine3d_version", "code_version",
           "run_manifest"]

_CHUNK = 4 << 20  # bytes per read


def fingerprint(*parts: Any) -> str:
    """SHA-256 hex digest of JSON-able ``parts`` (canonical: sorted keys).

    Parameters
    ----------
    *parts
        Strings, numbers, lists, dicts (e.g. :func:`file_fingerprint`
        results, option dataclasses turned into dicts, a corrections digest).
        Anything else is hashed through its ``repr``.
    """
    text = json.dumps(parts, sort_keys=True, default=repr, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def canonical(value: Any) -> Any:
    """``value`` as JSON-able data that keeps every bit of it, for :func:`fingerprint`.

    ``repr`` is not enough for a cache key: numpy prints arrays to 8 digits
    and elides long ones. Dataclasses become their class name and fields,
    arrays their dtype, shape and bytes (hex), numpy scalars Python's,
    tuples and lists lists, mappings lists of pairs (in their order);
    strings, numbers, booleans and None stay.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"class": type(value).__qualname__,
                "fields": {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    if isinstance(value, np.ndarray):
        return {"dtype": value.dtype.str, "shape": list(value.shape),
                "data": np.ascontiguousarray(value).tobytes().hex() if value.dtype != object
                else canonical(value.tolist())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, dict):
        return [[canonical(k), canonical(v)] for k, v in value.items()]
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return repr(value)


def file_fingerprint(path: str | os.PathLike[str]) -> str:
    """The identity of a (video) file by its content: a BLAKE2b hash of every byte.

    The one fingerprint of a file in cine3d: the scan cache's key and the run
    manifest's record of each input. Size, name and modification time play
    no part, so a video replaced by another of the same size with its time
    stamp restored is seen as new, and a copied or renamed one as the same.
    Reading the file costs a small fraction of decoding it (docs/decisions.md).

    Returns
    -------
    str
        ``"blake2b:<64 hex digits>"``.

    Raises
    ------
    ConfigError
        If the file cannot be read.
    """
    digest = hashlib.blake2b(digest_size=32)
    try:
        with open(path, "rb", buffering=0) as handle:
            buffer = bytearray(_CHUNK)
            view = memoryview(buffer)
            while n := handle.readinto(buffer):
                digest.update(view[:n])
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}; check the path") from err
    return f"blake2b:{digest.hexdigest()}"


class FileFingerprints:
    """:func:`file_fingerprint` of files, each read once while it stays untouched.

    A file whose status (inode, size, modification and status-change times)
    is what it was when it was read is not read again: any write changes
    its status-change time, which no one sets back (unlike the modification
    time), so a video swapped with its time stamp restored is read anew.
    """

    def __init__(self) -> None:
        self._seen: dict[str, tuple[tuple, str]] = {}

    def of(self, path: str | os.PathLike[str]) -> str:
        """The file's fingerprint (:class:`ConfigError` if it cannot be read)."""
        where = str(path)
        try:
            status = os.stat(where)
        except OSError:
            return file_fingerprint(where)  # raises, naming the file
        now = (status.st_ino, status.st_size, status.st_mtime_ns, status.st_ctime_ns)
        if where in self._seen and self._seen[where][0] == now:
            return self._seen[where][1]
        content = file_fingerprint(where)
        self._seen[where] = (now, content)
        return content


def cine3d_version() -> str:
    """The installed cine3d's version ("unknown" when it is not installed)."""
    try:
        return importlib.metadata.version("cine3d")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def code_version() -> str:
    """The code a cached result was made by: the installed version and a digest of ``tracker/`` and ``solver/``.

    The version alone does not change while the code is worked on (an
    editable install); the digest of every ``.py`` file does. Reading them
    costs about 10 ms, once per process.
    """
    digest = hashlib.blake2b(digest_size=16)
    root = Path(__file__).resolve().parents[1]
    for package in ("tracker", "solver"):
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    return f"{cine3d_version()}+{digest.hexdigest()}"


def file_sha256(path: str | os.PathLike[str]) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(_CHUNK):
            digest.update(block)
    return digest.hexdigest()


def run_manifest(run: dict, files: dict[str, str], noted: dict[str, str], format_: int) -> dict[str, Any]:
    """A run manifest (docs/files.md, ``manifest.json``).

    Parameters
    ----------
    run : dict
        ``command``, ``videos``, ``calibration_videos`` (absolute paths or
        None), ``cameras``, ``corrections``, ``structure``, ``jca``,
        ``options``, as :meth:`tracker.trial.TrialFolder.open_run` gathers them.
    files : dict
        Relative name -> SHA-256 of every file of the set.
    noted : dict
        Absolute video path -> :func:`file_fingerprint` already computed
        this run; the others are computed here.
    format_ : int
    """
    def fingerprint_of(path: str | None) -> str | None:
        return None if path is None else noted.get(path) or file_fingerprint(path)

    calibration = run["calibration_videos"] or [None] * len(run["videos"])
    cameras = [
        {"name": name, "video": video, "fingerprint": fingerprint_of(video),
         "calibration_video": cal, "calibration_fingerprint": fingerprint_of(cal)}
        for name, video, cal in zip(run["cameras"], run["videos"], calibration)
    ]
    return {
        "format": format_,
        "cine3d_version": cine3d_version(),
        "run_id": uuid.uuid4().hex,
        "command": run["command"],
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cameras": cameras,
        "corrections": run["corrections"],
        "structure": run["structure"],
        "jca": run["jca"],
        "options": run["options"],
        "files": dict(sorted(files.items())),
    }
