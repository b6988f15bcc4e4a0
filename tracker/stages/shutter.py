"""Each camera's shutter as the run models it, and its detections timed by their image rows.

A rolling-shutter camera exposes its image rows one after another: row ``v``
of frame ``i`` is at ``time[i] + (v - (H - 1) / 2) * readout_s / H``
(:func:`solver.rolling_shutter.row_time_offset_s`), the frame's time being
its reference (middle) row's. ``process --rolling-shutter CAMERA=auto|SECONDS``
asks the camera's scan to estimate the readout from the timing panel or to
decode the lamps with the readout given (:func:`scan_readouts`, the scan's
``readout_s``); :func:`resolve_shutters` then takes each camera's model from
its option and its scanned timeline, and :func:`row_timed` gives a camera's
tracks with every observation at its own row's time, which naming and time
matching use. A global-shutter camera's tracks are returned unchanged, so
its model is exactly the frame-time one.

Decisions (``docs/decisions.md``): without the option a camera has a global
shutter (nothing is looked for, so its outputs are those of a global-shutter
run exactly); ``auto`` takes the panel's estimate (0 when the panel shows no
rolling shutter); a number of seconds is the readout, 0 a global shutter.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from solver.rolling_shutter import row_time_offset_s
from tracker.artefacts import Timeline, Tracks2D
from tracker.errors import ConfigError

__all__ = ["SHUTTER_SOURCES", "ROLLING_HINT_FRACTION", "Shutter", "scan_readouts", "resolve_shutters", "row_timed",
           "shutter_record", "rolling_hint"]

SHUTTER_SOURCES = ("default", "estimated", "given")
"""Where a camera's readout came from: ``default`` (no option: a global
shutter), ``estimated`` (``auto``: the timing panel's estimate), ``given``
(``SECONDS``)."""

ROLLING_HINT_FRACTION = 0.05
"""Fraction of a global camera's frames whose lights read doubtfully above
which the run suggests ``--rolling-shutter`` (:func:`rolling_hint`): a
rolling shutter's panel read as a global one's reads so, a global shutter's
reads cleanly (no such frame in the demos)."""


@dataclass(frozen=True)
class Shutter:
    """One camera's shutter model.

    Attributes
    ----------
    readout_s : float
        Start of image row 0's exposure to start of row ``H``'s, s; 0 for a
        global shutter.
    image_height : int or None
        ``H``, px (None only for a global shutter).
    source : str
        One of :data:`SHUTTER_SOURCES`.
    estimated_s : float
        The readout the timing panel's reader estimated, s (NaN when it was
        not asked to).
    """

    readout_s: float = 0.0
    image_height: int | None = None
    source: str = "default"
    estimated_s: float = math.nan

    def __post_init__(self):
        if not (math.isfinite(self.readout_s) and self.readout_s >= 0):
            raise ValueError(f"a readout must be a finite number of seconds ≥ 0, got {self.readout_s!r}")
        if self.readout_s > 0 and not (self.image_height and self.image_height > 0):
            raise ValueError("a rolling shutter needs the image height")
        if self.source not in SHUTTER_SOURCES:
            raise ValueError(f"shutter source must be one of {', '.join(SHUTTER_SOURCES)}, got {self.source!r}")

    @property
    def rolling(self) -> bool:
        """True when rows are exposed at different times (``readout_s`` > 0)."""
        return self.readout_s > 0


GLOBAL = Shutter()


def scan_readouts(requested: Sequence, n_cameras: int) -> tuple[float | None, ...]:
    """What each camera's lights are read with (:func:`tracker.scan.scan_video`'s ``readout_s``).

    Parameters
    ----------
    requested : sequence
        Per camera, None (no ``--rolling-shutter``), ``"auto"`` or seconds;
        empty: the option was not given.
    n_cameras : int

    Returns
    -------
    tuple of float or None
        Per camera: 0.0 a global shutter, None the readout estimated from the
        panel, else the readout given, s.
    """
    requested = list(requested) if requested else [None] * n_cameras
    return tuple(0.0 if r is None else None if r == "auto" else float(r) for r in requested)


def _frame_interval(timeline: Timeline) -> float:
    """The camera's median frame interval, s, from its timed frames (NaN with fewer than two)."""
    time = np.asarray(timeline.time, dtype=float)
    frames = np.flatnonzero(np.isfinite(time))
    if len(frames) < 2:
        return math.nan
    return float(np.median(np.diff(time[frames]) / np.diff(frames)))


def _one_shutter(requested, timeline: Timeline, height: int, name: str) -> Shutter:
    """One camera's shutter from its option (None, ``"auto"`` or seconds) and its scanned timeline."""
    if requested is None:
        return GLOBAL
    readout = float(timeline.readout_s) if requested == "auto" else float(requested)
    interval = _frame_interval(timeline)
    if math.isfinite(interval) and readout >= interval:
        what = "the panel's estimate" if requested == "auto" else "the readout given"
        raise ConfigError(
            f"--rolling-shutter {name}={requested}: {what}, {readout * 1e3:.3g} ms, is not shorter than "
            f"{name}'s frame interval, {interval * 1e3:.3g} ms; give the readout in seconds, below one frame interval")
    if requested == "auto":
        return Shutter(readout, height, "estimated", readout)
    return Shutter(readout, height, "given")


def resolve_shutters(requested: Sequence, timelines: Sequence[Timeline], heights: Sequence[int],
                     names: Sequence[str]) -> tuple[Shutter, ...]:
    """Every camera's shutter model (module notes).

    Parameters
    ----------
    requested : sequence
        Per camera, ``None`` (no ``--rolling-shutter``), ``"auto"`` or the
        readout in seconds; empty: none given for any camera.
    timelines : sequence of Timeline
        Each camera's motion timeline, its lights read as
        :func:`scan_readouts` asks (its ``readout_s`` the panel's estimate
        for ``auto``).
    heights : sequence of int
        Each camera's image height, px.
    names : sequence of str
        The cameras' names, for messages.

    Returns
    -------
    tuple of Shutter
        Per camera, in ``names`` order.

    Raises
    ------
    ConfigError
        A readout (given, or estimated for ``auto``) not shorter than the
        camera's frame interval on its lights.
    """
    requested = list(requested) if requested else [None] * len(names)
    return tuple(_one_shutter(r, t, int(h), n) for r, t, h, n in zip(requested, timelines, heights, names))


def row_timed(tracks: Tracks2D, shutter: Shutter) -> Tracks2D:
    """``tracks`` with each observation's time at its own image row.

    Parameters
    ----------
    tracks : Tracks2D
        One camera's tracks, ``time`` the frames' (reference row) times, s.
    shutter : Shutter

    Returns
    -------
    Tracks2D
        ``tracks`` itself for a global shutter; else a copy whose ``time``
        is ``time + (v - (H - 1) / 2) * readout_s / H`` where ``v`` is
        known (rows without a position keep the frame's time).
    """
    if not shutter.rolling:
        return tracks
    offset = row_time_offset_s(tracks.v, shutter.readout_s, shutter.image_height)
    time = np.where(np.isfinite(tracks.v), tracks.time + offset, tracks.time)
    return dataclasses.replace(tracks, time=time)


def shutter_record(shutter: Shutter) -> dict:
    """A camera's shutter for the report and ``calibration.json``.

    ``model`` ``"rolling"`` or ``"global"``; ``readout_ms`` the readout used,
    ms; ``source`` (:data:`SHUTTER_SOURCES`); ``estimated_ms`` the panel's
    estimate, ms (only when it was asked for).
    """
    record = {"model": "rolling" if shutter.rolling else "global",
              "readout_ms": round(shutter.readout_s * 1e3, 4), "source": shutter.source}
    if math.isfinite(shutter.estimated_s):
        record["estimated_ms"] = round(shutter.estimated_s * 1e3, 4)
    return record


def rolling_hint(camera: str, timeline: Timeline) -> str:
    """A sentence suggesting ``--rolling-shutter`` for a camera read as global whose lights read doubtfully; else ''.

    Parameters
    ----------
    camera : str
        The camera's name.
    timeline : Timeline
        Its motion timeline, read as a global shutter's.
    """
    flag = np.asarray(timeline.flag)
    doubtful = int(np.isin(flag, ("low-confidence", "misread", "unreadable")).sum())
    if timeline.readout_source or doubtful <= ROLLING_HINT_FRACTION * len(flag):
        return ""
    return (f"{camera}'s timing lights read doubtfully in {doubtful} of {len(flag)} frames as a global shutter's: "
            f"if {camera} has a rolling shutter (a phone, an action camera), give --rolling-shutter {camera}=auto "
            "or its readout in seconds")
