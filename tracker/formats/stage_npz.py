"""The caches of the stages after the scan: each camera's tracks, the calibration (``stages/*.npz``).

``<camera>.tracks.npz``: what one camera's 2D part made from its scans
(:class:`CameraTracks`: the calibration frames, the identified control
points — :class:`~tracker.identify.Identification`, its DLT camera and
candidates —, the motion frames, the targets' tracks and the control points
a person placed). ``calibration.npz``: every camera's DLT fit
(:class:`~solver.distortion.LensFit`) and the leave-out validation. A
re-run whose inputs for them did not change loads them instead of making
them again.

Like the scan cache (:mod:`tracker.formats.scan_npz`) a file is addressed
by content: it carries the key it was made for
(:meth:`tracker.trial.TrialFolder.tracks_cache`,
:meth:`~tracker.trial.TrialFolder.calibration_cache`) and its name (the
camera's); anything that does not match or does not read back whole
raises :class:`~tracker.formats.scan_npz.CacheMiss`.
Nothing is unpickled: the values are stored as JSON (numbers in Python's
round-trip repr, numpy scalars and tuples tagged) with their arrays as
``.npz`` members, so that what loads is the value that was saved, bit for
bit, type for type. The lens object a DLT camera carries is not stored: it
is the camera's lens file, given back on loading.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from solver.dlt import DLTCamera
from tracker.artefacts import Tracks2D
from tracker.formats.atomic import atomic_write_bytes
from tracker.formats.scan_npz import CacheMiss, read_cache, read_header

__all__ = ["CameraTracks", "StageCache", "save_stage", "load_stage", "STAGE_FORMAT"]

STAGE_FORMAT = 1


@dataclasses.dataclass(frozen=True)
class CameraTracks:
    """One camera's identification and tracks, as its job made them from its scans.

    Attributes
    ----------
    calibration_frames : ndarray of int
        Frames (of the calibration scan) averaged for the control points.
    identification : Identification
    fixed : dict or None
        Control points a person placed, {name: (u, v)} px.
    motion_frames : ndarray of int
        Frames (of the motion scan) tracked.
    tracks : Tracks2D
    """

    calibration_frames: np.ndarray
    identification: Any
    fixed: dict | None
    motion_frames: np.ndarray
    tracks: Tracks2D


def _classes() -> dict[str, type]:
    """The classes a cache may hold, by name (nothing else is ever built from a file)."""
    from solver.distortion import LensFit
    from solver.lens import LensDistortion
    from tracker.identify.results import Candidate, Identification

    return {cls.__qualname__: cls
            for cls in (CameraTracks, Identification, Candidate, DLTCamera, LensFit, LensDistortion, Tracks2D)}


class _Encoder:
    """A value as a JSON tree plus its arrays (``a0``, ``a1``…); ``externals`` by identity, not stored."""

    def __init__(self, externals: dict[str, object]) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self.externals = externals
        self.classes = set(_classes())

    def encode(self, value):
        for name, external in self.externals.items():
            if external is not None and value is external:
                return {"$external": name}
        if isinstance(value, np.ndarray):
            key = f"a{len(self.arrays)}"
            as_object = value.dtype == object
            self.arrays[key] = value.astype(str) if as_object else value
            return {"$array": key, "object": as_object, "writeable": bool(value.flags.writeable)}
        if isinstance(value, np.generic):
            return {"$scalar": value.dtype.str, "value": value.item()}
        if isinstance(value, (bool, int, float, str)) or value is None:
            return value
        if isinstance(value, tuple):
            return {"$tuple": [self.encode(v) for v in value]}
        if isinstance(value, list):
            return [self.encode(v) for v in value]
        if isinstance(value, dict):
            return {"$dict": [[self.encode(k), self.encode(v)] for k, v in value.items()]}
        name = type(value).__qualname__
        if dataclasses.is_dataclass(value) and name in self.classes:
            return {"$class": name, "state": {k: self.encode(v) for k, v in vars(value).items()}}
        raise TypeError(f"a stage cache cannot hold a {name}")


class _Decoder:
    """The inverse of :class:`_Encoder`."""

    def __init__(self, arrays: dict[str, np.ndarray], externals: dict[str, object]) -> None:
        self.arrays = arrays
        self.externals = externals
        self.classes = _classes()

    def decode(self, node):
        if isinstance(node, list):
            return [self.decode(v) for v in node]
        if not isinstance(node, dict):
            return node
        if "$array" in node:
            array = self.arrays[node["$array"]]
            array = array.astype(object) if node["object"] else array
            array.flags.writeable = node["writeable"]
            return array
        if "$scalar" in node:
            return np.dtype(node["$scalar"]).type(node["value"])
        if "$tuple" in node:
            return tuple(self.decode(v) for v in node["$tuple"])
        if "$dict" in node:
            return {self.decode(k): self.decode(v) for k, v in node["$dict"]}
        if "$external" in node:
            value = self.externals.get(node["$external"])
            if value is None:
                raise CacheMiss(f"the cached value needs the camera's {node['$external']}, not given")
            return value
        cls = self.classes[node["$class"]]
        value = cls.__new__(cls)  # the state as saved: no __post_init__ to run again
        for key, item in node["state"].items():
            object.__setattr__(value, key, self.decode(item))
        return value


def save_stage(path: str | Path, value, *, name: str, key: str, lens=None) -> None:
    """Write ``value`` (of ``name``, e.g. the camera), made for cache key ``key``, to ``path`` whole or not at all.

    ``lens`` is the camera's lens (its lens file), which a DLT camera in
    ``value`` may carry: it is noted, not stored.
    """
    encoder = _Encoder({"lens": lens})
    header = {"format": STAGE_FORMAT, "key": key, "name": name, "value": encoder.encode(value)}
    buffer = io.BytesIO()
    np.savez(buffer, header=np.array(json.dumps(header)), **encoder.arrays)
    atomic_write_bytes(path, buffer.getvalue())


def _check(header: dict, name: str, key: str) -> None:
    if header.get("format") != STAGE_FORMAT:
        raise CacheMiss(f"the cache is in format {header.get('format')}")
    if header.get("name") != name:
        raise CacheMiss(f"the cache is made for {header.get('name')!r}")
    if header.get("key") != key:
        raise CacheMiss("what it was made from changed (scans, corrections, structure, lens, options or code)")


def load_stage(path: str | Path, *, name: str, key: str, lens=None):
    """The value cached at ``path``, if it was made for ``name`` with cache key ``key``.

    Raises
    ------
    CacheMiss
        The file is missing, unreadable or damaged, or was made for another
        name or other inputs.
    """
    header, arrays = read_cache(Path(path), f"{name} value")
    _check(header, name, key)
    try:
        return _Decoder(arrays, {"lens": lens}).decode(header["value"])
    except CacheMiss:
        raise
    except Exception as error:
        raise CacheMiss(f"the cache is incomplete ({type(error).__name__})") from None


def _matches(path: Path, name: str, key: str) -> bool:
    try:
        _check(read_header(path), name, key)
    except Exception:  # missing, unreadable or another's: not a match
        return False
    return True


@dataclasses.dataclass(frozen=True)
class StageCache:
    """One stage cache file and the key a value in it must carry (picklable: a worker uses it).

    Made by :meth:`tracker.trial.TrialFolder.tracks_cache` and
    :meth:`~tracker.trial.TrialFolder.calibration_cache`.

    Attributes
    ----------
    path : Path
        The ``.npz`` file.
    name : str
        Whose value it is (the camera's name, or ``"calibration"``).
    key : str
    """

    path: Path
    name: str
    key: str

    def matches(self) -> bool:
        """Whether the file says it is this name's value for this key (reads only its header)."""
        return _matches(self.path, self.name, self.key)

    def load(self, lens=None):
        """The cached value; :class:`CacheMiss` (saying why) when it cannot be used."""
        return load_stage(self.path, name=self.name, key=self.key, lens=lens)

    def save(self, value, lens=None) -> None:
        """Cache ``value`` under this key, whole or not at all."""
        save_stage(self.path, value, name=self.name, key=self.key, lens=lens)
