"""Rows of the trial's CSV files: writing string columns, reading them back checked.

The four CSV outputs (``timestamps.csv``, ``tracks2d.csv``, ``points3d.csv``,
``angles.csv``, SPEC §5) share this: a header line, one row per record,
missing values as empty cells on disk and NaN in memory (never a sentinel
number). Floats are written with a fixed number of decimals so that files
diff cleanly between runs:

============================  ==========  ===============================
column                        decimals    resolution
============================  ==========  ===============================
``time``                      6           1 µs
``u``, ``v``, ``residual``    4           0.1 milli-pixel
``x``, ``y``, ``z`` (+ filt.) 4           1 µm when the unit is cm
angles                        4           0.0001 degree
``confidence``                4
============================  ==========  ===============================

A malformed file raises :class:`~tracker.errors.ConfigError` in one line
naming the file, the line and what to do.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tracker.errors import ConfigError, InputError
from tracker.formats.atomic import atomic_open

__all__ = [
    "TIME_DECIMALS",
    "DECIMALS",
    "format_floats",
    "format_ints",
    "write_rows",
    "read_rows",
    "parse_floats",
    "parse_ints",
    "rows_by",
    "check_length",
]

TIME_DECIMALS = 6
"""Decimals of a time in seconds (1 µs)."""
DECIMALS = 4
"""Decimals of every other float."""


def format_floats(values: np.ndarray, decimals: int) -> np.ndarray:
    """Fixed-decimal strings of ``values`` (N,), ``''`` where NaN (vectorised)."""
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    rounded = np.where(finite, np.round(values, decimals) + 0.0, 0.0)  # +0.0: no "-0.0000"
    text = np.char.mod(f"%.{decimals}f", rounded)
    return np.where(finite, text, "").astype(object)


def format_ints(values: np.ndarray) -> np.ndarray:
    """Decimal strings of integers ``values`` (N,)."""
    return np.char.mod("%d", np.asarray(values, dtype=np.int64)).astype(object)


def write_rows(path: str | os.PathLike[str], header: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    """Write string columns ``columns`` (each (N,)) under ``header``, whole or not at all."""
    with atomic_open(path, "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(header)
        if len(columns) and len(columns[0]):
            writer.writerows(zip(*columns))


def read_rows(path: str | os.PathLike[str], required: Sequence[str]) -> tuple[dict[str, list[str]], list[int]]:
    """Read a CSV into string columns, checking the header has ``required``.

    Blank rows are skipped; cells are stripped.

    Returns
    -------
    columns : dict of str -> list of str
        The cells by header name.
    lines : list of int
        The file line number of each row (for error messages).

    Raises
    ------
    ConfigError
        The file cannot be read, is empty, lacks a required column or has a
        row of another length than the header.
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


def parse_floats(path: Path, name: str, cells: list[str], lines: list[int]) -> np.ndarray:
    """Column ``name`` as floats (N,), NaN for empty cells; ConfigError at the first bad cell."""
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


def parse_ints(path: Path, name: str, cells: list[str], lines: list[int]) -> np.ndarray:
    """Column ``name`` as integers (N,); ConfigError at the first bad cell."""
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


def rows_by(keys: list[str]) -> dict[str, np.ndarray]:
    """Row indices (int, in file order) of each distinct key, keys in order of first appearance."""
    groups: dict[str, list[int]] = {}
    for i, key in enumerate(keys):
        groups.setdefault(key, []).append(i)
    return {key: np.array(rows, dtype=np.int64) for key, rows in groups.items()}


def check_length(what: str, name: str, values, n: int) -> np.ndarray:
    """``values`` as a 1-D array of ``n`` items, else an InputError naming ``what`` and column ``name``."""
    array = np.asarray(values).reshape(-1) if values is not None else None
    if array is None or array.shape != (n,):
        given = "none" if array is None else array.shape[0]
        raise InputError(f"{what}: column {name} has {given} values, expected {n}; pass one per row")
    return array
