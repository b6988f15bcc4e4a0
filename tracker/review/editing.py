"""Editing the corrections file (SPEC §4) one row at a time, safely.

The review page changes one camera/frame/target at a time: place it, mark
it not visible, or remove the row. :class:`CorrectionsEditor` applies each
edit to the file as it is on disk *now*: under a lock it re-reads the file,
changes the one row (in place, where a row for the same camera, frame and
target exists; else appended), keeps every other line as written — rows,
their order, comment and blank lines — checks the result parses
(:func:`tracker.corrections.parse_corrections`) and writes it atomically.
Two browser tabs (or a person editing the file by hand between clicks)
therefore never lose each other's rows: the server is the one writer, and
each edit touches only its own row.

Undo is an edit too: every edit returns the row it replaced (or None), and
putting that back is :meth:`CorrectionsEditor.restore`.
"""

from __future__ import annotations

import csv
import fcntl
import io
import math
import os
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from tracker.corrections import HEADER, parse_corrections
from tracker.errors import CorrectionsError, OutputError
from tracker.formats.atomic import atomic_write_text

__all__ = ["Row", "CorrectionsEditor", "snap_to_blob", "EditError"]

#: A name that is one CSV cell as it stands: no comma, quote or line break, not a comment, no outer spaces.
_NAME = re.compile(r"^[^,\"\r\n#\s][^,\"\r\n]{0,62}(?<!\s)$|^[^,\"\r\n#\s]$")


class EditError(CorrectionsError):
    """An edit request that cannot be applied (bad camera, frame, target or pixel)."""


@dataclass(frozen=True)
class Row:
    """One camera/frame/target row: ``uv`` in pixels, or None for "not visible".

    ``written`` is the line as it stands in the file and ``line`` its index
    among the file's lines, for a row read from it (an undo puts back those
    very characters at that place).
    """

    camera: str
    frame: int
    target: str
    uv: tuple[float, float] | None
    written: str = field(default="", compare=False)
    line: int = field(default=-1, compare=False)

    def text(self) -> str:
        """The row as a line of the file: as written, or with pixels to 0.001 px."""
        if self.written:
            return self.written
        if self.uv is None:
            return f"{self.camera},{self.frame},{self.target},,"
        return f"{self.camera},{self.frame},{self.target},{self.uv[0]:.3f},{self.uv[1]:.3f}"

    def as_dict(self) -> dict:
        return {"camera": self.camera, "frame": self.frame, "target": self.target,
                "u": None if self.uv is None else self.uv[0], "v": None if self.uv is None else self.uv[1]}


def snap_to_blob(uv, blobs, radius_px: float = 4.0) -> tuple[tuple[float, float], bool]:
    """The nearest blob centroid to ``uv`` if one is within ``radius_px``, else ``uv``.

    Parameters
    ----------
    uv : array_like of shape (2,)
        Where the person clicked, px.
    blobs : ndarray of shape (B, 2)
        The frame's detected blob centroids (subpixel, px).
    radius_px : float

    Returns
    -------
    (u, v) : tuple of float
    snapped : bool
        Whether a blob was taken.
    """
    point = np.asarray(uv, dtype=float)
    blobs = np.asarray(blobs, dtype=float).reshape(-1, 2)
    if len(blobs):
        distance = np.hypot(*(blobs - point).T)
        nearest = int(np.argmin(distance))
        if distance[nearest] <= radius_px:
            return (float(blobs[nearest, 0]), float(blobs[nearest, 1])), True
    return (float(point[0]), float(point[1])), False


class CorrectionsEditor:
    """The one writer of a corrections file.

    Parameters
    ----------
    path : Path
        The corrections file (created with its header on the first edit).
    cameras : sequence of str
        The trial's camera names in command-line order (rows may name a
        camera by its 1-based position).
    frame_counts : sequence of int
        Frames per camera (an edit's frame must be one of them).
    sizes : sequence of (width, height)
        Image size per camera (an edit's pixel must be inside it).

    Raises
    ------
    CorrectionsError
        The existing file does not parse (its own message: line and reason).
    OutputError
        The file or its folder cannot be written.
    """

    def __init__(self, path: Path, cameras: Sequence[str], frame_counts: Sequence[int], sizes) -> None:
        self.path = Path(path)
        self.cameras = tuple(cameras)
        self.frame_counts = dict(zip(self.cameras, frame_counts))
        self.sizes = dict(zip(self.cameras, sizes))
        self._lock = threading.Lock()
        self._check_writable()
        self.rows()  # a file that does not parse is reported now, not at the first click

    def _check_writable(self) -> None:
        target = self.path if self.path.exists() else self.path.parent
        if not target.exists() or not os.access(target, os.W_OK):
            raise OutputError(f"cannot write the corrections file {self.path}: "
                              f"{'it' if self.path.exists() else 'its folder'} is not writable; "
                              "give --corrections FILE in a folder you can write")

    # --- reading ---------------------------------------------------------
    def _text(self) -> str:
        try:
            return self.path.read_text(encoding="utf-8") if self.path.exists() else ",".join(HEADER) + "\n"
        except (OSError, UnicodeDecodeError) as err:
            raise CorrectionsError(f"{self.path}: cannot read it ({err}); fix or move the file") from None

    def _resolve(self, written: str) -> str | None:
        if written in self.cameras:
            return written
        if written.isdigit() and 1 <= int(written) <= len(self.cameras):
            return self.cameras[int(written) - 1]
        return None

    def rows(self) -> list[Row]:
        """Every row of the file, in file order, cameras by name."""
        parsed = parse_corrections(self._text(), source=str(self.path), camera_names=self.cameras)
        return [Row(self._resolve(r.camera), r.frame, r.target, r.uv) for r in parsed.rows]

    # --- editing ---------------------------------------------------------
    def check(self, row: Row) -> Row:
        """``row`` if it is a valid edit for this trial, else EditError saying why."""
        if row.camera not in self.cameras:
            raise EditError(f"camera {row.camera!r} is not in this trial ({', '.join(self.cameras)})")
        if not isinstance(row.frame, int) or not 0 <= row.frame < self.frame_counts[row.camera]:
            raise EditError(f"frame {row.frame!r} is outside 0..{self.frame_counts[row.camera] - 1} of {row.camera}")
        if not isinstance(row.target, str) or not _NAME.match(row.target):
            raise EditError(f"target {row.target!r} is not a name (one CSV cell: no comma, quote or line break)")
        if row.uv is not None:
            width, height = self.sizes[row.camera]
            u, v = row.uv
            if not (math.isfinite(u) and math.isfinite(v) and -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
                raise EditError(f"pixel ({u}, {v}) is outside {row.camera}'s {width}x{height} image")
        return row

    def set(self, row: Row) -> Row | None:
        """Write ``row`` (replacing the row of its camera/frame/target); the row it replaced."""
        return self._edit(self.check(row).camera, row.frame, row.target, row)

    def remove(self, camera: str, frame: int, target: str) -> Row | None:
        """Delete the row of ``camera``/``frame``/``target``; the row it was (None: there was none)."""
        self.check(Row(camera, frame, target, None))
        return self._edit(camera, frame, target, None)

    def restore(self, camera: str, frame: int, target: str, previous: Row | None) -> Row | None:
        """Put back what an edit replaced (``previous``, or no row at all)."""
        return self._edit(camera, frame, target, previous)

    def _edit(self, camera: str, frame: int, target: str, new: Row | None) -> Row | None:
        with self._lock, self._file_lock():
            lines = self._text().splitlines()
            found, old = self._find(lines, camera, frame, target)
            if found is None:
                if new is not None and new.line >= 0:  # a removed row put back where it was
                    lines.insert(min(new.line, len(lines)), new.text())
                elif new is not None:
                    lines.append(new.text())
            elif new is None:
                del lines[found]
            else:
                lines[found] = new.text()
            text = "\n".join(lines) + "\n"
            parse_corrections(text, source=str(self.path), camera_names=self.cameras)
            atomic_write_text(self.path, text)
            return old

    def _find(self, lines: list[str], camera: str, frame: int, target: str) -> tuple[int | None, Row | None]:
        """The index of the line setting camera/frame/target, and that row."""
        header_seen = False
        for index, line in enumerate(lines):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = [cell.strip() for cell in next(csv.reader(io.StringIO(line)), [])]
            if not header_seen:
                header_seen = True
                continue
            if len(cells) != len(HEADER) or not cells[1].lstrip("-").isdigit():
                continue
            if self._resolve(cells[0]) == camera and int(cells[1]) == frame and cells[2] == target:
                uv = (float(cells[3]), float(cells[4])) if cells[3] else None
                return index, Row(camera, frame, target, uv, written=line, line=index)
        return None, None

    def _file_lock(self):
        """An advisory lock on the file's folder, for writers other than this server's threads.

        The folder, not the file: an atomic write replaces the file (a new
        inode), which would leave a lock on the old one meaningless.
        """
        return _FolderLock(self.path.parent)


class _FolderLock:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.fd = -1

    def __enter__(self):
        self.fd = os.open(self.folder, os.O_RDONLY)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)
