"""``angles.csv``: the ankle angles (SPEC §5, thesis section V), as an :class:`~tracker.artefacts.AnglesResult`.

Columns ``time``, the three angles of :data:`ANGLE_NAMES` in degrees, then
their ``_filtered`` twins; one row per time (*wide*). The file does not say
why a sample is NaN: the angles read back have
:class:`~solver.jca.AnkleAngles`' default (empty) ``reason``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from solver.jca import AnkleAngles
from tracker.artefacts import AnglesResult
from tracker.errors import InputError
from tracker.formats.csv_rows import DECIMALS, TIME_DECIMALS, format_floats, parse_floats, read_rows, write_rows

__all__ = ["ANGLE_NAMES", "ANGLES_COLUMNS", "write_angles_csv", "read_angles_csv"]

ANGLE_NAMES: tuple[str, str, str] = ("dorsi_plantar", "inversion_eversion", "medial_lateral")
"""The three ankle angles of thesis section V, in ``angles.csv`` column order (:class:`AnkleAngles` fields)."""

ANGLES_COLUMNS = ("time",) + ANGLE_NAMES + tuple(f"{name}_filtered" for name in ANGLE_NAMES)


def _columns(angles: AnkleAngles, t: int, which: str) -> list[np.ndarray]:
    """The three angle columns (each (T,), degrees), or an InputError."""
    columns = [np.asarray(getattr(angles, name), float).reshape(-1) for name in ANGLE_NAMES]
    for name, column in zip(ANGLE_NAMES, columns):
        if column.shape != (t,):
            raise InputError(f"{which} angle {name} has {column.shape[0]} values, expected {t}; one per time")
    return columns


def write_angles_csv(path: str | os.PathLike[str], angles: AnglesResult) -> None:
    """Write ``angles.csv``: ``time``, the three angles, then their ``_filtered`` twins (degrees).

    Raises
    ------
    InputError
        An angle with another number of values than ``times``.
    """
    t = np.shape(angles.times)[0]
    write_rows(path, ANGLES_COLUMNS, [
        format_floats(angles.times, TIME_DECIMALS),
        *(format_floats(column, DECIMALS) for column in _columns(angles.unfiltered, t, "unfiltered")),
        *(format_floats(column, DECIMALS) for column in _columns(angles.filtered, t, "filtered")),
    ])


def read_angles_csv(path: str | os.PathLike[str]) -> AnglesResult:
    """Read ``angles.csv`` (the ``_filtered`` columns are optional: NaN when absent).

    Raises
    ------
    ConfigError
        Naming the file and line of the first malformed cell, or the
        missing columns.
    """
    path = Path(path)
    cols, lines = read_rows(path, ("time",) + ANGLE_NAMES)
    n = len(lines)

    def column(name: str) -> np.ndarray:
        return parse_floats(path, name, cols[name], lines) if name in cols else np.full(n, np.nan)

    return AnglesResult(
        times=column("time"),
        unfiltered=AnkleAngles(*(column(name) for name in ANGLE_NAMES)),
        filtered=AnkleAngles(*(column(f"{name}_filtered") for name in ANGLE_NAMES)),
    )
