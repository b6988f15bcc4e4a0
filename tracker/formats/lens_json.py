"""``LENS.json``: one camera's lens as ``cine3d lens`` measured it, readable by a person.

Layout::

    {
      "format": "cine3d-lens", "version": 1,
      "video": "lens.mkv", "board": "checker:9x7:25",
      "model": "pinhole",
      "image_size": [1280, 1024],
      "camera_matrix": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
      "distortion": {"k1": -0.25, "k2": 0.08, "p1": 0.0, "p2": 0.0, "k3": 0.0},
      "rms_px": 0.11,
      "frames_searched": 120, "frames_found": 97,
      "frames_used": [0, 12, 25, ...]
    }

``model`` is ``pinhole`` (terms ``k1, k2, p1, p2, k3``) or ``fisheye``
(``k1, k2, k3, k4``), OpenCV's models (:mod:`solver.board_lens`); pixels
follow SPEC §2. Reading needs ``format``, ``version``, ``model``,
``image_size``, ``camera_matrix`` and every term of the model; the rest is
a record. Floats are written with Python's shortest round-trip repr.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass

import numpy as np

from solver.board_lens import MODEL_TERMS, BoardLens
from tracker.errors import ConfigError, InputError
from tracker.formats.atomic import atomic_write_text
from tracker.formats.text import read_user_text

__all__ = ["LensFile", "lens_to_json", "lens_from_json", "lens_from_record", "lens_record", "write_lens_json",
           "read_lens_json"]

_NUMBER_LIST = re.compile(r"\[[\s\d.eE+\-,]*\]")

FORMAT = "cine3d-lens"
VERSION = 1


@dataclass(frozen=True)
class LensFile:
    """A ``LENS.json``'s content.

    Attributes
    ----------
    lens : BoardLens
    rms_px : float
        The fit's reprojection RMS, px (NaN when the file has none).
    board : str
        The ``--board`` text ("" when the file has none).
    video : str
    frames_used : tuple of int
    frames_searched, frames_found : int
    source : str
        Where it was read from.
    """

    lens: BoardLens
    rms_px: float = float("nan")
    board: str = ""
    video: str = ""
    frames_used: tuple[int, ...] = ()
    frames_searched: int = 0
    frames_found: int = 0
    source: str = "LENS.json"


def lens_record(lens: BoardLens) -> dict:
    """``model``, ``image_size``, ``camera_matrix``, ``distortion`` of ``lens`` (inverse of :func:`lens_from_record`)."""
    return {"model": lens.model, "image_size": list(lens.image_size), "camera_matrix": lens.camera_matrix.tolist(),
            "distortion": lens.named_terms}


def lens_to_json(record: LensFile) -> str:
    """The JSON text of ``record`` (module notes)."""
    document = {
        "format": FORMAT,
        "version": VERSION,
        "video": record.video,
        "board": record.board,
        **lens_record(record.lens),
        "rms_px": round(float(record.rms_px), 4) if np.isfinite(record.rms_px) else None,
        "frames_searched": int(record.frames_searched),
        "frames_found": int(record.frames_found),
        "frames_used": [int(f) for f in record.frames_used],
    }
    # Lists of numbers on one line each: a person reads the matrix by rows.
    return _NUMBER_LIST.sub(lambda m: re.sub(r"\s+", " ", m.group(0)).replace("[ ", "[").replace(" ]", "]"),
                            json.dumps(document, indent=2)) + "\n"


def _field(document: dict, key: str, source: str):
    if key not in document:
        raise ConfigError(f"{source}: no {key!r}; write the file with cine3d lens")
    return document[key]


def _number(value, what: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ConfigError(f"{source}: {what} must be a finite number, got {value!r}; write the file with cine3d lens")
    return float(value)


def lens_from_record(document: dict, source: str) -> BoardLens:
    """The :class:`BoardLens` of a mapping with ``model``, ``image_size``, ``camera_matrix``, ``distortion``.

    Raises
    ------
    ConfigError
        A missing or mistyped entry, named with ``source``.
    """
    model = _field(document, "model", source)
    if model not in MODEL_TERMS:
        raise ConfigError(f"{source}: model {model!r}; give one of {', '.join(MODEL_TERMS)}")
    size = _field(document, "image_size", source)
    matrix = _field(document, "camera_matrix", source)
    terms = _field(document, "distortion", source)
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(s, int) and s > 0 for s in size)):
        raise ConfigError(f"{source}: image_size must be [width, height] in px, got {size!r}")
    if not (isinstance(matrix, list) and len(matrix) == 3 and all(isinstance(r, list) and len(r) == 3 for r in matrix)):
        raise ConfigError(f"{source}: camera_matrix must be 3 rows of 3 numbers")
    if not isinstance(terms, dict) or set(terms) != set(MODEL_TERMS[model]):
        raise ConfigError(f"{source}: distortion must give {', '.join(MODEL_TERMS[model])} (the {model} model)")
    k = np.array([[_number(v, "camera_matrix", source) for v in row] for row in matrix])
    values = [_number(terms[t], f"distortion {t}", source) for t in MODEL_TERMS[model]]
    try:
        return BoardLens.from_opencv(model, tuple(size), k, values)
    except InputError as err:
        raise ConfigError(f"{source}: {err}") from None


def lens_from_json(text: str, source: str = "LENS.json") -> LensFile:
    """Read a ``LENS.json``'s text.

    Raises
    ------
    ConfigError
        Not JSON, another format or version, a missing or mistyped entry (named).
    """
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{source}:{err.lineno}: not valid JSON ({err.msg}); "
                          "write the file with cine3d lens") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise ConfigError(f"{source}: not a cine3d lens file (no \"format\": \"{FORMAT}\"); write it with cine3d lens")
    if document.get("version") != VERSION:
        raise ConfigError(f"{source}: lens file version {document.get('version')!r}, this cine3d reads {VERSION}")
    lens = lens_from_record(document, source)
    rms = document.get("rms_px")
    return LensFile(lens=lens, rms_px=float("nan") if rms is None else _number(rms, "rms_px", source),
                    board=str(document.get("board", "")), video=str(document.get("video", "")),
                    frames_used=tuple(int(f) for f in document.get("frames_used") or ()),
                    frames_searched=int(document.get("frames_searched", 0)),
                    frames_found=int(document.get("frames_found", 0)), source=source)


def write_lens_json(path: str | os.PathLike[str], record: LensFile) -> None:
    """Write ``LENS.json`` whole or not at all."""
    atomic_write_text(path, lens_to_json(record))


def read_lens_json(path: str | os.PathLike[str]) -> LensFile:
    """Read ``LENS.json`` (see :func:`lens_from_json`)."""
    text = read_user_text(path, what="lens file", option="--lens", expected="a LENS.json written by cine3d lens",
                          error=ConfigError)
    return lens_from_json(text, source=str(path))
