"""Cameras with a lens measured on a board (``process --lens CAMERA=LENS.json``): the stage's part.

The lens files are read and checked before any work by
:mod:`tracker.pipeline.lens`. Such a camera's control points are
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
from typing import Sequence

from solver.board_lens import BoardLensFit, calibrate_through_lens
from tracker.errors import CalibrationError
from tracker.formats.lens_json import LensFile, lens_record

__all__ = ["calibrate_with_lens", "board_lens_figures", "lens_manifest", "ideal_identifications"]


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
