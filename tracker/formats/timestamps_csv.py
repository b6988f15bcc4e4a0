"""``timestamps.csv``: every camera's frame times (SPEC §5), as :class:`~tracker.artefacts.Timeline` values.

Columns ``camera,frame,time,confidence,segment,flag`` (the SPEC's
``camera,frame,time`` first), one row per frame of every camera, each
camera's frames ``0, 1, 2, …`` in order. The file holds four of a
timeline's fields; the others come back None (see :func:`read_timestamps_csv`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from tracker.artefacts import Timeline
from tracker.errors import ConfigError
from tracker.formats.csv_rows import (
    DECIMALS,
    TIME_DECIMALS,
    check_length,
    format_floats,
    format_ints,
    parse_floats,
    parse_ints,
    read_rows,
    rows_by,
    write_rows,
)

__all__ = ["TIMESTAMPS_COLUMNS", "write_timestamps_csv", "read_timestamps_csv"]

TIMESTAMPS_COLUMNS = ("camera", "frame", "time", "confidence", "segment", "flag")


def write_timestamps_csv(path: str | os.PathLike[str], timelines: Mapping[str, Timeline]) -> None:
    """Write ``timestamps.csv``: every frame of every camera, cameras in mapping order.

    Parameters
    ----------
    path : path-like
    timelines : mapping of str to Timeline
        Camera name -> its timeline; ``time``, ``confidence``, ``segment``
        and ``flag`` are written, one row per frame (a camera without
        frames leaves no row, so it is not read back).

    Raises
    ------
    InputError
        A timeline whose columns differ in length (or lack ``segment`` or ``flag``).
    """
    parts = []
    for camera, timeline in timelines.items():
        n = np.shape(timeline.time)[0]
        what = f"timeline of camera {camera}"
        parts.append((
            np.full(n, camera, dtype=object), np.arange(n),
            check_length(what, "time", timeline.time, n), check_length(what, "confidence", timeline.confidence, n),
            check_length(what, "segment", timeline.segment, n), check_length(what, "flag", timeline.flag, n),
        ))
    camera, frame, time, confidence, segment, flag = (
        [np.concatenate(column) for column in zip(*parts)] if parts else [np.empty(0)] * 6
    )
    write_rows(path, TIMESTAMPS_COLUMNS, [
        camera.astype(object),
        format_ints(frame),
        format_floats(time, TIME_DECIMALS),
        format_floats(confidence, DECIMALS),
        format_ints(segment),
        flag.astype(object),
    ])


def read_timestamps_csv(path: str | os.PathLike[str]) -> dict[str, Timeline]:
    """Read ``timestamps.csv`` into one :class:`Timeline` per camera.

    Only ``camera,frame,time`` are required. What the file does not hold is
    not made up: ``slot``, ``reading``, ``residual_ms`` and ``segments`` are
    None, ``exposure_s`` NaN; a missing ``confidence`` column gives NaN, a
    missing ``segment`` or ``flag`` column None.

    Returns
    -------
    dict of str to Timeline
        Cameras in order of first appearance.

    Raises
    ------
    ConfigError
        Naming the file and line of the first malformed cell, or of a frame
        out of the order ``0, 1, 2, …`` of its camera.
    """
    path = Path(path)
    cols, lines = read_rows(path, TIMESTAMPS_COLUMNS[:3])
    n = len(lines)
    frame = parse_ints(path, "frame", cols["frame"], lines)
    time = parse_floats(path, "time", cols["time"], lines)
    confidence = (parse_floats(path, "confidence", cols["confidence"], lines)
                  if "confidence" in cols else np.full(n, np.nan))
    segment = parse_ints(path, "segment", cols["segment"], lines) if "segment" in cols else None
    flag = np.array(cols["flag"], dtype=object) if "flag" in cols else None
    timelines = {}
    for camera, rows in rows_by(cols["camera"]).items():
        expected = np.arange(rows.shape[0])
        wrong = np.flatnonzero(frame[rows] != expected)
        if wrong.size:
            row = rows[wrong[0]]
            raise ConfigError(
                f"{path}:{lines[row]}: camera {camera} frame {frame[row]} where {expected[wrong[0]]} "
                "was expected; list each camera's frames 0, 1, 2, … once each, in order"
            )
        timelines[camera] = Timeline(
            time=time[rows], confidence=confidence[rows],
            segment=None if segment is None else segment[rows], flag=None if flag is None else flag[rows],
            slot=None, reading=None, residual_ms=None, segments=None, exposure_s=float("nan"),
        )
    return timelines
