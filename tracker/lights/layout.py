"""The timing-light panel's layout and which lamps an exposure lights (SPEC.md §1).

Owns the geometry both the reader (:mod:`tracker.lights`) and the renderer
(:mod:`tracker.render.panel`) need: the board and lamp positions in board
units (mm), the board-to-image homography of four corners, and the exact lit
fraction of every lamp over an exposure. Pure functions, no pixels.

A flat dark board, ``BOARD_WIDTH`` × ``BOARD_HEIGHT`` board units (mm), seen
from the front. Lamp ``(row, col)`` is centred at
``(LAMP_MARGIN + col * LAMP_PITCH, LAMP_MARGIN + row * LAMP_PITCH)`` with ``x``
to the right and ``y`` down the board, radius ``LAMP_RADIUS``. Rows are the
digits 0–9 top to bottom; columns are seconds, tenths, hundredths and
thousandths left to right (``COLUMN_SCALES`` = 1, 10, 100, 1000: a column's
digit at clock time ``t`` is ``floor(t * scale) mod 10``).
"""

from __future__ import annotations

import cv2
import numpy as np

from tracker.errors import InputError

__all__ = [
    "BOARD_WIDTH",
    "BOARD_HEIGHT",
    "LAMP_PITCH",
    "LAMP_RADIUS",
    "LAMP_MARGIN",
    "N_ROWS",
    "N_COLUMNS",
    "COLUMN_SCALES",
    "board_corners",
    "lamp_centres_board",
    "board_to_image",
    "apply_homography",
    "lamp_fractions",
    "own_lamp_fractions",
]

N_ROWS = 10
"""Rows of lamps: the digits 0–9, top to bottom."""
N_COLUMNS = 4
"""Columns of lamps: seconds, tenths, hundredths, thousandths, left to right."""
COLUMN_SCALES = np.array([1.0, 10.0, 100.0, 1000.0])
"""Per column, the factor ``s`` such that the column's digit is ``floor(s t) mod 10``."""

LAMP_PITCH = 30.0
"""Centre-to-centre distance of neighbouring lamps, board units (mm)."""
LAMP_RADIUS = 10.0
"""Lamp radius, board units (mm)."""
LAMP_MARGIN = 30.0
"""Distance from a board edge to the centre of the nearest lamp, board units."""
BOARD_WIDTH = 2 * LAMP_MARGIN + (N_COLUMNS - 1) * LAMP_PITCH
"""Board width (along the columns' direction), board units: 150."""
BOARD_HEIGHT = 2 * LAMP_MARGIN + (N_ROWS - 1) * LAMP_PITCH
"""Board height (along the rows' direction), board units: 330."""


def board_corners() -> np.ndarray:
    """The board's corners in board units.

    Returns
    -------
    ndarray of shape (4, 2)
        ``(x, y)`` of the top-left, top-right, bottom-right and bottom-left
        corners, board units (mm).
    """
    return np.array(
        [[0.0, 0.0], [BOARD_WIDTH, 0.0], [BOARD_WIDTH, BOARD_HEIGHT], [0.0, BOARD_HEIGHT]]
    )


def lamp_centres_board() -> np.ndarray:
    """Lamp centres in board units.

    Returns
    -------
    ndarray of shape (10, 4, 2)
        ``(x, y)`` of lamp ``[digit, column]``, board units (mm).
    """
    rows, cols = np.meshgrid(np.arange(N_ROWS), np.arange(N_COLUMNS), indexing="ij")
    return np.stack(
        [LAMP_MARGIN + cols * LAMP_PITCH, LAMP_MARGIN + rows * LAMP_PITCH], axis=-1
    ).astype(float)


def board_to_image(corners: np.ndarray) -> np.ndarray:
    """Homography from board units to image pixels.

    Parameters
    ----------
    corners : array_like of shape (4, 2)
        The board's top-left, top-right, bottom-right and bottom-left corners
        in the image, pixels (SPEC.md §2 convention).

    Returns
    -------
    ndarray of shape (3, 3)
        ``H`` with ``[u, v, 1] ~ H @ [x, y, 1]`` for board point ``(x, y)``.

    Raises
    ------
    InputError
        If ``corners`` is not (4, 2) finite or is degenerate.
    """
    corners = np.asarray(corners, dtype=float)
    if corners.shape != (4, 2) or not np.all(np.isfinite(corners)):
        raise InputError(
            f"panel corners must be a finite (4, 2) array [TL, TR, BR, BL] in pixels, "
            f"got shape {corners.shape}; pass the board's four image corners"
        )
    homography = cv2.getPerspectiveTransform(
        board_corners().astype(np.float32), corners.astype(np.float32)
    )
    if not np.all(np.isfinite(homography)) or abs(np.linalg.det(homography)) < 1e-12:
        raise InputError(
            f"panel corners {corners.tolist()} are degenerate (three in a line); "
            "pass the board's four image corners in the order TL, TR, BR, BL"
        )
    return homography


def apply_homography(homography: np.ndarray, points) -> np.ndarray:
    """Map points through a homography.

    Parameters
    ----------
    homography : ndarray of shape (3, 3)
        ``[u, v, 1] ~ H @ [x, y, 1]``.
    points : array_like of shape (..., 2)
        Points ``(x, y)``.

    Returns
    -------
    ndarray of shape (..., 2)
        The mapped points ``(u, v)``.
    """
    points = np.asarray(points, dtype=float)
    h = points @ homography[:, :2].T + homography[:, 2]
    return h[..., :2] / h[..., 2:3]


def lamp_fractions(t_start, t_end) -> np.ndarray:
    """Exact fraction of each exposure during which each lamp is lit.

    The lamp of digit ``d`` in the column of scale ``s`` is lit on the clock
    intervals ``[(10 n + d) / s, (10 n + d + 1) / s)`` for every integer ``n``.
    Its lit time up to clock time ``t`` is ``G_d(t) = (n + clip(r - d, 0, 1)) / s``
    with ``n = floor(s t / 10)`` and ``r = s t - 10 n``, so the lit time within
    ``[t_start, t_end]`` is ``G_d(t_end) - G_d(t_start)`` — exact through
    straddles, carries and the 10 s wrap, with no sampling.

    Parameters
    ----------
    t_start, t_end : float or array_like of shape (F,)
        Start and end of each exposure, seconds on the clock;
        ``t_end >= t_start``. A zero-length exposure gives the instantaneous
        state (1 for the lit lamp of each column, 0 elsewhere); so does any
        column whose digit period is over 1e9 times the exposure.

    Returns
    -------
    ndarray of shape (10, 4) for scalar input, (F, 10, 4) for arrays
        Fraction in [0, 1]; rows are digits 0–9, columns seconds, tenths,
        hundredths, thousandths. Each column sums to 1.

    Raises
    ------
    InputError
        If the times are not finite or an exposure ends before it starts.
    """
    t0 = np.asarray(t_start, dtype=float)
    t1 = np.asarray(t_end, dtype=float)
    scalar = t0.ndim == 0 and t1.ndim == 0
    t0, t1 = np.broadcast_arrays(np.atleast_1d(t0), np.atleast_1d(t1))
    if not (np.all(np.isfinite(t0)) and np.all(np.isfinite(t1))):
        raise InputError("lamp_fractions: exposure times must be finite seconds")
    if np.any(t1 < t0):
        first = int(np.argmax(t1 < t0))
        raise InputError(
            f"lamp_fractions: exposure {first} ends ({t1[first]}) before it starts "
            f"({t0[first]}); pass t_end >= t_start"
        )
    digits = np.arange(N_ROWS, dtype=float)[:, None]  # (10, 1)
    scales = COLUMN_SCALES[None, :]  # (1, 4)

    def lit_time(t):
        # Lit time of every lamp from clock 0 to t, in units of 1/scale: (F, 10, 4).
        st = t[:, None, None] * scales
        n = np.floor(st / 10.0)
        rem = st - 10.0 * n
        return n + np.clip(rem - digits, 0.0, 1.0)

    duration = (t1 - t0)[:, None, None] * scales  # exposure in units of 1/scale
    with np.errstate(divide="ignore", invalid="ignore"):
        fractions = (lit_time(t1) - lit_time(t0)) / duration
    # Exposures far shorter than a column's digit period (below 1e-9 of it,
    # where rounding of t * scale dominates) show that column's instantaneous
    # state at mid-exposure.
    mid = 0.5 * (t0 + t1)[:, None, None] * scales
    instant = np.mod(np.floor(mid), 10.0) == digits
    fractions = np.where(duration > 1e-9, fractions, instant.astype(float))
    fractions = np.clip(fractions, 0.0, 1.0)
    # Each column sums to 1 analytically; remove the rounding residue.
    fractions = fractions / fractions.sum(axis=1, keepdims=True)
    return fractions[0] if scalar else fractions


def own_lamp_fractions(t_start, t_end) -> np.ndarray:
    """Exact lit fraction of each lamp over its own exposure (a rolling shutter's rows).

    In a rolling-shutter frame each lamp is exposed when its image rows are,
    so every lamp has its own window. Lamp ``(d, c)`` over window
    ``[t_start[..., d, c], t_end[..., d, c]]``, with the lit time of
    :func:`lamp_fractions`. A column's fractions then sum to 1 only where
    its lamps share a window.

    Parameters
    ----------
    t_start, t_end : array_like of shape (..., 10, 4)
        Each lamp's exposure, seconds on the clock; ``t_end > t_start``.

    Returns
    -------
    ndarray of shape (..., 10, 4)
        Fraction in [0, 1].

    Raises
    ------
    InputError
        If the times are not finite or a window is empty or reversed.
    """
    t0, t1 = np.broadcast_arrays(np.asarray(t_start, dtype=float), np.asarray(t_end, dtype=float))
    if t0.shape[-2:] != (N_ROWS, N_COLUMNS):
        raise InputError(f"own_lamp_fractions: windows must end in shape (10, 4), got {t0.shape}")
    if not (np.all(np.isfinite(t0)) and np.all(np.isfinite(t1))) or np.any(t1 <= t0):
        raise InputError("own_lamp_fractions: each lamp's exposure must be finite seconds with t_end > t_start")
    digits = np.arange(N_ROWS, dtype=float)[:, None]
    scales = COLUMN_SCALES[None, :]

    def lit_time(t):
        st = t * scales
        n = np.floor(st / 10.0)
        return n + np.clip(st - 10.0 * n - digits, 0.0, 1.0)

    return np.clip((lit_time(t1) - lit_time(t0)) / ((t1 - t0) * scales), 0.0, 1.0)
