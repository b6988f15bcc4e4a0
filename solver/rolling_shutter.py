"""The time of an image row in a rolling-shutter frame.

Owns :func:`row_time_offset_s`: how much later than the frame's stated time
a point at image row ``v`` was exposed. A rolling-shutter camera starts row
``r`` (0 = top) ``r * readout_s / H`` after row 0, ``H`` being the image
height and ``readout_s`` the time from the start of row 0's exposure to the
start of row ``H``'s (one row past the last). A frame's stated time is that
of its reference row, the middle row ``(H - 1) / 2`` (SPEC.md §2), so a
point at row ``v`` of frame ``i`` is at ``time[i] + row_time_offset_s(v,
readout_s, H)``. A global-shutter camera has ``readout_s = 0``: every row at
the frame's time. Rows follow SPEC.md §2 (``v`` down, the centre of the top
row at ``v = 0``); ``v`` may be fractional (a blob's centroid).
"""

from __future__ import annotations

import numpy as np

__all__ = ["reference_row", "row_time_offset_s"]


def reference_row(height: int) -> float:
    """The image row whose time a rolling-shutter frame's time states: ``(H - 1) / 2``.

    Parameters
    ----------
    height : int
        Image height ``H``, pixels.

    Returns
    -------
    float
        Row coordinate ``v`` of the reference row, px.
    """
    return (height - 1) / 2.0


def row_time_offset_s(v, readout_s: float, height: int | None):
    """Seconds by which image row ``v`` is exposed after the frame's reference row.

    Parameters
    ----------
    v : float or array_like
        Image row coordinate(s), px (SPEC.md §2; fractional allowed, NaN
        passes through).
    readout_s : float
        The camera's readout: start of row 0's exposure to start of row
        ``H``'s, s; 0 for a global shutter.
    height : int or None
        Image height ``H``, px. May be None only when ``readout_s`` is 0.

    Returns
    -------
    float or ndarray
        ``(v - (H - 1) / 2) * readout_s / H``, s, the shape of ``v``
        (negative above the middle row). Zero (NaN where ``v`` is NaN) for a
        global shutter.

    Raises
    ------
    ValueError
        ``readout_s`` is not 0 and ``height`` is None or not positive.
    """
    v = np.asarray(v, dtype=float)
    if readout_s == 0.0:
        out = v * 0.0
    else:
        if height is None or height <= 0:
            raise ValueError("a rolling-shutter row time needs the image height")
        out = (v - reference_row(height)) * (readout_s / height)
    return out if out.ndim else float(out)
