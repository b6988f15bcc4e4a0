"""Close pairs of points within one frame, the one neighbour search of blob detection.

Shoulders, pixel ownership, aperture caps, the busy test and merging all
ask which seeds or blobs of a frame are near which: :func:`_pairs_within`
answers, by brute force for the usual few points and with a k-d tree for
many, with the same exact test deciding either way, so the answer depends
on neither the path nor the batch.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


_BRUTE_FORCE_POINTS = 256


def _pairs_within(points: np.ndarray, radius: float, frame: np.ndarray | None = None) -> np.ndarray:
    """Index pairs ``(i, j)``, ``i < j``, of points (N, 2) closer than ``radius``: (K, 2) int.

    A pair has ``du² + dv² <= radius²`` and, with ``frame`` (N,) int, both
    points in one frame. Brute force for the usual few points (a k-d tree
    costs more to build than it saves), a k-d tree beyond
    ``_BRUTE_FORCE_POINTS``; the tree only proposes pairs and the same test
    decides, so the pairs do not depend on the path (nor on the batch size).
    """
    points = np.asarray(points, float)
    if points.shape[0] > _BRUTE_FORCE_POINTS:
        if frame is not None:  # frames apart along a third axis: no candidates across frames
            tree = cKDTree(np.column_stack([points, frame * (2.0 * radius + 1.0)]))
        else:
            tree = cKDTree(points)
        i, j = tree.query_pairs(radius * (1 + 1e-9) + 1e-9, output_type="ndarray").T
        du, dv = (points[i] - points[j]).T
        close = du * du + dv * dv <= radius * radius
        if frame is not None:
            close &= frame[i] == frame[j]
        return np.stack([i[close], j[close]], axis=1)
    du = points[:, :1] - points[:, 0]
    dv = points[:, 1:] - points[:, 1]
    close = du * du + dv * dv <= radius * radius
    if frame is not None:
        close &= frame[:, None] == frame
    i, j = np.nonzero(close)
    upper = i < j
    return np.stack([i[upper], j[upper]], axis=1)


def _thin(points: np.ndarray, value: np.ndarray, radius: float, frame: np.ndarray) -> np.ndarray:
    """Indices of points (N, 2) with no brighter point of their ``frame`` (N,) within ``radius``.

    Ties: the lower index wins.
    """
    pairs = _pairs_within(points, radius, frame)
    keep = np.ones(points.shape[0], bool)
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        i_loses = (value[i] < value[j]) | ((value[i] == value[j]) & (i > j))
        loser = np.where(i_loses, i, j)
        keep[loser] = False
    return np.flatnonzero(keep)


def _near_another(centre: np.ndarray, reach: np.ndarray, frame: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Which blobs have an ``other`` (N,) bool blob within their ``reach`` (N,) px plus its own.

    ``centre`` (N, 2) px, ``frame`` (N,): only blobs of one frame are compared.
    """
    near = np.zeros(centre.shape[0], bool)
    pairs = _pairs_within(centre, 2.0 * reach.max(), frame)
    if pairs.size:
        i, j = pairs.T
        close = np.hypot(*(centre[i] - centre[j]).T) < reach[i] + reach[j]
        near[i[close & other[j]]] = True
        near[j[close & other[i]]] = True
    return near
