"""Drawing the timing-light panel: its lamps' brightness and the board in perspective.

The layout (board, lamp positions, which lamps an exposure lights) is
:mod:`tracker.lights.layout`, shared with the reader; this module draws it
into the renderer's frames.

Brightness model
----------------
Within one exposure ``[t_start, t_end]`` a lamp's image level is
``UNLIT_LEVEL + f * (LIT_LEVEL - UNLIT_LEVEL)`` where ``f`` is the fraction of
the exposure during which it was lit (:func:`tracker.lights.layout.lamp_fractions`).
``LIT_LEVEL`` is above 255 on purpose: a fully lit lamp saturates once the
renderer clips to 8 bits, as real lamps do, while the partly lit thousandths
lamps of a normal exposure (``f`` ≤ 1 ms / exposure) stay in the linear range.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterator

import cv2
import numpy as np

from tracker.errors import InputError
from tracker.lights.layout import (
    BOARD_HEIGHT,
    BOARD_WIDTH,
    LAMP_MARGIN,
    LAMP_PITCH,
    LAMP_RADIUS,
    N_COLUMNS,
    N_ROWS,
    board_to_image,
    lamp_fractions,
)

__all__ = [
    "BOARD_LEVEL",
    "UNLIT_LEVEL",
    "LIT_LEVEL",
    "lamp_levels",
    "draw_panel",
    "panel_frames",
]

logger = logging.getLogger(__name__)

BOARD_LEVEL = 25.0
"""Grey level of the dark board."""
UNLIT_LEVEL = 70.0
"""Grey level of an unlit lamp: a dim disc, brighter than the board."""
LIT_LEVEL = 330.0
"""Grey level of a lamp lit for the whole exposure, before clipping (saturates)."""

_SUPERSAMPLE = 4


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
    row_delay_s: float = 0.0,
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
    row_delay_s : float
        A rolling shutter: image row ``r`` (0 = top) is exposed over
        ``[t_start, t_end] + r * row_delay_s``, so each row of a lamp shows
        the lamp lit for the fraction of that row's own exposure (s per row;
        0, the default, for a global shutter: every row over
        ``[t_start, t_end]``).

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
    if row_delay_s:
        lamp_value = _rolling_lamp_levels(window[0], lamp_index, t_start, t_end, row_delay_s, gain)
    else:
        lamp_value = lamp_levels(lamp_fractions(t_start, t_end), gain).ravel()[lamp_index]  # (40,) per pixel
    value = (coverage - lamp_cover) * BOARD_LEVEL + lamp_cover * lamp_value
    if rng is not None and grain > 0:
        value = value + coverage * rng.normal(0.0, grain, size=value.shape)
    patch = image[window]
    patch[...] = (1.0 - coverage) * patch + value


def _rolling_lamp_levels(rows: slice, lamp_index: np.ndarray, t_start: float, t_end: float,
                         row_delay_s: float, gain) -> np.ndarray:
    """Per pixel of the board's box (h, w), its lamp's level as exposed by the pixel's own row.

    Every image row of the box gets the exact fractions of its own exposure
    window (:func:`lamp_fractions` over ``[t_start, t_end] + r * row_delay_s``),
    one vectorised call for all the box's rows.
    """
    shift = np.arange(rows.start, rows.stop, dtype=float) * row_delay_s  # (h,)
    levels = lamp_levels(lamp_fractions(t_start + shift, t_end + shift), gain).reshape(len(shift), -1)  # (h, 40)
    return np.take_along_axis(levels, lamp_index, axis=1)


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
    readout_s: float = 0.0,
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
        Each frame's exposure, seconds on the clock (of the middle image
        row, ``(H - 1) / 2``, for a rolling shutter).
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
    readout_s : float
        Rolling-shutter readout, s: row ``r`` is exposed ``(r - (H - 1) / 2)
        * readout_s / H`` after the given exposure (0: a global shutter).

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
    row_delay = readout_s / height
    shift = -0.5 * (height - 1) * row_delay  # row 0's exposure relative to the middle row's
    for t0, t1 in zip(t_start, t_end):
        image = base.copy()
        if readout_s:
            draw_panel(image, corners, float(t0) + shift, float(t1) + shift, rng=rng, gain=gain,
                       row_delay_s=row_delay)
        else:
            draw_panel(image, corners, float(t0), float(t1), rng=rng, gain=gain)
        image += rng.normal(0.0, noise, image.shape).astype(np.float32)
        yield np.clip(np.rint(image), 0, 255).astype(np.uint8)
