"""Lenses measured on a board: ``cine3d lens`` and ``process --lens CAMERA=LENS.json``.

``cine3d lens VIDEO --board … --out LENS.json`` (:func:`run_lens`): fit the
lens (:func:`tracker.lens.calibrate_lens`) and write LENS.json
(:mod:`tracker.formats.lens_json`), whole or not at all.

``process --lens CAMERA=LENS.json`` (repeatable): :func:`read_lenses`
reads every file before any work and refuses, in one line each, a camera
that is not in the run, a camera given twice and a lens measured on frames
of another size than the camera's video. Such a camera's control points are
identified on ideal pixels (:func:`tracker.lens.identify.identify_through_lens`,
in the camera's job), it is calibrated through its lens
(:func:`solver.board_lens.calibrate_through_lens`: its control points
undistorted to ideal pixels, the linear DLT fitted to them), and the
:class:`~solver.dlt.DLTCamera` carries the lens, so the targets' pixels are
undistorted by ``intersect`` and every reprojection (report, review page)
lands on the observed pixels. ``calibration.json`` gives such a camera the
lens record of :func:`board_lens_figures` (``"model": "board"``), and
the leave-out validation (linear DLTs, thesis section VI) runs on its ideal
pixels (:func:`ideal_identifications`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

from solver.board_lens import BoardLensFit, calibrate_through_lens
from tracker.errors import CalibrationError, ConfigError
from tracker.formats.lens_json import LensFile, lens_record, read_lens_json, write_lens_json
from tracker.lens import LensCalibration, LensOptions, calibrate_lens, parse_board

__all__ = ["run_lens", "read_lenses", "calibrate_with_lens", "board_lens_figures", "lens_manifest",
           "ideal_identifications"]


def run_lens(video: Path, board: str, model: str, out: Path) -> LensCalibration:
    """Fit one camera's lens from a board video and write ``out`` (LENS.json).

    Raises
    ------
    ConfigError
        A ``--board`` or ``--model`` that is not understood.
    VideoError, CalibrationError
        As :func:`tracker.lens.calibrate_lens`; nothing is written.
    """
    options = LensOptions(board=parse_board(board), model=model)
    found = calibrate_lens(video, options)
    write_lens_json(out, LensFile(lens=found.lens, rms_px=found.rms_px, board=found.board.spec,
                                  video=Path(video).name, frames_used=found.frames_used,
                                  frames_searched=found.frames_searched, frames_found=found.frames_found,
                                  source=str(out)))
    return found


def _split(value: str) -> tuple[str, Path]:
    camera, sep, path = value.partition("=")
    if not sep or not camera or not path:
        raise ConfigError(f"--lens {value}: give CAMERA=LENS.json (a camera's name or position, then its lens file)")
    return camera, Path(path)


def _camera_index(camera: str, names: Sequence[str], value: str) -> int:
    if camera in names:
        return names.index(camera)
    if camera.isdigit() and 1 <= int(camera) <= len(names):
        return int(camera) - 1
    raise ConfigError(f"--lens {value}: no camera {camera!r} in this run (cameras: {', '.join(names)}); "
                      "name a camera by its video's file stem or its position")


def read_lenses(values: Sequence[str] | None, names: Sequence[str],
                frame_sizes: Sequence[tuple[int, int]]) -> tuple[LensFile | None, ...]:
    """Every ``--lens CAMERA=LENS.json``, read and checked against the run (module notes).

    Parameters
    ----------
    values : sequence of str or None
        The ``--lens`` values.
    names : sequence of str
        The cameras' names.
    frame_sizes : sequence of (width, height)
        Each camera's video frame size, px.

    Returns
    -------
    tuple of LensFile or None
        Per camera, in ``names`` order (empty when no ``--lens`` was given).

    Raises
    ------
    ConfigError
        A value not ``CAMERA=FILE``, a camera not in the run or given twice, an
        unreadable or malformed lens file, a lens of another image size.
    """
    if not values:
        return ()
    lenses: list[LensFile | None] = [None] * len(names)
    for value in values:
        camera, path = _split(value)
        index = _camera_index(camera, list(names), value)
        if lenses[index] is not None:
            raise ConfigError(f"--lens {value}: camera {names[index]} has a lens already; give one per camera")
        found = read_lens_json(path)
        width, height = found.lens.image_size
        if (width, height) != tuple(frame_sizes[index]):
            raise ConfigError(
                f"--lens {value}: the lens was measured on {width}×{height} frames, {names[index]}'s video is "
                f"{frame_sizes[index][0]}×{frame_sizes[index][1]}; measure the lens at the camera's recording size")
        lenses[index] = found
    return tuple(lenses)


def calibrate_with_lens(name: str, object_points, image_points, found: LensFile) -> BoardLensFit:
    """Calibrate camera ``name`` through its lens file (module notes); errors name the camera."""
    try:
        fit = calibrate_through_lens(object_points, image_points, found.lens)
    except CalibrationError as error:
        raise CalibrationError(f"{name} (lens {found.source}): {error}") from None
    return dataclasses.replace(fit, label=found.source)


def board_lens_figures(fit: BoardLensFit) -> dict:
    """A board-lens camera's record for the report and calibration.json.

    ``model`` ``"board"``; ``board``: the lens file (``file``), its model,
    image size, camera matrix and distortion terms (as in LENS.json);
    ``rms_px_before``: the linear DLT on the observed pixels;
    ``rms_px_after``: the DLT through the lens, on the observed pixels.
    """
    return {
        "model": fit.model,
        "board": {"file": fit.label, **lens_record(fit.lens)},
        "rms_px_before": round(float(fit.rms_before_px), 4),
        "rms_px_after": round(float(fit.rms_after_px), 4),
    }


def lens_manifest(lenses: Sequence[LensFile | None]) -> dict:
    """``{"lenses": [file or None per camera]}`` for the run manifest's options; ``{}`` without lens files."""
    if not any(lenses):
        return {}
    return {"lenses": [None if found is None else found.source for found in lenses]}


def ideal_identifications(calibrated, lenses: Sequence[LensFile | None]) -> list:
    """Every camera's identification, a lens file's camera's control points undistorted to ideal pixels.

    The leave-out validation fits linear DLTs to the control points, which
    hold on ideal pixels; the other cameras' are given as identified.
    """
    out = []
    for index, cal in enumerate(calibrated):
        found = lenses[index] if lenses else None
        ident = cal.identification
        out.append(ident if found is None else dataclasses.replace(ident, uv=found.lens.undistort(ident.uv)))
    return out
