"""``tracks2d.csv``: every camera's 2D rows (SPEC §5), as :class:`~tracker.artefacts.Tracks2D` values.

Columns ``camera,frame,time,target,u,v,source``: every target's (and, in
calibration frames, every control point's) image position per camera and
frame, with where it came from (:data:`~tracker.artefacts.SOURCES`). The
file holds a camera's rows only: tracks read back are
:meth:`Tracks2D.from_rows <tracker.artefacts.Tracks2D.from_rows>`, their
static spots, merged flags and dropped counts None.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from tracker.artefacts import SOURCES, Tracks2D
from tracker.errors import ConfigError, InputError
from tracker.formats.csv_rows import (
    DECIMALS,
    TIME_DECIMALS,
    format_floats,
    format_ints,
    parse_floats,
    parse_ints,
    read_rows,
    rows_by,
    write_rows,
)

__all__ = ["TRACKS2D_COLUMNS", "write_tracks2d_csv", "read_tracks2d_csv"]

TRACKS2D_COLUMNS = ("camera", "frame", "time", "target", "u", "v", "source")


def write_tracks2d_csv(path: str | os.PathLike[str], tracks: Mapping[str, Tracks2D]) -> None:
    """Write ``tracks2d.csv``: each camera's rows in their order, cameras in mapping order.

    Parameters
    ----------
    path : path-like
    tracks : mapping of str to Tracks2D
        Camera name -> its rows (the ``camera`` column); a camera without
        rows leaves none, so it is not read back.

    Raises
    ------
    InputError
        Columns of different lengths, or a ``source`` that is not one of
        :data:`SOURCES`.
    """
    parts = []
    for camera, t in tracks.items():
        columns = [np.asarray(c).reshape(-1) for c in (t.frame, t.time, t.target, t.u, t.v, t.source)]
        if any(c.shape[0] != len(t) for c in columns):
            raise InputError(f"tracks of camera {camera}: columns of different lengths; pass one value per row")
        parts.append((np.full(len(t), camera, dtype=object), *columns))
    camera, frame, time, target, u, v, source = (
        [np.concatenate(column) for column in zip(*parts)] if parts else [np.empty(0)] * 7
    )
    bad = sorted(set(source.tolist()) - set(SOURCES))
    if bad:
        raise InputError(f"tracks2d source {bad[0]!r} is not one of {', '.join(SOURCES)}")
    write_rows(path, TRACKS2D_COLUMNS, [
        camera.astype(object),
        format_ints(frame),
        format_floats(time, TIME_DECIMALS),
        target.astype(object),
        format_floats(u, DECIMALS),
        format_floats(v, DECIMALS),
        source.astype(object),
    ])


def read_tracks2d_csv(path: str | os.PathLike[str]) -> dict[str, Tracks2D]:
    """Read ``tracks2d.csv`` into one :class:`Tracks2D` per camera, rows in file order.

    Returns
    -------
    dict of str to Tracks2D
        Cameras in order of first appearance; each camera's tracks are
        :meth:`Tracks2D.from_rows` (``static_spots``, ``merged``,
        ``dropped`` None: the file does not hold them).

    Raises
    ------
    ConfigError
        Naming the file and line of the first malformed cell.
    """
    path = Path(path)
    cols, lines = read_rows(path, TRACKS2D_COLUMNS)
    bad = [i for i, s in enumerate(cols["source"]) if s not in SOURCES]
    if bad:
        raise ConfigError(
            f"{path}:{lines[bad[0]]}: source {cols['source'][bad[0]]!r} is not one of "
            f"{', '.join(SOURCES)}; fix the row"
        )
    frame = parse_ints(path, "frame", cols["frame"], lines)
    time = parse_floats(path, "time", cols["time"], lines)
    target = np.array(cols["target"], dtype=object)
    u = parse_floats(path, "u", cols["u"], lines)
    v = parse_floats(path, "v", cols["v"], lines)
    source = np.array(cols["source"], dtype=object)
    return {camera: Tracks2D.from_rows(frame[rows], time[rows], target[rows], u[rows], v[rows], source[rows])
            for camera, rows in rows_by(cols["camera"]).items()}
