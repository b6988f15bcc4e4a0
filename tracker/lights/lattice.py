"""Finding the panel's 4 x 10 lattice of lamps among the bright spots of an image.

Owns the search :func:`tracker.lights.panel.find_panel` runs at each pyramid
level: disc candidates (:func:`disc_candidates`), a lattice grown from one
candidate ring by ring (:func:`grow_lattice`), the single fully filled
4 x 10 window in it (:func:`full_grid`) and its orientation
(:func:`orient_grid`). Pixels in, candidate indices out; no panel geometry
beyond the lattice's shape.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tracker.lights.layout import N_COLUMNS, N_ROWS, apply_homography

__all__ = ["TOPHAT_SIZE", "disc_candidates", "grow_lattice", "full_grid", "orient_grid"]

TOPHAT_SIZE = 15
"""Side of the white top-hat's structuring element, pixels of a pyramid level."""


def disc_candidates(grey: np.ndarray, level: int, min_contrast: float) -> np.ndarray:
    """Centres of bright compact spots at one pyramid level.

    Local maxima of the white top-hat (15 px structuring element) of the
    smoothed pyramid image that stand ``min_contrast`` above their
    surroundings; a plateau counts once; the centre is the top-hat-weighted
    centroid of the 3 x 3 neighbourhood. Maxima keep touching lamps apart
    (a panel a few pixels across has lamps 2 px apart); lamps too large for a
    level give clusters of maxima there and single ones a level or two up.

    Parameters
    ----------
    grey : ndarray of shape (H, W), float32
        Grey frame, 0–255 scale.
    level : int
        Pyramid level (0 = full resolution; each level halves the image).
    min_contrast : float
        Least top-hat response of a spot, grey levels.

    Returns
    -------
    ndarray of shape (N, 2)
        Spot centres ``(u, v)``, full-resolution pixels.
    """
    image = grey
    for _ in range(level):
        image = cv2.pyrDown(image)
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (TOPHAT_SIZE, TOPHAT_SIZE))
    tophat = cv2.morphologyEx(image, cv2.MORPH_TOPHAT, kernel)
    peaks = (tophat >= cv2.dilate(tophat, np.ones((3, 3), np.uint8))) & (tophat > min_contrast)
    n, _, _, centroids = cv2.connectedComponentsWithStats(peaks.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros((0, 2))
    centre = np.rint(centroids[1:]).astype(int)  # (N, 2) u, v of each plateau
    height, width = tophat.shape
    vv, uu = np.indices((height, width), dtype=np.float32)
    box = (3, 3)
    total = cv2.boxFilter(tophat, -1, box, normalize=False)
    sum_u = cv2.boxFilter(tophat * uu, -1, box, normalize=False)
    sum_v = cv2.boxFilter(tophat * vv, -1, box, normalize=False)
    u_c = np.clip(centre[:, 0], 0, width - 1)
    v_c = np.clip(centre[:, 1], 0, height - 1)
    weight = total[v_c, u_c]
    uv = np.stack([sum_u[v_c, u_c] / weight, sum_v[v_c, u_c] / weight], axis=1).astype(float)
    return uv * 2.0**level


def _fit_lattice(coords: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Map from lattice indices (K, 2) to pixels (K, 2): homography, or affine when few."""
    if len(coords) >= 6 and np.ptp(coords[:, 0]) >= 2 and np.ptp(coords[:, 1]) >= 2:
        homography, _ = cv2.findHomography(coords.astype(np.float64), uv.astype(np.float64), 0)
        if homography is not None and np.all(np.isfinite(homography)):
            return homography
    design = np.c_[coords, np.ones(len(coords))]
    affine, *_ = np.linalg.lstsq(design, uv, rcond=None)  # (3, 2)
    return np.vstack([affine.T, [0.0, 0.0, 1.0]])


def grow_lattice(seed: int, uv: np.ndarray, tree: cKDTree) -> dict | None:
    """Grow a lattice of candidates from a seed candidate.

    Its nearest neighbour and the nearest one in another direction give a
    first basis, kept only if the parallelogram closes and each axis has a
    third lamp (most stray spots stop there); lattice points are then added
    one ring at a time where a candidate lies within 0.3 pitch of the
    position the map fitted so far predicts.

    Parameters
    ----------
    seed : int
        Index of the candidate to grow from.
    uv : ndarray of shape (N, 2)
        Candidate centres, pixels.
    tree : scipy.spatial.cKDTree
        KD-tree of ``uv``.

    Returns
    -------
    dict or None
        Lattice index ``(i, j)`` → candidate index; None if the seed has no
        closed basis.
    """
    k = min(12, len(uv))
    dist, idx = tree.query(uv[seed], k=k)
    if k < 3 or dist[1] <= 0:
        return None
    step = dist[1]
    a = uv[idx[1]] - uv[seed]
    b_index = None
    for d, j in zip(dist[2:], idx[2:]):
        vec = uv[j] - uv[seed]
        sin = abs(a[0] * vec[1] - a[1] * vec[0]) / (np.linalg.norm(a) * np.linalg.norm(vec))
        if d < 3.0 * step and sin > 0.7:
            b_index = int(j)
            break
    if b_index is None:
        return None
    # Quick rejection: in a full grid the parallelogram closes (seed + a + b
    # is a lamp too); random spots rarely do, so most seeds stop here.
    # Along each axis the grid holds at least three lamps, so seed - a or
    # seed + 2a is one too (and likewise for b).
    b_vec = uv[b_index] - uv[seed]
    tolerance = 0.3 * min(np.linalg.norm(a), np.linalg.norm(b_vec))
    probes = uv[seed] + np.array([a + b_vec, -a, 2 * a, -b_vec, 2 * b_vec])
    d_probe, i_probe = tree.query(probes)
    hit = d_probe < tolerance
    if not (hit[0] and (hit[1] or hit[2]) and (hit[3] or hit[4])):
        return None
    close = i_probe[0]
    members = {(0, 0): seed, (1, 0): int(idx[1]), (0, 1): b_index, (1, 1): int(close)}
    tried = set(members)
    for _ in range(40):
        coords = np.array(list(members.keys()), dtype=float)
        model = _fit_lattice(coords, uv[list(members.values())])
        frontier = {
            (i + di, j + dj)
            for i, j in members
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
        } - tried
        if not frontier:
            break
        tried |= frontier
        front = np.array(sorted(frontier), dtype=float)
        predicted = apply_homography(model, front)
        pitch_i = np.linalg.norm(apply_homography(model, front + [1.0, 0.0]) - predicted, axis=1)
        pitch_j = np.linalg.norm(apply_homography(model, front + [0.0, 1.0]) - predicted, axis=1)
        tolerance = 0.3 * np.minimum(pitch_i, pitch_j)
        d, j = tree.query(predicted)
        used = set(members.values())
        added = False
        for (fi, fj), dd, jj, tol in zip(front.astype(int), d, j, tolerance):
            if dd < tol and int(jj) not in used:
                members[(int(fi), int(fj))] = int(jj)
                used.add(int(jj))
                added = True
        if not added:
            break
        span = np.ptp(np.array(list(members.keys())), axis=0)
        if span.max() > 14 or span.min() > 8:
            break
    return members


def full_grid(members: dict) -> np.ndarray | None:
    """The one fully filled 4 x 10 (or 10 x 4) window of a grown lattice.

    Parameters
    ----------
    members : dict
        Lattice index ``(i, j)`` → candidate index (:func:`grow_lattice`).

    Returns
    -------
    ndarray of shape (10, 4), int, or None
        Candidate indices ``[digit, column]`` (not yet oriented); None unless
        exactly one such window is full.
    """
    coords = np.array(list(members.keys()))
    lo = coords.min(axis=0)
    hi = coords.max(axis=0)
    found = []
    for rows_axis in (0, 1):
        shape = [N_COLUMNS, N_COLUMNS]
        shape[rows_axis] = N_ROWS
        for i0 in range(lo[0], hi[0] - shape[0] + 2):
            for j0 in range(lo[1], hi[1] - shape[1] + 2):
                window = [
                    (i0 + di, j0 + dj) for di in range(shape[0]) for dj in range(shape[1])
                ]
                if all(w in members for w in window):
                    grid = np.array([members[w] for w in window]).reshape(shape)
                    found.append(grid if rows_axis == 0 else grid.T)
    if len(found) != 1:
        return None
    return found[0]


def orient_grid(grid: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Flip a (10, 4) grid of candidate indices to row 0 on top and columns left to right.

    Parameters
    ----------
    grid : ndarray of shape (10, 4), int
        Candidate indices (:func:`full_grid`).
    uv : ndarray of shape (N, 2)
        Candidate centres, pixels.

    Returns
    -------
    ndarray of shape (10, 4), int
        The grid with row 0 at the end nearer the image top and the columns
        seconds … thousandths left to right as seen from the board's front.
    """
    centres = uv[grid]  # (10, 4, 2)
    if centres[0, :, 1].mean() > centres[-1, :, 1].mean():
        grid = grid[::-1]
        centres = centres[::-1]
    down = centres[-1].mean(axis=0) - centres[0].mean(axis=0)
    right = centres[:, -1].mean(axis=0) - centres[:, 0].mean(axis=0)
    if right[0] * down[1] - right[1] * down[0] < 0:
        grid = grid[:, ::-1]
    return grid
