"""The per-camera scan cache (``stages/<camera>.scan.npz``).

A scan is what one decoding pass found: every frame's time and every blob.
Saving it lets a re-run (new corrections, other filter options) skip decoding.

The cache is addressed by content: each file carries the key it was made
for (the video's content fingerprint and the scan options, made by
:meth:`tracker.trial.TrialFolder.scan_cache`), its camera and the cine3d
version that wrote it. :func:`load_scan` accepts it only when all three
match and every array reads back whole (the zip members' CRC-32 is
checked); anything else — a truncated, garbage or bit-flipped file, another
camera's scan, another version's — raises :class:`CacheMiss`, and the
video is scanned again. Nothing is unpickled (``allow_pickle=False``): the
timeline's non-array fields are stored as JSON text.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np

from tracker.artefacts import Scan, SegmentFit, Timeline
from tracker.formats.atomic import atomic_write_bytes
from tracker.provenance import cine3d_version

__all__ = ["CacheMiss", "ScanCache", "save_scan", "load_scan", "cache_matches", "read_cache", "read_header",
           "SCAN_FORMAT"]

SCAN_FORMAT = 2
_SCAN_ARRAYS = ("panel_corners", "offsets", "uv", "diameter", "peak")


class CacheMiss(Exception):
    """A cached scan that cannot be used; the message says why (for one INFO line)."""


def _version() -> str:
    return cine3d_version()


def save_scan(path: str | Path, scan: Scan, key: str) -> None:
    """Write ``scan``, made for cache key ``key``, to ``path`` whole or not at all."""
    arrays = {name: np.asarray(getattr(scan, name)) for name in _SCAN_ARRAYS}
    header = {"format": SCAN_FORMAT, "version": _version(), "key": key, "camera": scan.camera,
              "path": scan.path, "shape": [int(x) for x in scan.shape], "as_object": []}
    for f in dataclasses.fields(scan.timeline):
        value = getattr(scan.timeline, f.name)
        if isinstance(value, np.ndarray):
            if value.dtype == object:  # strings (the flags): stored as text, given back as objects
                header["as_object"].append(f.name)
                value = value.astype(str)
            arrays[f"timeline.{f.name}"] = value
        elif f.name == "segments":
            header["segments"] = [dataclasses.asdict(s) for s in value]
        else:
            header[f.name] = value.item() if isinstance(value, np.generic) else value
    arrays["header"] = np.array(json.dumps(header))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def read_cache(path: Path, what: str) -> tuple[dict, dict[str, np.ndarray]]:
    """A cache file's JSON ``header`` and its other members, every member read (so CRC-checked).

    Raises
    ------
    CacheMiss
        No such file (``"no cached <what>"``), or it does not read.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        return json.loads(str(arrays.pop("header"))), arrays
    except FileNotFoundError:
        raise CacheMiss(f"no cached {what}") from None
    except Exception as error:  # a cache is never trusted: anything unreadable is a miss
        raise CacheMiss(f"the cached {what} is unreadable ({type(error).__name__})") from None


def _check(header: dict, camera: str, key: str) -> None:
    if header.get("format") != SCAN_FORMAT or header.get("version") != _version():
        raise CacheMiss(f"the cached scan was made by cine3d {header.get('version')}")
    if header.get("camera") != camera:
        raise CacheMiss(f"the cached scan is camera {header.get('camera')!r}'s")
    if header.get("key") != key:
        raise CacheMiss("the video or the scan options changed")


def cache_matches(path: str | Path, *, camera: str, key: str) -> bool:
    """Whether ``path`` says it is ``camera``'s scan for ``key`` (reads only its header)."""
    try:
        _check(read_header(path), camera, key)
    except Exception:  # missing, unreadable or another's: not a match
        return False
    return True


def read_header(path: str | Path) -> dict:
    """A cache file's JSON ``header`` alone (the other members are not read)."""
    with np.load(path, allow_pickle=False) as data:
        return json.loads(str(data["header"]))


def load_scan(path: str | Path, *, camera: str, key: str) -> Scan:
    """The scan cached at ``path``, if it was made for ``camera`` with cache key ``key``.

    Raises
    ------
    CacheMiss
        The file is missing, unreadable or damaged, or was made for another
        camera, another cine3d version or other inputs.
    """
    header, arrays = read_cache(Path(path), "scan")
    _check(header, camera, key)
    try:
        return _scan(header, arrays)
    except Exception as error:
        raise CacheMiss(f"the cached scan is incomplete ({type(error).__name__})") from None


def _scan(header: dict, arrays: dict[str, np.ndarray]) -> Scan:
    fields = {}
    for f in dataclasses.fields(Timeline):
        if f.name == "segments":
            fields[f.name] = tuple(SegmentFit(**s) for s in header["segments"])
        elif f"timeline.{f.name}" in arrays:
            value = arrays[f"timeline.{f.name}"]
            fields[f.name] = value.astype(object) if f.name in header["as_object"] else value
        else:
            fields[f.name] = header[f.name]
    return Scan(
        camera=header["camera"],
        path=header["path"],
        shape=tuple(header["shape"]),
        timeline=Timeline(**fields),
        **{name: arrays[name] for name in _SCAN_ARRAYS},
    )


@dataclasses.dataclass(frozen=True)
class ScanCache:
    """One camera's scan cache file and the key a scan in it must carry (picklable: a worker uses it).

    Made by :meth:`tracker.trial.TrialFolder.scan_cache`.

    Attributes
    ----------
    path : Path
        The ``.npz`` file.
    camera : str
    key : str
        The fingerprint of the video's content and the scan options.
    """

    path: Path
    camera: str
    key: str

    def matches(self) -> bool:
        """Whether the file says it is this camera's scan for this key (reads only its header)."""
        return cache_matches(self.path, camera=self.camera, key=self.key)

    def load(self) -> Scan:
        """The cached scan; :class:`CacheMiss` (saying why) when it cannot be used."""
        return load_scan(self.path, camera=self.camera, key=self.key)

    def save(self, scan: Scan) -> None:
        """Cache ``scan`` under this key, whole or not at all."""
        save_scan(self.path, scan, self.key)
