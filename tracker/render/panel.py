"""The timing-light panel: its layout, which lamps an exposure lights, drawing it.

Shared by the renderer (which draws the panel into every frame) and the reader
(:mod:`tracker.lights`, which needs the same layout to find and sample it).

Layout (SPEC.md §1)
-------------------
A flat dark board, ``BOARD_WIDTH`` × ``BOARD_HEIGHT`` board units (mm), seen
from the front. Lamp ``(row, col)`` is centred at
``(LAMP_MARGIN + col * LAMP_PITCH, LAMP_MARGIN + row * LAMP_PITCH)`` with ``x``
to the right and ``y`` down the board, radius ``LAMP_RADIUS``. Rows are the
digits 0–9 top to bottom; columns are seconds, tenths, hundredths and
thousandths left to right (``COLUMN_SCALES`` = 1, 10, 100, 1000: a column's
digit at clock time ``t`` is ``floor(t * scale) mod 10``).

Brightness model
----------------
Within one exposure ``[t_start, t_end]`` a lamp's image level is
``UNLIT_LEVEL + f * (LIT_LEVEL - UNLIT_LEVEL)`` where ``f`` is the fraction of
the exposure during which it was lit (:func:`lamp_fractions`). ``LIT_LEVEL``
is above 255 on purpose: a fully lit lamp saturates once the renderer clips to
8 bits, as real lamps do, while the partly lit thousandths lamps of a normal
exposure (``f`` ≤ 1 ms / exposure) stay in the linear range.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterator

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
    "BOARD_LEVEL",
    "UNLIT_LEVEL",
    "LIT_LEVEL",
    "board_corners",
    "lamp_centres_board",
    "board_to_image",
    "lamp_fractions",
    "lamp_levels",
    "draw_panel",
    "panel_frames",
]

logger = logging.getLogger(__name__)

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

BOARD_LEVEL = 25.0
"""Grey level of the dark board."""
UNLIT_LEVEL = 70.0
"""Grey level of an unlit lamp: a dim disc, brighter than the board."""
LIT_LEVEL = 330.0
"""Grey level of a lamp lit for the whole exposure, before clipping (saturates)."""

_SUPERSAMPLE = 4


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


def lamp_levels(fractions: np.ndarray, gain: np.ndarray | None = None) -> np.ndarray:
    """Unclipped grey level of each lamp for given lit fractions.

    Parameters
    ----------
    fractions : ndarray of shape (..., 10, 4)
        Lit fraction of the exposure per lamp (:func:`lamp_fractions`).
    gain : ndarray of shape (10, 4), optional
        Relative brightness of each lamp (1 = nominal); scales both the unlit
        and the lit level.

    Returns
    -------
    ndarray of shape (..., 10, 4)
        Grey levels (0–255 scale, may exceed 255 where lit: saturation).
    """
    levels = UNLIT_LEVEL + np.asarray(fractions, dtype=float) * (LIT_LEVEL - UNLIT_LEVEL)
    if gain is not None:
        levels = levels * np.asarray(gain, dtype=float)
    return levels


def draw_panel(
    image: np.ndarray,
    corners,
    t_start: float,
    t_end: float,
    *,
    rng: np.random.Generator | None = None,
    gain: np.ndarray | None = None,
    grain: float = 2.0,
) -> None:
    """Draw the panel, as exposed over ``[t_start, t_end]``, into an image in place.

    Every pixel inside the board's bounding box is supersampled 4 × 4: each
    sample is mapped to board units through the inverse homography and falls
    on the board, in a lamp's disc, or off the board. The pixel becomes the
    coverage-weighted mix of the board level and the lamp's level
    (:func:`lamp_levels`), blended with what was there by the fraction of it on
    the board — anti-aliased edges in perspective, lamps as exact discs on the
    board. The geometry is cached per board pose, so drawing a static panel in
    every frame costs well under a millisecond. Nothing is clipped here: the
    renderer adds noise and clips to 8 bits afterwards (lit lamps saturate then).

    Parameters
    ----------
    image : ndarray of shape (H, W), float32
        Grey image, levels 0–255; modified in place.
    corners : array_like of shape (4, 2)
        The board's top-left, top-right, bottom-right and bottom-left corners
        in the image, pixels.
    t_start, t_end : float
        The exposure, seconds on the clock (``t_end >= t_start``).
    rng : numpy.random.Generator, optional
        If given, the board gets a faint grain (Gaussian, σ = ``grain`` grey
        levels per pixel) drawn from it.
    gain : ndarray of shape (10, 4), optional
        Relative brightness per lamp (lamps are never quite alike); default 1.
    grain : float
        Standard deviation of the board grain, grey levels (used with ``rng``).

    Raises
    ------
    InputError
        If ``image`` is not a 2-D float array or the corners are invalid.
    """
    if image.ndim != 2 or not np.issubdtype(image.dtype, np.floating):
        raise InputError(
            f"draw_panel needs a float (H, W) grey image, got {image.dtype} of shape "
            f"{image.shape}; convert with image.astype(np.float32)"
        )
    corners = np.asarray(corners, dtype=float)
    footprint = _footprint(tuple(corners.ravel().tolist()), image.shape)
    if footprint is None:
        logger.debug("draw_panel: board %s lies outside the image", corners.tolist())
        return
    window, coverage, lamp_index, lamp_cover = footprint
    levels = lamp_levels(lamp_fractions(t_start, t_end), gain).ravel()  # (40,)
    value = (coverage - lamp_cover) * BOARD_LEVEL + lamp_cover * levels[lamp_index]
    if rng is not None and grain > 0:
        value = value + coverage * rng.normal(0.0, grain, size=value.shape)
    patch = image[window]
    patch[...] = (1.0 - coverage) * patch + value


@functools.lru_cache(maxsize=16)
def _footprint(corners_flat: tuple, shape: tuple):
    """Where the board and its lamps fall in the image, for one board pose.

    The geometry of a static panel is the same in every frame, so it is
    computed once per pose (cached) and each frame only mixes levels.

    Parameters
    ----------
    corners_flat : tuple of 8 floats
        The board's image corners TL, TR, BR, BL, flattened, pixels.
    shape : tuple (H, W)
        Image shape.

    Returns
    -------
    tuple or None
        ``(window, coverage, lamp_index, lamp_cover)``: the ``(slice, slice)``
        of the board's bounding box; per pixel of it the fraction covered by
        the board ``(h, w)``, the flat index ``digit * 4 + column`` of the lamp
        nearest to the pixel ``(h, w)`` int, and the fraction covered by that
        lamp's disc ``(h, w)``. None if the board is outside the image.
    """
    corners = np.asarray(corners_flat, dtype=float).reshape(4, 2)
    homography = board_to_image(corners)
    height, width = shape
    u_lo = max(int(np.floor(corners[:, 0].min())) - 1, 0)
    u_hi = min(int(np.ceil(corners[:, 0].max())) + 2, width)
    v_lo = max(int(np.floor(corners[:, 1].min())) - 1, 0)
    v_hi = min(int(np.ceil(corners[:, 1].max())) + 2, height)
    if u_lo >= u_hi or v_lo >= v_hi:
        return None
    offsets = (np.arange(_SUPERSAMPLE) + 0.5) / _SUPERSAMPLE - 0.5
    us = (np.arange(u_lo, u_hi)[:, None] + offsets[None, :]).ravel()
    vs = (np.arange(v_lo, v_hi)[:, None] + offsets[None, :]).ravel()
    uu, vv = np.meshgrid(us, vs)  # (h * 4, w * 4) samples
    inverse = np.linalg.inv(homography)
    den = inverse[2, 0] * uu + inverse[2, 1] * vv + inverse[2, 2]
    x = (inverse[0, 0] * uu + inverse[0, 1] * vv + inverse[0, 2]) / den
    y = (inverse[1, 0] * uu + inverse[1, 1] * vv + inverse[1, 2]) / den
    on_board = (x >= 0) & (x < BOARD_WIDTH) & (y >= 0) & (y < BOARD_HEIGHT) & (den > 0)
    shape4 = (v_hi - v_lo, _SUPERSAMPLE, u_hi - u_lo, _SUPERSAMPLE)
    # The lamp nearest to each pixel centre (lamps are 10 mm apart, so a pixel
    # of the board overlaps at most one disc unless the panel is a few pixels).
    x_c = x.reshape(shape4).mean(axis=(1, 3))
    y_c = y.reshape(shape4).mean(axis=(1, 3))
    col_c = np.clip(np.rint((x_c - LAMP_MARGIN) / LAMP_PITCH), 0, N_COLUMNS - 1).astype(int)
    row_c = np.clip(np.rint((y_c - LAMP_MARGIN) / LAMP_PITCH), 0, N_ROWS - 1).astype(int)
    lamp_index = row_c * N_COLUMNS + col_c
    col = np.repeat(np.repeat(col_c, _SUPERSAMPLE, axis=0), _SUPERSAMPLE, axis=1)
    row = np.repeat(np.repeat(row_c, _SUPERSAMPLE, axis=0), _SUPERSAMPLE, axis=1)
    dx = x - (LAMP_MARGIN + col * LAMP_PITCH)
    dy = y - (LAMP_MARGIN + row * LAMP_PITCH)
    in_lamp = on_board & (dx * dx + dy * dy < LAMP_RADIUS**2)
    coverage = on_board.reshape(shape4).mean(axis=(1, 3)).astype(np.float32)
    lamp_cover = in_lamp.reshape(shape4).mean(axis=(1, 3)).astype(np.float32)
    window = (slice(v_lo, v_hi), slice(u_lo, u_hi))
    for array in (coverage, lamp_index, lamp_cover):
        array.flags.writeable = False
    return window, coverage, lamp_index, lamp_cover


def panel_frames(
    shape: tuple[int, int],
    corners,
    t_start,
    t_end,
    *,
    noise: float = 2.0,
    background: float = 60.0,
    texture: float = 8.0,
    spots=None,
    spot_sigma: float = 2.0,
    spot_peak: float = 200.0,
    gain: np.ndarray | None = None,
    seed: int = 0,
) -> Iterator[np.ndarray]:
    """Frames of a static scene holding only the panel (and some bright spots).

    A small stand-in for the full renderer, for the timing-light tests and
    benchmarks: a textured background, optional Gaussian bright spots
    (distractors: beads, reflections), the panel drawn for each exposure,
    Gaussian noise, then rounding and clipping to 8 bits.

    Parameters
    ----------
    shape : tuple (H, W)
        Frame shape, pixels.
    corners : array_like of shape (4, 2)
        The board's image corners TL, TR, BR, BL, pixels.
    t_start, t_end : array_like of shape (F,)
        Each frame's exposure, seconds on the clock.
    noise : float
        Standard deviation of the per-frame Gaussian noise, grey levels.
    background, texture : float
        Mean background level and the standard deviation of its (static,
        smoothed) texture, grey levels.
    spots : array_like of shape (N, 2), optional
        Centres of bright distractor spots, pixels.
    spot_sigma, spot_peak : float
        Spots' Gaussian standard deviation (px) and peak (grey levels).
    gain : ndarray of shape (10, 4), optional
        Relative brightness per lamp (see :func:`draw_panel`).
    seed : int
        Seed of the random generator (texture, grain, noise).

    Yields
    ------
    ndarray of shape (H, W), uint8
        One frame per exposure.
    """
    rng = np.random.default_rng(seed)
    height, width = shape
    base = rng.normal(0.0, 1.0, (height, width)).astype(np.float32)
    base = cv2.GaussianBlur(base, (0, 0), 3.0)
    base *= texture / max(float(base.std()), 1e-6)
    base += background
    if spots is not None and len(spots):
        vv, uu = np.mgrid[0:height, 0:width].astype(np.float32)
        for u, v in np.asarray(spots, dtype=float):
            box = (np.abs(uu - u) < 5 * spot_sigma) & (np.abs(vv - v) < 5 * spot_sigma)
            base[box] += spot_peak * np.exp(
                -((uu[box] - u) ** 2 + (vv[box] - v) ** 2) / (2 * spot_sigma**2)
            )
    t_start = np.atleast_1d(np.asarray(t_start, dtype=float))
    t_end = np.atleast_1d(np.asarray(t_end, dtype=float))
    for t0, t1 in zip(t_start, t_end):
        image = base.copy()
        draw_panel(image, corners, float(t0), float(t1), rng=rng, gain=gain)
        image += rng.normal(0.0, noise, image.shape).astype(np.float32)
        yield np.clip(np.rint(image), 0, 255).astype(np.uint8)
