"""``points3d.csv``: the 3D trajectories (SPEC §5), as a :class:`~tracker.artefacts.Points3D`.

Columns ``time,target,x,y,z,residual,n_cameras,x_filtered,y_filtered,z_filtered,``
``sigma_x,sigma_y,sigma_z,dropped`` (the SPEC's seven first), stored *long*:
one row per time and target, time-major; in memory the arrays are on the
common time base, ``(T, P, 3)``. ``dropped`` names the cameras whose rays
were dropped as outliers, joined by ``;``. The file holds neither the
filter's cutoffs nor the cameras' pixel noise (None when read back).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tracker.artefacts import Points3D
from tracker.errors import ConfigError, InputError
from tracker.formats.csv_rows import (
    DECIMALS,
    TIME_DECIMALS,
    format_floats,
    format_ints,
    parse_floats,
    parse_ints,
    read_rows,
    write_rows,
)

__all__ = ["POINTS3D_COLUMNS", "write_points3d_csv", "read_points3d_csv"]

POINTS3D_COLUMNS = (
    "time", "target", "x", "y", "z", "residual", "n_cameras",
    "x_filtered", "y_filtered", "z_filtered", "sigma_x", "sigma_y", "sigma_z", "dropped",
)


def _checked(points: Points3D) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``points``' (T, P, 3) arrays points, filtered, sigma (NaN when None), or an InputError."""
    t, p = np.shape(points.times)[0], len(points.names)
    if len(set(points.names)) != p:
        raise InputError("points3d target names must be unique; rename the duplicates")
    sigma = np.full((t, p, 3), np.nan) if points.sigma is None else np.asarray(points.sigma, float)
    for name, value, shape in (("points", points.points, (t, p, 3)), ("filtered", points.filtered, (t, p, 3)),
                               ("sigma", sigma, (t, p, 3)), ("residual", points.residual, (t, p)),
                               ("n_cameras", points.n_cameras, (t, p))):
        if np.shape(value) != shape:
            raise InputError(f"points3d {name} has shape {np.shape(value)}, expected {shape} for "
                             f"{t} times and {p} targets")
    return np.asarray(points.points, float), np.asarray(points.filtered, float), sigma


def _dropped_cells(points: Points3D) -> np.ndarray:
    """(T, P) cells of the ``dropped`` column: camera names joined by ``;``, ``""`` for none."""
    shape = np.shape(points.residual)
    out = np.full(shape, "", dtype=object)
    if points.dropped is None:
        return out
    dropped = np.asarray(points.dropped, bool)
    cameras = points.cameras
    if cameras is None or dropped.shape != (*shape, len(cameras)):
        raise InputError(f"points3d dropped has shape {dropped.shape}; it needs the cameras' names "
                         f"(Points3D.cameras) and shape {(*shape, 'C')}, one per camera")
    for t, p in zip(*np.nonzero(dropped.any(axis=-1))):
        out[t, p] = ";".join(name for name, gone in zip(cameras, dropped[t, p]) if gone)
    return out


def write_points3d_csv(path: str | os.PathLike[str], points: Points3D) -> None:
    """Write ``points3d.csv``, one row per time and target (time-major).

    Parameters
    ----------
    path : path-like
    points : Points3D
        ``sigma`` None writes empty ``sigma_*`` cells; ``dropped`` None
        empty ``dropped`` cells (otherwise ``cameras`` names its last axis).

    Raises
    ------
    InputError
        Arrays of shapes that do not fit ``times`` and ``names``, repeated
        names, or ``dropped`` without ``cameras``.
    """
    xyz, filtered, sigma = _checked(points)
    t, p = xyz.shape[:2]
    xyz, filtered, sigma = xyz.reshape(t * p, 3), filtered.reshape(t * p, 3), sigma.reshape(t * p, 3)
    write_rows(path, POINTS3D_COLUMNS, [
        format_floats(np.repeat(np.asarray(points.times, float), p), TIME_DECIMALS),
        np.tile(np.array(points.names, dtype=object), t),
        *(format_floats(xyz[:, k], DECIMALS) for k in range(3)),
        format_floats(np.asarray(points.residual).reshape(-1), DECIMALS),
        format_ints(np.asarray(points.n_cameras).reshape(-1)),
        *(format_floats(filtered[:, k], DECIMALS) for k in range(3)),
        *(format_floats(sigma[:, k], DECIMALS) for k in range(3)),
        _dropped_cells(points).reshape(-1),
    ])


def _grid(path: Path, cols: dict[str, list[str]], lines: list[int]):
    """The time base (T,), target names (P), and each row's flat index ``t * P + p``.

    Raises ConfigError on an empty time or a repeated (time, target) pair.
    """
    times = parse_floats(path, "time", cols["time"], lines)
    if np.isnan(times).any():
        raise ConfigError(f"{path}:{lines[int(np.argmax(np.isnan(times)))]}: empty time; every row needs one")
    base, t_index = np.unique(times, return_inverse=True)
    targets = np.array(cols["target"], dtype=str)
    sorted_names, first_row, sorted_index = np.unique(targets, return_index=True, return_inverse=True)
    order = np.argsort(first_row)  # targets in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    names = tuple(str(name) for name in sorted_names[order])
    flat = t_index.reshape(-1) * len(names) + rank[sorted_index.reshape(-1)]
    unique_flat, first = np.unique(flat, return_index=True)
    if unique_flat.shape[0] != flat.shape[0]:
        seen = np.zeros(flat.shape[0], dtype=bool)
        seen[first] = True
        row = int(np.argmax(~seen))
        raise ConfigError(
            f"{path}:{lines[row]}: time {cols['time'][row]} and target {cols['target'][row]} appear twice; "
            "keep one row per time and target"
        )
    return base, names, flat


def _dropped(path: Path, cells: list[str], lines: list[int], flat: np.ndarray, size: int,
             cameras: Sequence[str] | None) -> tuple[np.ndarray, tuple[str, ...]]:
    """The (size, C) dropped flags of the ``dropped`` cells, and the C cameras' names."""
    named = [[name for name in cell.split(";") if name] for cell in cells]
    if cameras is None:
        cameras = tuple(dict.fromkeys(name for names in named for name in names))
    cameras = tuple(cameras)
    index = {name: c for c, name in enumerate(cameras)}
    dropped = np.zeros((size, len(cameras)), dtype=bool)
    for row, names in enumerate(named):
        for name in names:
            if name not in index:
                raise ConfigError(f"{path}:{lines[row]}: dropped names camera {name!r}, not one of "
                                  f"{', '.join(cameras)}; fix the row")
            dropped[flat[row], index[name]] = True
    return dropped, cameras


def read_points3d_csv(path: str | os.PathLike[str], cameras: Sequence[str] | None = None) -> Points3D:
    """Read ``points3d.csv`` back into arrays on its time base.

    Rows may come in any order; times are sorted and targets keep the order
    of their first appearance. A (time, target) pair absent from the file is
    NaN with ``n_cameras`` 0. The filtered columns are optional (NaN when
    absent); without ``sigma_*`` columns ``sigma`` is None, without a
    ``dropped`` column ``dropped`` is None. ``cutoff_hz`` and ``noise_px``
    are not in the file: None.

    Parameters
    ----------
    path : path-like
    cameras : sequence of str, optional
        The run's cameras, the order of ``dropped``'s last axis. Without
        them ``cameras`` holds only those the ``dropped`` column names, in
        order of first appearance (the file does not list the others).

    Raises
    ------
    ConfigError
        Naming the file and line of a malformed cell, a repeated
        (time, target) pair, or a dropped camera not in ``cameras``.
    """
    path = Path(path)
    cols, lines = read_rows(path, POINTS3D_COLUMNS[:7])
    base, names, flat = _grid(path, cols, lines)
    size = base.shape[0] * len(names)

    def grid(name: str, fill: float = np.nan) -> np.ndarray:
        out = np.full(size, fill)
        out[flat] = parse_floats(path, name, cols[name], lines)
        return out

    xyz = np.stack([grid(axis) for axis in "xyz"], axis=-1)
    filtered = np.stack([grid(f"{axis}_filtered") if f"{axis}_filtered" in cols else np.full(size, np.nan)
                         for axis in "xyz"], axis=-1)
    has_sigma = all(f"sigma_{axis}" in cols for axis in "xyz")
    sigma = np.stack([grid(f"sigma_{axis}") for axis in "xyz"], axis=-1) if has_sigma else None
    n_cameras = np.zeros(size, dtype=np.int64)
    n_cameras[flat] = parse_ints(path, "n_cameras", cols["n_cameras"], lines)
    dropped = None
    if "dropped" in cols:
        dropped, cameras = _dropped(path, cols["dropped"], lines, flat, size, cameras)
    shape = (base.shape[0], len(names))
    return Points3D(
        times=base, names=names, points=xyz.reshape(*shape, 3), residual=grid("residual").reshape(shape),
        n_cameras=n_cameras.reshape(shape), filtered=filtered.reshape(*shape, 3), cutoff_hz=None,
        dropped=None if dropped is None else dropped.reshape(*shape, len(cameras)),
        sigma=None if sigma is None else sigma.reshape(*shape, 3), noise_px=None,
        cameras=None if cameras is None else tuple(cameras),
    )
