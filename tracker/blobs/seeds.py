"""Candidate seeds of blob detection: the foreground's local maxima that can be blobs.

A seed is a half-frame local maximum among the foreground pixels
(:func:`_seeds`) whose level above the coarse background passes a cheap
contrast pre-test; a maximum joined to a brighter one within
``max_diameter_px / 2`` by a path that never dips appreciably (noise on a
flat or saturated top) is dropped (:func:`_drop_shoulders`), so close but
separate blobs stay two. :func:`_candidates` runs both. Only the few
foreground pixels and their neighbours are read; seeds of one frame are
only ever compared with each other.
"""

from __future__ import annotations

import cv2
import numpy as np

from .pairs import _pairs_within
from .params import BlobParams
from .windows import _clamp


def _candidates(
    half: np.ndarray, above: np.ndarray, sigma: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeds of the half frames (B, h, w) that pass the cheap tests.

    ``above`` (B, h, w) uint8 is the half frames above their background at
    foreground pixels, 0 elsewhere (:func:`tracker.blobs.background._keep_foreground`); ``sigma`` (B,)
    is each frame's noise, grey levels.

    Returns
    -------
    frame : ndarray of shape (S,), int
        Each seed's frame, ascending.
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)``, row-major within a frame.
    seed_value : ndarray of shape (S,)
        Half-frame grey levels at the seeds.
    """
    frame, seeds, seed_value = _seeds(half, above)
    # The coarse background at a seed: a seed is foreground, so not saturated.
    coarse = seed_value - above[frame, seeds[:, 0], seeds[:, 1]]
    seed_sigma = sigma[frame]
    # Cheap contrast pre-test against the coarse background: most texture and
    # noise maxima stop here, before any window is gathered.
    strong = (seed_value - coarse) >= 0.5 * params.min_contrast_sigma * seed_sigma
    frame, seeds, seed_value = frame[strong], seeds[strong], seed_value[strong]
    coarse, seed_sigma = coarse[strong], seed_sigma[strong]
    # A real saddle between two blobs dips by more than the noise of the
    # lowest of a path's samples and by a tenth of the dimmer one's contrast.
    min_dip = np.maximum(2.0 * seed_sigma, 0.1 * (seed_value - coarse))
    keep = _drop_shoulders(half, frame, seeds, seed_value, params.max_diameter_px / 4, min_dip)
    return frame[keep], seeds[keep], seed_value[keep]


_NEIGHBOURS = np.array([[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]])  # row-major


_PLUS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])  # the plus-shaped 5-pixel neighbourhood


def _seeds(half: np.ndarray, foreground: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local maxima of the half frames among their foreground pixels.

    A foreground pixel is a maximum when no foreground pixel among its eight
    neighbours is brighter (background neighbours count as lower) and, so
    that a plateau gives one seed, none of the four before it in row-major
    order is as bright: the first pixel of a plateau wins. Only the (few)
    foreground pixels and their neighbours are read: no whole-image pass
    beyond one ``cv2.findNonZero`` over the stack.

    Parameters
    ----------
    half : ndarray of shape (B, h, w), uint8
        The half frames, C-contiguous.
    foreground : ndarray of shape (B, h, w), uint8
        Not 0 at foreground pixels, 0 elsewhere, C-contiguous.

    Returns
    -------
    frame : ndarray of shape (S,), int
        Each seed's frame, ascending.
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)`` of each seed, in row-major order within a frame.
    value : ndarray of shape (S,)
        Half-frame grey level (a 2 × 2 mean of the frame) at the seed.
    """
    b, h, w = half.shape
    pts = cv2.findNonZero(foreground.reshape(b * h, w))
    if pts is None:
        return np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0)
    pts = pts.reshape(-1, 2).astype(np.int64)
    frame = pts[:, 1] // h
    first_row = (frame * h)[:, None]  # of the frame in the (B·h, w) stack
    rows, cols = pts[:, 1:] - first_row, pts[:, :1]  # (F, 1)
    nr, nc = rows + _NEIGHBOURS[:, 0], cols + _NEIGHBOURS[:, 1]  # (F, 8)
    flat = (_clamp(nr, 0, h - 1) + first_row) * w + _clamp(nc, 0, w - 1)
    # A neighbour's level, 0 (below any foreground pixel, which is at least
    # level + 1 above a non-negative background) where it is background or
    # outside the frame.
    nb_val = half.ravel().take(flat) * (foreground.ravel().take(flat) > 0)
    if rows.min() == 0 or cols.min() == 0 or rows.max() == h - 1 or cols.max() == w - 1:
        nb_val *= (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
    value = half.ravel().take(pts[:, 1:] * w + cols)  # (F, 1)
    is_max = (value > nb_val[:, :4]).all(axis=1) & (value >= nb_val[:, 4:]).all(axis=1)
    return frame[is_max], np.concatenate([rows, cols], axis=1)[is_max], value[is_max, 0].astype(float)


def _drop_shoulders(
    half: np.ndarray,
    frame: np.ndarray,
    seeds: np.ndarray,
    value: np.ndarray,
    reach: float,
    min_dip: np.ndarray,
) -> np.ndarray:
    """Indices of seeds that are separate blobs, not noise maxima on a brighter blob.

    A seed (half-frame ``(row, col)`` (S, 2) in the half frame (B, h, w) of
    its ``frame`` (S,)) is dropped when a brighter seed of its frame within
    ``reach`` half-frame pixels is joined to it by a straight path whose
    level (plus-shaped 5-pixel mean of the half frame) never dips more than
    ``min_dip`` (per seed, grey levels) below both ends. Of equal seeds the
    later one is the dimmer.
    """
    pairs = _pairs_within(seeds, reach, frame)
    if pairs.size == 0:
        return np.arange(seeds.shape[0])
    i, j = pairs[:, 0], pairs[:, 1]
    i_dim = (value[i] < value[j]) | ((value[i] == value[j]) & (i > j))
    dim, bright = np.where(i_dim, i, j), np.where(i_dim, j, i)
    steps = int(np.ceil(2 * reach))
    t = np.arange(steps + 1) / steps  # 0 .. 1
    path = seeds[dim, None, :] + t[None, :, None] * (seeds[bright] - seeds[dim])[:, None, :]
    path = np.rint(path).astype(np.intp)
    # Plus-shaped 5-pixel means of the half frame along the path (noise σ/4,
    # about 4 full pixels of smoothing): a noisy flat top does not fake a dip,
    # a real gap between spots a few pixels apart survives.
    _, hh, hw = half.shape
    rows = _clamp(path[..., :1] + _PLUS[:, 0], 0, hh - 1) + (frame[dim] * hh)[:, None, None]  # (K, T, 5)
    cols = _clamp(path[..., 1:] + _PLUS[:, 1], 0, hw - 1)
    level = half.reshape(-1, hw)[rows, cols].sum(axis=2, dtype=np.float32) / np.float32(5.0)
    # A saddle is a low between the two ends.
    dip = np.minimum(level[:, 0], level[:, -1]) - level.min(axis=1)
    joined = dip < min_dip[dim]
    keep = np.ones(seeds.shape[0], bool)
    keep[dim[joined]] = False
    return np.flatnonzero(keep)
