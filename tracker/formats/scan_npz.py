"""The per-camera scan cache (``stages/<camera>.scan.npz``).

A scan is what one decoding pass found: every frame's time and every blob.
Saving it lets a re-run (new corrections, other filter options) skip decoding.
The timeline is stored field by field, so any field its dataclass gains is
kept without changing this module.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np

from tracker.formats.atomic import atomic_write_bytes
from tracker.stages.track import Scan
from tracker.timeline import Timeline

__all__ = ["save_scan", "load_scan"]

_SCAN_ARRAYS = ("panel_corners", "offsets", "uv", "diameter", "peak")


def save_scan(path: str | Path, scan: Scan) -> None:
    """Write ``scan`` to ``path`` whole or not at all."""
    arrays = {name: getattr(scan, name) for name in _SCAN_ARRAYS}
    arrays["meta"] = np.array([scan.camera, scan.path], dtype=object)
    arrays["shape"] = np.asarray(scan.shape)
    for f in dataclasses.fields(scan.timeline):
        value = getattr(scan.timeline, f.name)
        arrays[f"timeline.{f.name}"] = np.asarray(value, dtype=object if isinstance(value, (list, tuple, dict)) else None)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def load_scan(path: str | Path) -> Scan:
    """Read a scan written by :func:`save_scan`."""
    with np.load(path, allow_pickle=True) as data:
        timeline_kwargs = {}
        for f in dataclasses.fields(Timeline):
            value = data[f"timeline.{f.name}"]
            timeline_kwargs[f.name] = value.item() if value.ndim == 0 else value
        camera, video = (str(x) for x in data["meta"])
        return Scan(
            camera=camera,
            path=video,
            shape=tuple(int(x) for x in data["shape"]),
            timeline=Timeline(**timeline_kwargs),
            **{name: data[name] for name in _SCAN_ARRAYS},
        )
