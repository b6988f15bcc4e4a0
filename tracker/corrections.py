"""The corrections file (SPEC §4): a person's overrides of the tracker.

::

    camera,frame,target,u,v
    cam1,31,A,412.5,233.0
    cam2,31,A,150.25,301.75
    cam1,57,C,,

A row with ``u,v`` places ``target`` at that pixel in that frame (tracking
re-seeds from it); a row with both empty says the target is not visible
there. ``camera`` is the video's file stem or its 1-based position on the
command line (SPEC §2). The file is declarative: cine3d reads it on every
run; only ``cine3d review`` writes it, one row at a time
(:mod:`tracker.review.editing`).

The whole file is validated before anything is returned, so a bad row
means nothing is applied: :func:`read_corrections` raises
:class:`~tracker.errors.CorrectionsError` naming the file, the line and the
reason.
"""

from __future__ import annotations

import csv
import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tracker.errors import CorrectionsError
from tracker.formats.text import read_user_text

if TYPE_CHECKING:
    from tracker.tracking import ManualPoint

__all__ = ["Correction", "Corrections", "read_corrections", "parse_corrections", "HEADER"]

HEADER = ("camera", "frame", "target", "u", "v")


@dataclass(frozen=True)
class Correction:
    """One row of the corrections file.

    Attributes
    ----------
    line : int
        1-based line number in the file (for messages).
    camera : str
        As written: a camera name or a 1-based position.
    frame : int
        Frame index in that camera's file, from 0.
    target : str
        Target name (or a structure point's name in calibration frames).
    uv : tuple of float or None
        ``(u, v)`` pixels, or None for "not visible here".
    """

    line: int
    camera: str
    frame: int
    target: str
    uv: tuple[float, float] | None


@dataclass(frozen=True)
class Corrections:
    """A validated corrections file.

    Attributes
    ----------
    source : str
        The file's path (for messages).
    rows : tuple of Correction
        In file order.
    digest : str
        SHA-256 of the file's bytes (a stage-input fingerprint).
    """

    source: str
    rows: tuple[Correction, ...]
    digest: str = ""

    def __len__(self) -> int:
        return len(self.rows)

    def _matches(self, written: str, camera_name: str, camera_index: int) -> bool:
        return written == camera_name or (written.isdigit() and int(written) == camera_index)

    def for_camera(self, camera_name: str, camera_index: int) -> list[ManualPoint]:
        """The rows that concern one camera, as the tracker's manual points.

        Parameters
        ----------
        camera_name : str
            The camera's name (its video's file stem).
        camera_index : int
            Its 1-based position on the command line.

        Returns
        -------
        list of ManualPoint
            Sorted by frame then file order; ``uv`` an ndarray of shape (2,)
            in pixels, or None for "not visible".
        """
        # Imported here: a command reads the corrections file before anything heavy is imported.
        from tracker.tracking import ManualPoint

        chosen = [row for row in self.rows if self._matches(row.camera, camera_name, camera_index)]
        chosen.sort(key=lambda row: (row.frame, row.line))
        return [
            ManualPoint(frame=row.frame, target=row.target, uv=None if row.uv is None else np.array(row.uv))
            for row in chosen
        ]

    def check_frames(self, camera_names: Sequence[str], n_frames: Sequence[int]) -> None:
        """Reject rows for a frame the camera's video does not have.

        Parameters
        ----------
        camera_names : sequence of str
            The trial's cameras in command-line order.
        n_frames : sequence of int
            Frames each camera's videos hold (the longer of the motion and
            the calibration video).

        Raises
        ------
        CorrectionsError
            Naming the file, the line and the camera's last frame.
        """
        for row in self.rows:
            camera = _resolve_camera(row.camera, camera_names)
            if camera is None:
                continue
            count = n_frames[list(camera_names).index(camera)]
            if row.frame >= count:
                raise CorrectionsError(
                    f"{self.source}:{row.line}: frame {row.frame} is beyond {camera}'s video "
                    f"({count} frames, 0–{count - 1}); fix the frame number or delete the row"
                )

    def check_pixels(self, camera_names: Sequence[str], sizes: Sequence[tuple[int, int]]) -> None:
        """Reject rows placing a target outside the camera's image.

        Parameters
        ----------
        camera_names : sequence of str
        sizes : sequence of (width, height)
            Each camera's frame size, px. Pixel centres run from 0 to
            ``width - 1``; a position may lie up to half a pixel beyond.

        Raises
        ------
        CorrectionsError
            Naming the file, the line and the image's size.
        """
        for row in self.rows:
            camera = _resolve_camera(row.camera, camera_names)
            if camera is None or row.uv is None:
                continue
            width, height = sizes[list(camera_names).index(camera)]
            u, v = row.uv
            if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
                raise CorrectionsError(
                    f"{self.source}:{row.line}: ({u:g}, {v:g}) is outside {camera}'s image "
                    f"({width}×{height} px: u 0–{width - 1}, v 0–{height - 1}); fix the pixel or delete the row"
                )

    def check_cameras(self, camera_names: Sequence[str]) -> None:
        """Reject rows naming a camera that is not in the trial.

        Parameters
        ----------
        camera_names : sequence of str
            The trial's cameras in command-line order.

        Raises
        ------
        CorrectionsError
            At the first row whose camera is neither a name nor a position
            of ``camera_names``, is a number that is one camera's name and
            another's position, or when two rows name the same camera, frame
            and target through its name and its position.
        """
        resolved: dict[tuple[str, int, str], int] = {}
        for row in self.rows:
            if (row.camera in camera_names and row.camera.isdigit()
                    and 1 <= int(row.camera) <= len(camera_names)
                    and camera_names[int(row.camera) - 1] != row.camera):
                raise CorrectionsError(
                    f"{self.source}:{row.line}: camera {row.camera!r} is both a camera's name and the "
                    f"position of camera {camera_names[int(row.camera) - 1]}; rename that video so "
                    "its stem is not a number"
                )
            name = _resolve_camera(row.camera, camera_names)
            if name is None:
                raise CorrectionsError(
                    f"{self.source}:{row.line}: camera {row.camera!r} is not in this trial "
                    f"(cameras: {', '.join(camera_names)}, or 1..{len(camera_names)}); "
                    "use a video's file stem or its position"
                )
            key = (name, row.frame, row.target)
            if key in resolved:
                raise CorrectionsError(
                    f"{self.source}:{row.line}: camera {name}, frame {row.frame}, target {row.target} "
                    f"is already set on line {resolved[key]}; keep one row"
                )
            resolved[key] = row.line


def _resolve_camera(written: str, camera_names: Sequence[str]) -> str | None:
    if written in camera_names:
        return written
    if written.isdigit() and 1 <= int(written) <= len(camera_names):
        return camera_names[int(written) - 1]
    return None


def _coordinate(source: str, line: int, axis: str, cell: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise CorrectionsError(
            f"{source}:{line}: {axis} is {cell!r}, not a number; write pixels (e.g. 412.5) or leave u and v empty"
        ) from None
    if not math.isfinite(value):
        raise CorrectionsError(f"{source}:{line}: {axis} is {cell}; pixels must be finite numbers")
    return value


def _parse_row(source: str, line: int, cells: list[str]) -> Correction:
    if len(cells) != len(HEADER):
        raise CorrectionsError(
            f"{source}:{line}: {len(cells)} cells; each row must be camera,frame,target,u,v"
        )
    camera, frame_text, target, u_text, v_text = (cell.strip() for cell in cells)
    if not camera:
        raise CorrectionsError(f"{source}:{line}: empty camera; write the video's file stem or its position")
    if not target:
        raise CorrectionsError(f"{source}:{line}: empty target; write the target's name")
    for what, cell in (("camera", camera), ("target", target)):
        if not cell.isprintable():
            raise CorrectionsError(
                f"{source}:{line}: {what} {cell!r} holds an unprintable character; "
                "write the name in letters, digits and punctuation"
            )
    try:
        frame = int(frame_text)
    except ValueError:
        raise CorrectionsError(
            f"{source}:{line}: frame is {frame_text!r}, not an integer; write the frame index (from 0)"
        ) from None
    if frame < 0:
        raise CorrectionsError(f"{source}:{line}: frame is {frame}; frames are numbered from 0")
    if bool(u_text) != bool(v_text):
        raise CorrectionsError(
            f"{source}:{line}: only one of u, v is given; give both to place the target or neither to hide it"
        )
    uv = None
    if u_text:
        uv = (_coordinate(source, line, "u", u_text), _coordinate(source, line, "v", v_text))
    return Correction(line=line, camera=camera, frame=frame, target=target, uv=uv)


def parse_corrections(
    text: str, source: str = "<corrections>", camera_names: Sequence[str] | None = None
) -> Corrections:
    """Parse and validate the text of a corrections file.

    Parameters
    ----------
    text : str
        The file's content.
    source : str
        Its name, for messages.
    camera_names : sequence of str, optional
        The trial's cameras in command-line order; when given, rows naming
        another camera are rejected (see :meth:`Corrections.check_cameras`).

    Returns
    -------
    Corrections

    Raises
    ------
    CorrectionsError
        Wrong header, wrong number of cells, empty camera or target,
        non-integer or negative frame, only one of ``u``/``v``, non-numeric
        or non-finite pixel, a repeated camera/frame/target, an unknown
        camera.
    """
    records = [(number, row) for number, row in enumerate(csv.reader(text.splitlines()), start=1)]
    records = [(n, row) for n, row in records if row and "".join(row).strip() and not row[0].lstrip().startswith("#")]
    if not records:
        raise CorrectionsError(f"{source}:1: the file is empty; its first line must be {','.join(HEADER)}")
    header_line, header = records[0]
    if tuple(cell.strip().lower() for cell in header) != HEADER:
        raise CorrectionsError(
            f"{source}:{header_line}: header is {','.join(header)!r}; it must be {','.join(HEADER)}"
        )
    rows = []
    first: dict[tuple[str, int, str], int] = {}
    for number, cells in records[1:]:
        row = _parse_row(source, number, cells)
        key = (row.camera, row.frame, row.target)
        if key in first:
            raise CorrectionsError(
                f"{source}:{number}: camera {row.camera}, frame {row.frame}, target {row.target} "
                f"is already set on line {first[key]}; keep one row"
            )
        first[key] = number
        rows.append(row)
    corrections = Corrections(
        source=source, rows=tuple(rows), digest=hashlib.sha256(text.encode("utf-8")).hexdigest()
    )
    if camera_names is not None:
        corrections.check_cameras(camera_names)
    return corrections


def read_corrections(
    path: str | os.PathLike[str], camera_names: Sequence[str] | None = None
) -> Corrections:
    """Read and validate a corrections file (see :func:`parse_corrections`).

    Raises
    ------
    CorrectionsError
        Also when the file cannot be read.
    """
    text = read_user_text(path, what="corrections file", option="--corrections",
                          expected="a CSV camera,frame,target,u,v", error=CorrectionsError)
    return parse_corrections(text, source=str(path), camera_names=camera_names)
