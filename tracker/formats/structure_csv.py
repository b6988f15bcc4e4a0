"""A calibration structure from a CSV file (``--structure STRUCTURE.csv``).

The file has a header and one row per control point::

    name,x,y,z
    CP1,17.56,0.01,16.97
    ...

Coordinates are in the structure's own frame. Their unit is centimetres
unless the header says otherwise with a suffix shared by the three
coordinate columns: ``name,x_mm,y_mm,z_mm`` (``mm``, ``cm``, ``m`` or
``in``). Lines starting with ``#`` and blank lines are ignored. At least
six points, unique names, finite numbers, not all in one plane. Every
problem is a :class:`~tracker.errors.ConfigError` naming the file, the line
and the fix.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from solver.structure import Structure
from tracker.errors import ConfigError
from tracker.formats.atomic import atomic_open
from tracker.formats.text import read_user_text

__all__ = ["read_structure_csv", "write_structure_csv", "LENGTH_UNITS", "COPLANAR_RATIO"]

LENGTH_UNITS = ("mm", "cm", "m", "in")
"""Units a structure CSV header may name."""

COPLANAR_RATIO = 1e-3
"""Points count as coplanar when the smallest singular value of the centred
points is below this fraction of the largest (the thinnest extent of the
cloud is < 0.1 % of its widest): the DLT's 11 unknowns are then not
determined (Walton 1981 needs points off one plane)."""

_MIN_POINTS = 6


def _header_unit(path: Path, header: list[str]) -> str:
    cells = [cell.strip().lower() for cell in header]
    if len(cells) != 4 or cells[0] != "name":
        raise ConfigError(
            f"{path}:1: header is {','.join(header)!r}; it must be name,x,y,z "
            "(or name,x_mm,y_mm,z_mm to give the unit)"
        )
    if cells[1:] == ["x", "y", "z"]:
        return "cm"
    suffixes = {cell.partition("_")[2] for cell in cells[1:]}
    axes = [cell.partition("_")[0] for cell in cells[1:]]
    unit = suffixes.pop() if len(suffixes) == 1 else ""
    if axes != ["x", "y", "z"] or unit not in LENGTH_UNITS:
        raise ConfigError(
            f"{path}:1: header is {','.join(header)!r}; it must be name,x,y,z or name,x_U,y_U,z_U "
            f"with one unit U of {', '.join(LENGTH_UNITS)}"
        )
    return unit


def read_structure_csv(path: str | os.PathLike[str]) -> Structure:
    """Read a calibration structure.

    Parameters
    ----------
    path : path-like
        CSV with header ``name,x,y,z`` (cm) or ``name,x_U,y_U,z_U``.

    Returns
    -------
    Structure
        ``names`` in file order, ``points`` of shape (M, 3) in ``unit``.

    Raises
    ------
    ConfigError
        Unreadable file, bad header, a row without four cells, an empty or
        repeated name, a non-numeric or non-finite coordinate, fewer than six
        points, or coplanar points.
    """
    path = Path(path)
    text = read_user_text(path, what="structure file", option="--structure", expected="a CSV name,x,y,z",
                          error=ConfigError)

    rows: list[tuple[int, list[str]]] = []
    for number, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        rows.append((number, row))
    if not rows:
        raise ConfigError(f"{path}: no header; the first line must be name,x,y,z")
    header = rows[0][1]  # comment lines may come before the header
    unit = _header_unit(path, header)

    names: list[str] = []
    coordinates = np.empty((len(rows) - 1, 3))
    first_line: dict[str, int] = {}
    for i, (number, row) in enumerate(rows[1:]):
        if len(row) != 4:
            raise ConfigError(f"{path}:{number}: {len(row)} cells; each row must be name,x,y,z")
        name = row[0].strip()
        if not name:
            raise ConfigError(f"{path}:{number}: empty point name; give every control point a name")
        if name in first_line:
            raise ConfigError(
                f"{path}:{number}: point name {name!r} already used on line {first_line[name]}; "
                "names must be unique"
            )
        first_line[name] = number
        for k, (axis, cell) in enumerate(zip("xyz", row[1:])):
            try:
                value = float(cell)
            except ValueError:
                raise ConfigError(
                    f"{path}:{number}: {axis} of {name} is {cell.strip()!r}, not a number; write a decimal number"
                ) from None
            if not np.isfinite(value):
                raise ConfigError(f"{path}:{number}: {axis} of {name} is {cell.strip()}; coordinates must be finite")
            coordinates[i, k] = value
        names.append(name)

    if len(names) < _MIN_POINTS:
        raise ConfigError(
            f"{path}: {len(names)} control points; the DLT needs at least {_MIN_POINTS} "
            "(not all in one plane): add points"
        )
    singular = np.linalg.svd(coordinates - coordinates.mean(axis=0), compute_uv=False)
    if singular[0] == 0.0 or singular[2] < COPLANAR_RATIO * singular[0]:
        raise ConfigError(
            f"{path}: the {len(names)} control points lie in one plane (thickness "
            f"{singular[2] / max(singular[0], 1e-300):.1e} of their extent); the DLT needs points "
            "at different depths: add points off that plane"
        )
    return Structure(names=tuple(names), points=coordinates, unit=unit)


def write_structure_csv(path: str | os.PathLike[str], structure: Structure) -> None:
    """Write ``structure`` in the format :func:`read_structure_csv` reads (atomically).

    The unit goes into the header (``name,x_mm,y_mm,z_mm``) unless it is cm.
    """
    unit = getattr(structure, "unit", "cm")
    header = ["name", "x", "y", "z"] if unit == "cm" else ["name", f"x_{unit}", f"y_{unit}", f"z_{unit}"]
    with atomic_open(path, "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(header)
        for name, point in zip(structure.names, np.asarray(structure.points, dtype=float)):
            writer.writerow([name, *(repr(float(c)) for c in point)])
