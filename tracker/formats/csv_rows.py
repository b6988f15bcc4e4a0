"""The CSV tables of a trial: ``timestamps.csv``, ``tracks2d.csv``,
``points3d.csv`` and ``angles.csv`` (SPEC §5).

Each table is a small frozen dataclass of numpy columns with a paired
``write_…_csv`` / ``read_…_csv``. The SPEC's columns come first, in the
SPEC's order; cine3d's extra columns follow. Missing values are empty cells
on disk and NaN in memory (never a sentinel number). Floats are written with
a fixed number of decimals so that files diff cleanly between runs:

============================  ==========  ===============================
column                        decimals    resolution
============================  ==========  ===============================
``time``                      6           1 µs
``u``, ``v``, ``residual``    4           0.1 milli-pixel
``x``, ``y``, ``z`` (+ filt.) 4           1 µm when the unit is cm
angles                        4           0.0001 degree
``confidence``                4
============================  ==========  ===============================

``points3d.csv`` and ``angles.csv`` are stored *long* for points (one row
per time and target) and *wide* for angles (one row per time); in memory
both are arrays on the common time base, ``(T, P, 3)`` and ``(T, 3)``.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.artefacts import SOURCES
from tracker.errors import ConfigError, InputError
from tracker.formats.atomic import atomic_open

__all__ = [
    "ANGLE_NAMES",
    "SOURCES",
    "TimestampsTable",
    "Tracks2DTable",
    "Points3DTable",
    "AnglesTable",
    "write_timestamps_csv",
    "read_timestamps_csv",
    "write_tracks2d_csv",
    "read_tracks2d_csv",
    "write_points3d_csv",
    "read_points3d_csv",
    "write_angles_csv",
    "read_angles_csv",
]

ANGLE_NAMES: tuple[str, str, str] = ("dorsi_plantar", "inversion_eversion", "medial_lateral")
"""The three ankle angles of thesis section V, in ``angles.csv`` column order."""


TIMESTAMPS_COLUMNS = ("camera", "frame", "time", "confidence", "segment", "flag")
TRACKS2D_COLUMNS = ("camera", "frame", "time", "target", "u", "v", "source")
POINTS3D_COLUMNS = (
    "time", "target", "x", "y", "z", "residual", "n_cameras",
    "x_filtered", "y_filtered", "z_filtered", "sigma_x", "sigma_y", "sigma_z", "dropped",
)
ANGLES_COLUMNS = ANGLE_NAMES + tuple(f"{name}_filtered" for name in ANGLE_NAMES)

_TIME_DECIMALS = 6
_DECIMALS = 4


# ---------------------------------------------------------------- formatting

def _format_floats(values: np.ndarray, decimals: int) -> np.ndarray:
    """Fixed-decimal strings of ``values``, ``''`` where NaN (vectorised)."""
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    rounded = np.where(finite, np.round(values, decimals) + 0.0, 0.0)  # +0.0: no "-0.0000"
    text = np.char.mod(f"%.{decimals}f", rounded)
    return np.where(finite, text, "").astype(object)


def _format_ints(values: np.ndarray) -> np.ndarray:
    return np.char.mod("%d", np.asarray(values, dtype=np.int64)).astype(object)


def _write_rows(path: str | os.PathLike[str], header: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    """Write string columns ``columns`` (each (N,)) under ``header`` atomically."""
    with atomic_open(path, "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(header)
        if len(columns) and len(columns[0]):
            writer.writerows(zip(*columns))


def _read_rows(path: str | os.PathLike[str], required: Sequence[str]) -> tuple[dict[str, list[str]], list[int]]:
    """Read a CSV into string columns, checking the header has ``required``.

    Returns the columns by header name and the file line number of each row.
    """
    path = Path(path)
    try:
        handle = open(path, newline="", encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}; check the path") from err
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise ConfigError(f"{path}: the file is empty; expected a header {','.join(required)}")
        header = [name.strip() for name in header]
        missing = [name for name in required if name not in header]
        if missing:
            raise ConfigError(
                f"{path}:1: header lacks column(s) {', '.join(missing)}; "
                f"the header must contain {','.join(required)}"
            )
        columns: dict[str, list[str]] = {name: [] for name in header}
        lines: list[int] = []
        for row in reader:
            if not any(cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                raise ConfigError(
                    f"{path}:{reader.line_num}: {len(row)} cells where the header has {len(header)}; "
                    "fix the row or delete the file to have it re-made"
                )
            for name, cell in zip(header, row):
                columns[name].append(cell.strip())
            lines.append(reader.line_num)
    return columns, lines


def _parse_floats(path: Path, name: str, cells: list[str], lines: list[int]) -> np.ndarray:
    """Column of floats, NaN for empty cells; ConfigError at the first bad cell."""
    text = np.array(cells, dtype=object)
    text[text == ""] = "nan"
    try:
        return text.astype(float)
    except ValueError:
        for i, cell in enumerate(cells):
            try:
                float(cell or "nan")
            except ValueError:
                raise ConfigError(
                    f"{path}:{lines[i]}: column {name} holds {cell!r}, not a number; "
                    "fix it (empty means missing)"
                ) from None
        raise


def _parse_ints(path: Path, name: str, cells: list[str], lines: list[int]) -> np.ndarray:
    """Column of integers; ConfigError at the first bad cell."""
    try:
        return np.array(cells, dtype=object).astype(np.int64) if cells else np.empty(0, np.int64)
    except (ValueError, TypeError):
        for i, cell in enumerate(cells):
            try:
                int(cell)
            except ValueError:
                raise ConfigError(
                    f"{path}:{lines[i]}: column {name} holds {cell!r}, not an integer; fix it"
                ) from None
        raise


def _as_strings(values: Sequence[str] | np.ndarray, n: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=object).reshape(-1)
    if array.shape != (n,):
        raise InputError(f"column {name} has {array.shape[0]} values, expected {n}; pass one per row")
    return array


def _as_column(values, n: int, name: str, dtype) -> np.ndarray:
    array = np.asarray(values, dtype=dtype).reshape(-1)
    if array.shape != (n,):
        raise InputError(f"column {name} has {array.shape[0]} values, expected {n}; pass one per row")
    return array


# ---------------------------------------------------------------- timestamps

@dataclass(frozen=True)
class TimestampsTable:
    """The time read from the lights for every frame of every camera.

    Attributes
    ----------
    camera : ndarray of str, shape (N,)
        Camera name (the video's file stem).
    frame : ndarray of int, shape (N,)
        Frame index within that camera's file, from 0.
    time : ndarray of float, shape (N,)
        Seconds on the timing-light clock, mid-exposure, unwrapped; NaN
        where the lights could not be read.
    confidence : ndarray of float, shape (N,)
        0..1, the light reader's confidence; NaN when unknown.
    segment : ndarray of int, shape (N,)
        Continuous-recording segment (a restart of the camera starts a new one).
    flag : ndarray of str, shape (N,)
        ``''`` for a good reading, else a short reason (e.g. ``unread``).
    """

    camera: np.ndarray
    frame: np.ndarray
    time: np.ndarray
    confidence: np.ndarray
    segment: np.ndarray
    flag: np.ndarray

    def __post_init__(self) -> None:
        n = np.asarray(self.frame).reshape(-1).shape[0]
        object.__setattr__(self, "camera", _as_strings(self.camera, n, "camera"))
        object.__setattr__(self, "frame", _as_column(self.frame, n, "frame", np.int64))
        object.__setattr__(self, "time", _as_column(self.time, n, "time", float))
        object.__setattr__(self, "confidence", _as_column(self.confidence, n, "confidence", float))
        object.__setattr__(self, "segment", _as_column(self.segment, n, "segment", np.int64))
        object.__setattr__(self, "flag", _as_strings(self.flag, n, "flag"))

    def __len__(self) -> int:
        return self.frame.shape[0]

    @classmethod
    def for_camera(cls, camera: str, time, confidence=None, segment=None, flag=None) -> TimestampsTable:
        """One camera's rows, frames numbered 0..F-1.

        Parameters
        ----------
        camera : str
            Camera name.
        time : array_like of shape (F,)
            Seconds, NaN where unread.
        confidence : array_like of shape (F,), optional
            Defaults to NaN.
        segment : array_like of int, shape (F,), optional
            Defaults to 0.
        flag : sequence of str, shape (F,), optional
            Defaults to ``''``.
        """
        time = np.asarray(time, dtype=float).reshape(-1)
        f = time.shape[0]
        return cls(
            camera=np.full(f, camera, dtype=object),
            frame=np.arange(f),
            time=time,
            confidence=np.full(f, np.nan) if confidence is None else confidence,
            segment=np.zeros(f, dtype=np.int64) if segment is None else segment,
            flag=np.full(f, "", dtype=object) if flag is None else flag,
        )

    @classmethod
    def concatenate(cls, tables: Sequence[TimestampsTable]) -> TimestampsTable:
        """Rows of several tables one after the other (e.g. every camera's)."""
        if not tables:
            return cls.for_camera("", np.empty(0))
        return cls(*(np.concatenate([getattr(t, name) for t in tables]) for name in TIMESTAMPS_COLUMNS))

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in order of first appearance."""
        return tuple(dict.fromkeys(self.camera.tolist()))

    def select(self, camera: str) -> TimestampsTable:
        """The rows of one camera (a new table)."""
        keep = self.camera == camera
        return TimestampsTable(*(getattr(self, name)[keep] for name in TIMESTAMPS_COLUMNS))


def write_timestamps_csv(path: str | os.PathLike[str], table: TimestampsTable) -> None:
    """Write ``timestamps.csv``: ``camera,frame,time,confidence,segment,flag``."""
    _write_rows(path, TIMESTAMPS_COLUMNS, [
        table.camera,
        _format_ints(table.frame),
        _format_floats(table.time, _TIME_DECIMALS),
        _format_floats(table.confidence, _DECIMALS),
        _format_ints(table.segment),
        table.flag,
    ])


def read_timestamps_csv(path: str | os.PathLike[str]) -> TimestampsTable:
    """Read ``timestamps.csv`` (``confidence``, ``segment``, ``flag`` optional).

    Raises
    ------
    ConfigError
        Naming the file and line of the first malformed cell.
    """
    path = Path(path)
    cols, lines = _read_rows(path, TIMESTAMPS_COLUMNS[:3])
    n = len(lines)
    return TimestampsTable(
        camera=np.array(cols["camera"], dtype=object),
        frame=_parse_ints(path, "frame", cols["frame"], lines),
        time=_parse_floats(path, "time", cols["time"], lines),
        confidence=_parse_floats(path, "confidence", cols["confidence"], lines)
        if "confidence" in cols else np.full(n, np.nan),
        segment=_parse_ints(path, "segment", cols["segment"], lines)
        if "segment" in cols else np.zeros(n, dtype=np.int64),
        flag=np.array(cols.get("flag", [""] * n), dtype=object),
    )


# ---------------------------------------------------------------- tracks2d

@dataclass(frozen=True)
class Tracks2DTable:
    """Image positions of targets and control points per camera and frame.

    Attributes
    ----------
    camera : ndarray of str, shape (N,)
    frame : ndarray of int, shape (N,)
    time : ndarray of float, shape (N,)
        Seconds on the lights clock; NaN where unread.
    target : ndarray of str, shape (N,)
        Target name, or the structure point's name (``CP1``…) in
        calibration frames.
    u, v : ndarray of float, shape (N,)
        Pixels (SPEC §2 convention); NaN where not visible.
    source : ndarray of str, shape (N,)
        One of :data:`SOURCES`.
    """

    camera: np.ndarray
    frame: np.ndarray
    time: np.ndarray
    target: np.ndarray
    u: np.ndarray
    v: np.ndarray
    source: np.ndarray

    def __post_init__(self) -> None:
        n = np.asarray(self.frame).reshape(-1).shape[0]
        object.__setattr__(self, "camera", _as_strings(self.camera, n, "camera"))
        object.__setattr__(self, "frame", _as_column(self.frame, n, "frame", np.int64))
        object.__setattr__(self, "time", _as_column(self.time, n, "time", float))
        object.__setattr__(self, "target", _as_strings(self.target, n, "target"))
        object.__setattr__(self, "u", _as_column(self.u, n, "u", float))
        object.__setattr__(self, "v", _as_column(self.v, n, "v", float))
        object.__setattr__(self, "source", _as_strings(self.source, n, "source"))
        bad = sorted(set(self.source.tolist()) - set(SOURCES))
        if bad:
            raise InputError(f"tracks2d source {bad[0]!r} is not one of {', '.join(SOURCES)}")

    def __len__(self) -> int:
        return self.frame.shape[0]

    @classmethod
    def concatenate(cls, tables: Sequence[Tracks2DTable]) -> Tracks2DTable:
        """Rows of several tables one after the other (e.g. every camera's)."""
        if not tables:
            return cls(*([] for _ in TRACKS2D_COLUMNS))
        return cls(*(np.concatenate([getattr(t, name) for t in tables]) for name in TRACKS2D_COLUMNS))

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in order of first appearance."""
        return tuple(dict.fromkeys(self.camera.tolist()))

    @property
    def uv(self) -> np.ndarray:
        """ndarray of shape (N, 2): ``u, v`` in pixels."""
        return np.column_stack([self.u, self.v])

    def select(self, camera: str) -> Tracks2DTable:
        """The rows of one camera (a new table)."""
        keep = self.camera == camera
        return Tracks2DTable(*(getattr(self, name)[keep] for name in TRACKS2D_COLUMNS))


def write_tracks2d_csv(path: str | os.PathLike[str], table: Tracks2DTable) -> None:
    """Write ``tracks2d.csv``: ``camera,frame,time,target,u,v,source``."""
    _write_rows(path, TRACKS2D_COLUMNS, [
        table.camera,
        _format_ints(table.frame),
        _format_floats(table.time, _TIME_DECIMALS),
        table.target,
        _format_floats(table.u, _DECIMALS),
        _format_floats(table.v, _DECIMALS),
        table.source,
    ])


def read_tracks2d_csv(path: str | os.PathLike[str]) -> Tracks2DTable:
    """Read ``tracks2d.csv``.

    Raises
    ------
    ConfigError
        Naming the file and line of the first malformed cell.
    """
    path = Path(path)
    cols, lines = _read_rows(path, TRACKS2D_COLUMNS)
    bad = [i for i, s in enumerate(cols["source"]) if s not in SOURCES]
    if bad:
        raise ConfigError(
            f"{path}:{lines[bad[0]]}: source {cols['source'][bad[0]]!r} is not one of "
            f"{', '.join(SOURCES)}; fix the row"
        )
    return Tracks2DTable(
        camera=np.array(cols["camera"], dtype=object),
        frame=_parse_ints(path, "frame", cols["frame"], lines),
        time=_parse_floats(path, "time", cols["time"], lines),
        target=np.array(cols["target"], dtype=object),
        u=_parse_floats(path, "u", cols["u"], lines),
        v=_parse_floats(path, "v", cols["v"], lines),
        source=np.array(cols["source"], dtype=object),
    )


# ---------------------------------------------------------------- points3d

@dataclass(frozen=True)
class Points3DTable:
    """3D trajectories of every target on the common time base.

    Attributes
    ----------
    time : ndarray of shape (T,)
        Seconds on the lights clock, increasing.
    names : tuple of str, length P
        Target names.
    points : ndarray of shape (T, P, 3)
        Intersected coordinates in the structure's frame and unit; NaN
        where fewer than two cameras saw the target.
    residual : ndarray of shape (T, P)
        RMS reprojection residual of the intersection, pixels; NaN where
        no point.
    n_cameras : ndarray of int, shape (T, P)
        Number of cameras whose rays were intersected (0 where no point).
    filtered : ndarray of shape (T, P, 3)
        Low-pass filtered coordinates, same unit; NaN where not filtered.
    sigma : ndarray of shape (T, P, 3)
        Standard error of ``points`` per axis, same unit; NaN where unknown.
    dropped : ndarray of str, shape (T, P)
        Names of the cameras whose rays were dropped as outliers, joined by
        ``;`` (``""``: none).
    """

    time: np.ndarray
    names: tuple[str, ...]
    points: np.ndarray
    residual: np.ndarray
    n_cameras: np.ndarray
    filtered: np.ndarray | None = None
    sigma: np.ndarray | None = None
    dropped: np.ndarray | None = None

    def __post_init__(self) -> None:
        time = np.asarray(self.time, dtype=float).reshape(-1)
        names = tuple(str(name) for name in self.names)
        t, p = time.shape[0], len(names)
        if len(set(names)) != p:
            raise InputError("points3d target names must be unique; rename the duplicates")
        points = np.asarray(self.points, dtype=float)
        if points.shape != (t, p, 3):
            raise InputError(f"points3d points have shape {points.shape}, expected {(t, p, 3)} (T, P, 3)")
        residual = np.asarray(self.residual, dtype=float)
        n_cameras = np.asarray(self.n_cameras, dtype=np.int64)
        if residual.shape != (t, p) or n_cameras.shape != (t, p):
            raise InputError(f"points3d residual and n_cameras must have shape {(t, p)} (T, P)")
        filtered = np.full((t, p, 3), np.nan) if self.filtered is None else np.asarray(self.filtered, float)
        if filtered.shape != (t, p, 3):
            raise InputError(f"points3d filtered has shape {filtered.shape}, expected {(t, p, 3)}")
        sigma = np.full((t, p, 3), np.nan) if self.sigma is None else np.asarray(self.sigma, float)
        dropped = np.full((t, p), "", dtype=object) if self.dropped is None else np.asarray(self.dropped, object)
        if sigma.shape != (t, p, 3) or dropped.shape != (t, p):
            raise InputError(f"points3d sigma and dropped must have shapes {(t, p, 3)} and {(t, p)}")
        for name, value in (("time", time), ("names", names), ("points", points), ("residual", residual),
                            ("n_cameras", n_cameras), ("filtered", filtered), ("sigma", sigma),
                            ("dropped", dropped)):
            object.__setattr__(self, name, value)


def write_points3d_csv(path: str | os.PathLike[str], table: Points3DTable) -> None:
    """Write ``points3d.csv``, one row per time and target (time-major).

    Columns ``time,target,x,y,z,residual,n_cameras,x_filtered,y_filtered,z_filtered,``
    ``sigma_x,sigma_y,sigma_z,dropped``.
    """
    t, p = table.residual.shape
    points = table.points.reshape(t * p, 3)
    filtered = table.filtered.reshape(t * p, 3)
    sigma = table.sigma.reshape(t * p, 3)
    _write_rows(path, POINTS3D_COLUMNS, [
        _format_floats(np.repeat(table.time, p), _TIME_DECIMALS),
        np.tile(np.array(table.names, dtype=object), t),
        *(_format_floats(points[:, k], _DECIMALS) for k in range(3)),
        _format_floats(table.residual.reshape(-1), _DECIMALS),
        _format_ints(table.n_cameras.reshape(-1)),
        *(_format_floats(filtered[:, k], _DECIMALS) for k in range(3)),
        *(_format_floats(sigma[:, k], _DECIMALS) for k in range(3)),
        table.dropped.reshape(-1),
    ])


def read_points3d_csv(path: str | os.PathLike[str]) -> Points3DTable:
    """Read ``points3d.csv`` back into arrays on its time base.

    Rows may come in any order; times are sorted and targets keep the order
    of their first appearance. A (time, target) pair absent from the file is
    NaN. Filtered, sigma and dropped columns are optional.

    Raises
    ------
    ConfigError
        Naming the file and line of a malformed cell or a repeated
        (time, target) pair.
    """
    path = Path(path)
    cols, lines = _read_rows(path, POINTS3D_COLUMNS[:7])
    time_text = cols["time"]
    times = _parse_floats(path, "time", time_text, lines)
    if np.isnan(times).any():
        raise ConfigError(f"{path}:{lines[int(np.argmax(np.isnan(times)))]}: empty time; every row needs one")
    base, t_index = np.unique(times, return_inverse=True)
    targets = np.array(cols["target"], dtype=str)
    sorted_names, first_row, sorted_index = np.unique(targets, return_index=True, return_inverse=True)
    order = np.argsort(first_row)  # targets in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    names = tuple(str(name) for name in sorted_names[order])
    p_index = rank[sorted_index.reshape(-1)]
    flat = t_index * len(names) + p_index
    unique_flat, first = np.unique(flat, return_index=True)
    if unique_flat.shape[0] != flat.shape[0]:
        seen = np.zeros(flat.shape[0], dtype=bool)
        seen[first] = True
        row = int(np.argmax(~seen))
        raise ConfigError(
            f"{path}:{lines[row]}: time {time_text[row]} and target {cols['target'][row]} appear twice; "
            "keep one row per time and target"
        )
    t, p = base.shape[0], len(names)
    points = np.full((t * p, 3), np.nan)
    filtered = np.full((t * p, 3), np.nan)
    residual = np.full(t * p, np.nan)
    n_cameras = np.zeros(t * p, dtype=np.int64)
    sigma = np.full((t * p, 3), np.nan)
    dropped = np.full(t * p, "", dtype=object)
    for k, axis in enumerate("xyz"):
        points[flat, k] = _parse_floats(path, axis, cols[axis], lines)
        for extra, into in ((f"{axis}_filtered", filtered), (f"sigma_{axis}", sigma)):
            if extra in cols:
                into[flat, k] = _parse_floats(path, extra, cols[extra], lines)
    if "dropped" in cols:
        dropped[flat] = cols["dropped"]
    residual[flat] = _parse_floats(path, "residual", cols["residual"], lines)
    n_cameras[flat] = _parse_ints(path, "n_cameras", cols["n_cameras"], lines)
    return Points3DTable(
        time=base, names=names, points=points.reshape(t, p, 3), residual=residual.reshape(t, p),
        n_cameras=n_cameras.reshape(t, p), filtered=filtered.reshape(t, p, 3),
        sigma=sigma.reshape(t, p, 3), dropped=dropped.reshape(t, p),
    )


# ---------------------------------------------------------------- angles

@dataclass(frozen=True)
class AnglesTable:
    """Ankle angles against time (thesis section V), degrees.

    Attributes
    ----------
    time : ndarray of shape (T,)
        Seconds on the lights clock.
    unfiltered : ndarray of shape (T, 3)
        Columns :data:`ANGLE_NAMES`, degrees; NaN where a target was missing.
    filtered : ndarray of shape (T, 3)
        The same after low-pass filtering; NaN where not filtered.
    """

    time: np.ndarray
    unfiltered: np.ndarray
    filtered: np.ndarray | None = None

    def __post_init__(self) -> None:
        time = np.asarray(self.time, dtype=float).reshape(-1)
        unfiltered = np.asarray(self.unfiltered, dtype=float)
        t = time.shape[0]
        if unfiltered.shape != (t, 3):
            raise InputError(f"angles have shape {unfiltered.shape}, expected {(t, 3)} (T, 3)")
        filtered = np.full((t, 3), np.nan) if self.filtered is None else np.asarray(self.filtered, float)
        if filtered.shape != (t, 3):
            raise InputError(f"filtered angles have shape {filtered.shape}, expected {(t, 3)} (T, 3)")
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "unfiltered", unfiltered)
        object.__setattr__(self, "filtered", filtered)


def write_angles_csv(path: str | os.PathLike[str], table: AnglesTable) -> None:
    """Write ``angles.csv``: ``time``, the three angles, then their ``_filtered`` twins (degrees)."""
    _write_rows(path, ("time",) + ANGLES_COLUMNS, [
        _format_floats(table.time, _TIME_DECIMALS),
        *(_format_floats(table.unfiltered[:, k], _DECIMALS) for k in range(3)),
        *(_format_floats(table.filtered[:, k], _DECIMALS) for k in range(3)),
    ])


def read_angles_csv(path: str | os.PathLike[str]) -> AnglesTable:
    """Read ``angles.csv`` (the ``_filtered`` columns are optional)."""
    path = Path(path)
    cols, lines = _read_rows(path, ("time",) + ANGLE_NAMES)
    n = len(lines)

    def column(name: str) -> np.ndarray:
        return _parse_floats(path, name, cols[name], lines) if name in cols else np.full(n, np.nan)

    return AnglesTable(
        time=column("time"),
        unfiltered=np.column_stack([column(name) for name in ANGLE_NAMES]) if n else np.empty((0, 3)),
        filtered=np.column_stack([column(f"{name}_filtered") for name in ANGLE_NAMES])
        if n else np.empty((0, 3)),
    )

