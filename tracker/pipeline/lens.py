"""Lens files at the command line: ``cine3d lens`` writes one, ``process --lens`` reads them.

``cine3d lens VIDEO --board … --out LENS.json`` (:func:`run_lens`): fit the
lens (:func:`tracker.lens.calibrate_lens`) and write LENS.json
(:mod:`tracker.formats.lens_json`), whole or not at all.

``process --lens CAMERA=LENS.json`` (repeatable): :func:`read_lenses`
reads every file before any work and refuses, in one line each, a camera
that is not in the run, a camera given twice and a lens measured on frames
of another size than the camera's video. What the run does with a lens is
:mod:`tracker.stages.lenses`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from tracker.errors import ConfigError
from tracker.pipeline.camera_option import camera_index, split_camera_value
from tracker.formats.lens_json import LensFile, read_lens_json, write_lens_json
from tracker.lens import LensCalibration, LensOptions, calibrate_lens, parse_board

__all__ = ["run_lens", "read_lenses"]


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
        camera, path = split_camera_value(
            "--lens", value, "CAMERA=LENS.json (a camera's name or position, then its lens file)")
        index = camera_index("--lens", value, camera, names)
        if lenses[index] is not None:
            raise ConfigError(f"--lens {value}: camera {names[index]} has a lens already; give one per camera")
        found = read_lens_json(Path(path))
        width, height = found.lens.image_size
        if (width, height) != tuple(frame_sizes[index]):
            raise ConfigError(
                f"--lens {value}: the lens was measured on {width}×{height} frames, {names[index]}'s video is "
                f"{frame_sizes[index][0]}×{frame_sizes[index][1]}; measure the lens at the camera's recording size")
        lenses[index] = found
    return tuple(lenses)
