"""What identifies a run's inputs: fingerprints of files and values, and the cine3d version.

:func:`file_fingerprint` is the one fingerprint of a file in cine3d (the scan
cache's key and the run manifest's record of each video); :func:`fingerprint`
hashes JSON-able values (options, a corrections digest).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import uuid
from datetime import datetime, timezone
from typing import Any

from tracker.errors import ConfigError

__all__ = ["fingerprint", "file_fingerprint", "file_sha256", "cine3d_version", "run_manifest"]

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


def cine3d_version() -> str:
    """The installed cine3d's version ("unknown" when it is not installed)."""
    try:
        return importlib.metadata.version("cine3d")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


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
