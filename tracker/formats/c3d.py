"""``points3d.c3d``: the 3D trajectories for biomechanics software.

Written through ezc3d (the maintained C3D library of pyomeca) in the
floating-point, Intel-byte-order variant of the format. Decisions:

* **Unit: millimetres.** Coordinates in a length unit (``mm``, ``cm``,
  ``m``, ``in``) are converted to mm and ``POINT:UNITS`` says ``mm``: most
  biomechanics software (Visual3D, OpenSim, Mokka, Nexus) assumes mm
  whatever the file says. Any other unit name is written as-is.
* **Rate** ``POINT:RATE`` = 1 / the time step; the times must be uniform
  (the common time base of ``points3d.csv``). The time of the first sample
  on the lights clock is kept in ``CINE3D:TIME_START`` (seconds).
* **Residuals** go into the C3D residual byte, in *pixels* (the RMS
  reprojection residual of the intersection; ``CINE3D:RESIDUAL_UNITS``
  says ``px``). The C3D stores a residual as a byte times
  ``|POINT:SCALE|``, so with the default resolution of 0.02 px they are
  rounded to 0.02 px, at least one step for a measured sample (a zero
  residual means "modelled" in C3D) and capped at 5.1 px
  (``points3d.csv`` keeps the exact value). A valid sample with an unknown
  (NaN) residual gets 0. The camera mask is left empty.
* **Missing samples** (NaN coordinates) are invalid the C3D way: residual
  word −1 and coordinates 0 on disk.

Two things ezc3d 1.7 writes differently from the C3D manual (c3d.org, "Notes
for programmers — floating-point 3D data") are put right after it has
written the file: the header's scale factor (words 7–8) must equal
``POINT:SCALE`` — ezc3d always writes −1 there, and readers that check (the
``c3d`` package) refuse the file — and the residual belongs in the *low*
byte of the fourth word, the camera mask in the high one (ezc3d swaps them
for float data, its open issue #386). So ezc3d reads back our coordinates,
labels, rate and invalid samples (as NaN) but shows residual 0 for valid
samples; readers that follow the manual (the ``c3d`` package, Mokka, Nexus)
read the residuals.
"""

from __future__ import annotations

import logging
import os
import struct
from collections.abc import Sequence

import numpy as np

from tracker.errors import InputError, OutputError
from tracker.formats.atomic import atomic_path

__all__ = ["write_points_c3d", "MM_PER_UNIT"]

logger = logging.getLogger(__name__)

MM_PER_UNIT: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
"""Length units converted to millimetres on writing."""

_HEADER_SCALE_OFFSET = 12  # bytes: words 7-8 of the 512-byte header block
_INTEL_PROCESSOR = 84  # parameter-section processor code written by ezc3d


def _time_step(times: np.ndarray) -> float:
    if times.ndim != 1 or times.shape[0] < 2:
        raise InputError(f"C3D times must have shape (T,) with T >= 2, got {times.shape}")
    if not np.all(np.isfinite(times)):
        raise InputError("C3D times contain NaN or inf; write the common time base, not raw frame times")
    steps = np.diff(times)
    step = float(np.median(steps))
    if step <= 0 or np.max(np.abs(steps - step)) > 1e-6 * max(1.0, step) + 1e-9:
        raise InputError(
            f"C3D times are not uniformly spaced (step {step:g} s, spread "
            f"{np.ptp(steps):g} s); resample onto a uniform time base (--time-step) first"
        )
    return step


def _fix_scale_and_residuals(path: os.PathLike[str] | str, scale: float, word4: np.ndarray) -> None:
    """Put the header scale and the residual words right (see module notes).

    Parameters
    ----------
    path : path-like
        A float C3D ezc3d has just written, points only, Intel byte order.
    scale : float
        ``POINT:SCALE`` (negative: float data).
    word4 : ndarray of shape (T, P)
        The fourth word of every sample: ``residual_byte`` (mask 0) for valid
        samples, −1 for invalid ones.
    """
    t, p = word4.shape
    with open(path, "r+b") as handle:
        head = handle.read(512)
        parameter_block = head[0]
        data_block = struct.unpack_from("<H", head, 16)[0]
        handle.seek((parameter_block - 1) * 512 + 3)
        processor = handle.read(1)[0]
        if processor != _INTEL_PROCESSOR:
            raise OutputError(
                f"ezc3d wrote {path} with processor code {processor}, not Intel ({_INTEL_PROCESSOR}); "
                "update ezc3d or report this"
            )
        start = (data_block - 1) * 512
        handle.seek(start)
        samples = np.frombuffer(handle.read(t * p * 16), dtype="<f4")
        if samples.shape[0] != t * p * 4:
            raise OutputError(f"ezc3d wrote a short data section in {path}; update ezc3d or report this")
        samples = samples.reshape(t, p, 4).copy()
        samples[:, :, 3] = word4
        samples[word4 < 0, :3] = 0.0  # ezc3d writes NaN; the manual says 0
        handle.seek(_HEADER_SCALE_OFFSET)
        handle.write(struct.pack("<f", scale))
        handle.seek(start)
        handle.write(samples.tobytes())


def write_points_c3d(
    path: str | os.PathLike[str],
    times,
    names: Sequence[str],
    points,
    residual=None,
    unit: str = "cm",
    *,
    residual_resolution_px: float = 0.02,
) -> None:
    """Write 3D trajectories to a C3D file, whole or not at all.

    Parameters
    ----------
    path : path-like
        Destination, normally ``points3d.c3d``.
    times : array_like of shape (T,)
        Uniform sample times, seconds on the lights clock.
    names : sequence of str, length P
        Target names, the C3D point labels.
    points : array_like of shape (T, P, 3)
        Coordinates in ``unit``; NaN where missing.
    residual : array_like of shape (T, P), optional
        RMS reprojection residual in pixels; NaN where unknown (written as
        0, C3D's "valid, modelled"). Omitted: unknown everywhere.
    unit : str
        Length unit of ``points``; see :data:`MM_PER_UNIT`.
    residual_resolution_px : float
        Pixel value of one residual step (``|POINT:SCALE|``); residuals are
        capped at 255 steps.

    Raises
    ------
    InputError
        On shapes that disagree, non-uniform times or duplicate names.
    OutputError
        If the folder cannot be written.
    """
    import ezc3d  # the C library is loaded only when a C3D is written

    times = np.asarray(times, dtype=float)
    step = _time_step(times)
    names = [str(name) for name in names]
    if len(set(names)) != len(names):
        raise InputError("C3D point labels must be unique; rename the duplicate targets")
    if any(not name for name in names):
        raise InputError("C3D point labels must not be empty; name every target")
    points = np.asarray(points, dtype=float)
    t, p = times.shape[0], len(names)
    if points.shape != (t, p, 3):
        raise InputError(f"C3D points have shape {points.shape}, expected {(t, p, 3)} (T, P, 3)")
    residual = np.full((t, p), np.nan) if residual is None else np.asarray(residual, dtype=float)
    if residual.shape != (t, p):
        raise InputError(f"C3D residuals have shape {residual.shape}, expected {(t, p)} (T, P)")
    if not residual_resolution_px > 0:
        raise InputError(f"residual_resolution_px must be > 0, got {residual_resolution_px}")

    factor = MM_PER_UNIT.get(unit)
    out_unit = "mm" if factor is not None else unit
    if factor is None:
        factor = 1.0
        logger.warning("C3D unit %r is not a known length unit; written without conversion", unit)

    missing = ~np.all(np.isfinite(points), axis=2)
    measured = np.isfinite(residual) & ~missing
    steps = np.zeros((t, p))
    steps[measured] = np.rint(residual[measured] / residual_resolution_px)
    if (steps > 255).any():
        logger.warning("%d C3D residuals above %.2f px capped (points3d.csv keeps them)",
                       int((steps > 255).sum()), 255 * residual_resolution_px)
    steps[measured] = np.clip(steps[measured], 1, 255)
    word4 = np.where(missing, -1.0, steps)

    data = np.ones((4, p, t))
    data[:3] = (points * factor).transpose(2, 1, 0)
    data[:3, missing.T] = np.nan

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [1.0 / step]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [out_unit]
    c3d["parameters"]["POINT"]["SCALE"]["value"] = [-float(residual_resolution_px)]
    c3d.add_parameter("CINE3D", "TIME_START", [float(times[0])], "seconds on the timing-light clock of frame 1")
    c3d.add_parameter("CINE3D", "RESIDUAL_UNITS", ["px"], "the residual word holds RMS reprojection pixels")
    c3d["data"]["points"] = data
    with atomic_path(path) as tmp:
        c3d.write(str(tmp))
        _fix_scale_and_residuals(tmp, -float(residual_resolution_px), word4)
    logger.info("wrote %s: %d points x %d frames at %.6g Hz", path, p, t, 1.0 / step)
