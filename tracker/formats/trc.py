"""``points3d.trc``: the 3D trajectories for OpenSim (Motion Analysis's Track Row Column text format).

Laid out as OpenSim's ``TRCFileAdapter`` reads it (tab-separated):

1. ``PathFileType  4  (X/Y/Z)  points3d.trc`` and, after another tab, the
   axes mapping in words;
2. the eight keys ``DataRate CameraRate NumFrames NumMarkers Units
   OrigDataRate OrigDataStartFrame OrigNumFrames``, in that order;
3. their values;
4. ``Frame#  Time`` and each marker's name, over its three columns;
5. ``X1 Y1 Z1 X2 …`` under them;
6. an empty line, then one row per sample: frame number (from 1), time and
   three coordinates per marker, every row with the same number of cells.

Decisions:

* **Unit: millimetres**, converted from the structure's length unit as the
  C3D is (:data:`tracker.formats.c3d.MM_PER_UNIT`); another unit name is
  written as it is, unconverted.
* **Axes: OpenSim's, y up.** The structure frame has z up (the thesis's
  structure, and any structure set on the floor the same way), OpenSim's
  ground has y up, x forward and z to the right. The file holds
  ``X = x``, ``Y = z``, ``Z = −y`` of the structure frame: a rotation of
  −90° about x, right-handed like both frames. With the structure's x along
  the direction of progression (as in the standard trial) OpenSim's X is
  forward and its Z points to the subject's right.
* **Time** is the common time base of ``points3d.csv`` (seconds on the
  lights' clock, 6 decimals), not restarted at 0, so the three files agree
  sample for sample; ``DataRate`` is 1 / its step.
* **Missing samples** (NaN) are three empty cells, which OpenSim reads as
  NaN; a marker never reconstructed is still listed, every row empty.
* The coordinates are the intersected ones, as in the C3D (the filtered
  trajectories are in ``points3d.csv``).
"""

from __future__ import annotations

import os

import numpy as np

from tracker.errors import InputError
from tracker.formats.atomic import atomic_write_text
from tracker.formats.c3d import MM_PER_UNIT

__all__ = ["write_points_trc", "trc_text", "OPENSIM_AXES", "TRC_KEYS"]

TRC_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
            "OrigDataStartFrame", "OrigNumFrames")
"""The header keys OpenSim requires, in its order."""

OPENSIM_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""(3, 3) rotation from the structure frame (z up) to OpenSim's (y up): ``opensim = OPENSIM_AXES @ xyz``."""

_AXES_NOTE = "axes: X = x, Y = z, Z = -y of the cine3d structure frame (OpenSim: Y up)"


def _rate(times: np.ndarray) -> float:
    """Samples per second of a uniform time base (T ≥ 2)."""
    if times.ndim != 1 or times.shape[0] < 2 or not np.all(np.isfinite(times)):
        raise InputError(f"TRC times must be finite with shape (T,), T >= 2, got {times.shape}")
    step = float(np.median(np.diff(times)))
    if step <= 0:
        raise InputError("TRC times must increase; write the common time base")
    return 1.0 / step


def _cells(values: np.ndarray) -> list[str]:
    """Coordinates as text, 4 decimals, empty for NaN, never ``-0.0000``."""
    return ["" if not np.isfinite(v) else f"{v:.4f}".replace("-0.0000", "0.0000") for v in values]


def trc_text(times, names, points, unit: str = "cm", file_name: str = "points3d.trc") -> str:
    """The whole TRC file as text.

    Parameters
    ----------
    times : ndarray, shape (T,)
        Uniform sample times, s.
    names : sequence of str, length P
        Marker (target) names; no tabs or line breaks.
    points : ndarray, shape (T, P, 3)
        Coordinates in the structure frame and ``unit``; NaN where missing.
    unit : str
        The structure's length unit (converted to mm when known).
    file_name : str
        The name written on the first line.

    Returns
    -------
    str

    Raises
    ------
    InputError
        Shapes that disagree, non-uniform or too few times, a name OpenSim
        could not read back.
    """
    times = np.asarray(times, dtype=float)
    points = np.asarray(points, dtype=float)
    names = [str(n) for n in names]
    if points.shape != (times.shape[0], len(names), 3):
        raise InputError(f"TRC points must have shape (T, P, 3) = ({times.shape[0]}, {len(names)}, 3), "
                         f"got {points.shape}")
    for name in names:
        if not name or any(c in name for c in "\t\r\n"):
            raise InputError(f"target name {name!r} cannot be written to a TRC file (empty, or a tab or line "
                             "break in it); rename the target")
    rate = _rate(times)
    scale = MM_PER_UNIT.get(unit, 1.0)
    units = "mm" if unit in MM_PER_UNIT else unit
    opensim = points @ OPENSIM_AXES.T * scale  # (T, P, 3)
    n_frames, n_markers = points.shape[0], points.shape[1]
    values = (f"{rate:.6g}", f"{rate:.6g}", str(n_frames), str(n_markers), units, f"{rate:.6g}", "1", str(n_frames))
    lines = [
        "\t".join(("PathFileType", "4", "(X/Y/Z)", file_name, _AXES_NOTE)),
        "\t".join(TRC_KEYS),
        "\t".join(values),
        "\t".join(["Frame#", "Time"] + [cell for name in names for cell in (name, "", "")]),
        "\t".join(["", ""] + [f"{axis}{m + 1}" for m in range(n_markers) for axis in "XYZ"]),
        "",
    ]
    for t in range(n_frames):
        lines.append("\t".join([str(t + 1), f"{times[t]:.6f}"] + _cells(opensim[t].ravel())))
    return "\n".join(lines) + "\n"


def write_points_trc(path: str | os.PathLike[str], times, names, points, unit: str = "cm") -> None:
    """Write ``points3d.trc`` whole or not at all (see :func:`trc_text` for the arguments)."""
    atomic_write_text(path, trc_text(times, names, points, unit, file_name=os.path.basename(os.fspath(path))))
