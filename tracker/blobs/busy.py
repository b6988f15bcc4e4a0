"""A local background that follows a step: grey openings of batches of small windows.

:mod:`tracker.blobs.measure` measures a blob against a plane fitted to a
ring around it. That fails next to anything larger than a blob that is
brighter than the blob's own surroundings — a marker on a dark shoe a few
pixels from bare skin, a bead in front of a poster's edge: the bright region
is foreground, joins the blob's own pixels, and the centroid slides onto it
(1–8 px). Such seeds are told in :mod:`tracker.blobs.apertures`
(``_apertures``: own pixels reaching the edge of their search disc, directly
or through a neighbour) and :mod:`tracker.blobs.measure` (a ring partly
foreground with no other blob near).

For those seeds, the background of each window is the largest of its grey
openings (an erosion then a dilation) by line segments at 0°, 45°, 90° and
135°, each a little longer than the blob. A blob shorter than the segments
in every direction is cut off; a region wider than a segment in some
direction — the skin's half plane, a mortar line along its length, a
plateau — keeps its level and its edge where they are, because it is a
union of such segments. The blob's signal is the image less that opening (a
top-hat), 0 on both sides of a step and the blob itself above its own
side's level. A square's opening would cut thin lines off as it cuts the
blob, leaving them in the signal.

The windows of a batch are tiled into one tall image and opened with OpenCV
(three calls per segment, whatever the number of windows): every tile is
followed by ``s`` neutral rows and columns (255 for the erosion, 0 for the
dilation), so no tile sees another, and pixels outside the frame or masked
are neutral too: each window's opening is the opening of its own valid
pixels, independent of the other windows of the batch.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

__all__ = ["open_windows"]


@functools.lru_cache(maxsize=32)
def _lines(s: int) -> tuple[np.ndarray, ...]:
    """Segments of ``2 s + 1`` pixels through the centre at 0°, 45°, 90° and 135°: cv2 kernels, cached."""
    k = 2 * s + 1
    horizontal = np.zeros((k, k), np.uint8)
    horizontal[s] = 1
    diagonal = np.eye(k, dtype=np.uint8)
    return horizontal, np.ascontiguousarray(horizontal.T), diagonal, np.ascontiguousarray(diagonal[::-1])


def open_windows(windows: np.ndarray, invalid: np.ndarray | None, s: int) -> np.ndarray:
    """Largest grey opening of every window of a batch by line segments of ``2 s + 1`` pixels.

    Parameters
    ----------
    windows : ndarray of shape (N, K, K), uint8
        Grey levels.
    invalid : ndarray of shape (N, K, K) or (K, K), bool, or None
        Pixels that are not part of the image (outside the frame, masked):
        neutral in both steps, so they neither lower the erosion nor raise
        the dilation. Their opening is 0.
    s : int
        Half length of the segments, pixels (>= 1).

    Returns
    -------
    ndarray of shape (N, K, K), uint8
        At each pixel the largest of its openings by the four segments, at
        most ``windows`` at every valid pixel.
    """
    n, k, _ = windows.shape
    if n == 0:
        return windows.copy()
    tiles = np.full((n, k + s, k + s), 255, np.uint8)  # s neutral rows and columns after each tile
    body = tiles[:, :k, :k]
    body[...] = windows
    if invalid is not None:
        invalid = np.broadcast_to(invalid, windows.shape)
        body[invalid] = 255
    column = tiles.reshape(n * (k + s), k + s)
    best = np.zeros_like(column)
    eroded = np.empty_like(column)
    for line in _lines(int(s)):
        # cv2's default border is neutral for both operations (+inf to erode, -inf to dilate).
        cv2.erode(column, line, dst=eroded)
        shaped = eroded.reshape(tiles.shape)
        shaped[:, k:] = 0
        shaped[:, :, k:] = 0
        if invalid is not None:
            shaped[:, :k, :k][invalid] = 0
        cv2.max(best, cv2.dilate(eroded, line), dst=best)
    return np.ascontiguousarray(best.reshape(tiles.shape)[:, :k, :k])
