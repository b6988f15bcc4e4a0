"""Geometry of the identification search: normalisation, subsets, gated matching.

Owns the pieces the search repeats over thousands of candidate assignments
of image points to structure points: the Hartley similarity, the structure's
non-coplanar 4-tuples, well-spread image 4-subsets, gated (Hungarian)
matching of projected structure points to image points, the *distinct*
matches a first fit may trust, and the batched DLT of assignments (the math
is :func:`solver.dlt_batch.fit_dlt_batch`). Arrays in normalised units
unless a name ends in ``_px``.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment

from solver.dlt_batch import COPLANAR_TOL, DLTBatch, fit_dlt_batch


def _similarity(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and Hartley scale (mean distance -> sqrt(dim)) of ``points``."""
    centroid = points.mean(axis=0)
    mean_distance = np.linalg.norm(points - centroid, axis=1).mean()
    return centroid, float(np.sqrt(points.shape[1]) / mean_distance)


def _structure_tuples(xyz_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ordered non-coplanar 4-tuples of structure points and their inverses.

    Parameters
    ----------
    xyz_n : ndarray of shape (M, 3)
        Normalised structure points.

    Returns
    -------
    tuples : ndarray of shape (H, 4), int
    inverse : ndarray of shape (H, 4, 4)
        ``inv([X_t, 1])`` per tuple: the affine camera ``A`` (4, 2) with
        ``[X, 1] @ A = uv`` is ``inverse @ uv4``.
    """
    m = len(xyz_n)
    tuples = np.array(list(itertools.permutations(range(m), 4)), dtype=np.intp)
    homogeneous = np.concatenate([xyz_n[tuples], np.ones(tuples.shape + (1,))], axis=2)
    det = np.linalg.det(homogeneous)
    # |det| / 6 is the tetrahedron's volume; compare with the volume of the
    # normalised point cloud's typical tetrahedron (edge ~ 2).
    keep = np.abs(det) > COPLANAR_TOL * 8.0 / np.sqrt(2.0)
    tuples = tuples[keep]
    inverse = np.linalg.inv(homogeneous[keep])
    return tuples, inverse


def _image_subsets(uv_n: np.ndarray, count: int) -> np.ndarray:
    """Diverse, well-spread 4-subsets of the image points.

    Subsets are ranked by the smallest of their four triangles' areas (no
    three nearly collinear, far apart) and taken greedily, each sharing at
    most two points with every subset already taken and no point used in
    more than its share (``ceil(4 count / N)``) of them, so a spurious point
    at the hull's edge cannot spoil most of them.

    Parameters
    ----------
    uv_n : ndarray of shape (N, 2)
        Normalised image points, N >= 4.
    count : int
        How many subsets at most.

    Returns
    -------
    ndarray of shape (S, 4), int
    """
    combos = np.array(list(itertools.combinations(range(len(uv_n)), 4)), dtype=np.intp)
    p = uv_n[combos]  # (K, 4, 2)
    areas = []
    for a, b, c in itertools.combinations(range(4), 3):
        e1 = p[:, b] - p[:, a]
        e2 = p[:, c] - p[:, a]
        areas.append(0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]))
    spread = np.min(areas, axis=0)
    combos = combos[np.argsort(-spread, kind="stable")[:5000]]
    membership = np.zeros((len(combos), len(uv_n)), dtype=np.int8)
    np.put_along_axis(membership, combos, 1, axis=1)
    cap = int(np.ceil(4 * count / len(uv_n)))
    chosen: list[int] = []
    usage = np.zeros(len(uv_n), dtype=int)
    for max_shared, max_usage in ((2, cap), (3, cap), (3, cap + 1), (3, count)):
        for index in range(len(combos)):
            if len(chosen) >= count:
                break
            if index in chosen or usage[combos[index]].max() >= max_usage:
                continue
            if chosen and (membership[chosen] @ membership[index]).max() > max_shared:
                continue
            chosen.append(index)
            usage[combos[index]] += 1
    return combos[np.array(chosen, dtype=np.intp)]


def _gated_assignment(
    distance2: np.ndarray, gate2: float, allowed: np.ndarray, forced: np.ndarray
) -> np.ndarray:
    """Hungarian matching of structure points to image points with a gate.

    Parameters
    ----------
    distance2 : ndarray of shape (M, N)
        Squared distance of each projected structure point to each image point.
    gate2 : float
        Squared gate: a structure point farther than this from every image
        point stays unmatched, at cost ``gate2``.
    allowed : ndarray of shape (M, N), bool
        Pairs permitted (manual correspondences and exclusions).
    forced : ndarray of shape (M, N), bool
        Manual pairs, matched whatever their distance.

    Returns
    -------
    ndarray of shape (M,), int
        Matched image index per structure point, -1 unmatched.
    """
    m, n = distance2.shape
    forbidden = 1e6 * gate2 + 1e6
    cost = np.full((m, n + m), forbidden)
    usable = (allowed & (distance2 <= gate2)) | forced
    cost[:, :n] = np.where(usable, np.where(forced, 0.0, distance2), forbidden)
    cost[np.arange(m), n + np.arange(m)] = np.where(forced.any(axis=1), forbidden, gate2)
    rows, cols = linear_sum_assignment(cost)
    out = np.full(m, -1, dtype=np.intp)
    real = (cols < n) & usable[rows, np.minimum(cols, n - 1)]
    out[rows[real]] = cols[real]
    return out


def _gated_assignments(
    distance2: np.ndarray, gate2: float, allowed: np.ndarray, forced: np.ndarray,
    *, greedy: bool = False,
) -> np.ndarray:
    """:func:`_gated_assignment` for a batch, solving the easy cases at once.

    When every structure point's nearest admissible image point (within the
    gate) is a different one, taking it is optimal: each row then sits at
    its own minimum. Only candidates where two structure points want the
    same image point go to the Hungarian method.

    Parameters
    ----------
    distance2 : ndarray of shape (C, M, N)
    gate2 : float
    allowed, forced : ndarray of shape (M, N), bool
    greedy : bool, default False
        Settle clashes by letting each image point keep its nearest claimant
        (the others stay unmatched) instead of the Hungarian method: enough
        for first guesses, which the refinement re-matches anyway.

    Returns
    -------
    ndarray of shape (C, M), int
    """
    c, m, n = distance2.shape
    usable = (allowed & (distance2 <= gate2)) | forced
    cost = np.where(usable, np.where(forced, 0.0, distance2), np.inf)
    nearest = cost.argmin(axis=2)
    found = np.take_along_axis(usable, nearest[..., None], axis=2)[..., 0]
    out = np.where(found, nearest, -1)
    if greedy:
        # Each image point keeps only its nearest claimant.
        own = np.where(found, np.take_along_axis(cost, nearest[..., None], axis=2)[..., 0],
                       np.inf)
        claim = np.full((c, n), np.inf)
        np.minimum.at(claim, (np.repeat(np.arange(c), m), np.maximum(out, 0).ravel()),
                      np.where(found, own, np.inf).ravel())
        keep = found & (own <= np.take_along_axis(claim, np.maximum(out, 0), axis=1))
        return np.where(keep, out, -1)
    labels = np.sort(np.where(found, nearest, -1 - np.arange(m)), axis=1)
    clash = np.any(labels[:, 1:] == labels[:, :-1], axis=1)
    for index in np.flatnonzero(clash):
        out[index] = _gated_assignment(distance2[index], gate2, allowed, forced)
    return out


def _distinct(distance2: np.ndarray, assignment: np.ndarray) -> np.ndarray:
    """Matches much closer than either alternative (trusted for a first fit).

    A match ``j -> i`` is distinct when its distance is under half the
    distance from ``j`` to any other image point and from ``i`` to any other
    projected structure point. Two beads a few pixels apart in the image, which
    a rough (affine) camera may swap, are thus left out of the first DLT fit
    and settled by the re-match after it.

    Parameters
    ----------
    distance2 : ndarray of shape (C, M, N)
    assignment : ndarray of shape (C, M), int

    Returns
    -------
    ndarray of shape (C, M), bool
    """
    c, m, n = distance2.shape
    matched = assignment >= 0
    col = np.where(matched, assignment, 0)
    own = np.take_along_axis(distance2, col[..., None], axis=2)[..., 0]
    others = distance2.copy()
    np.put_along_axis(others, col[..., None], np.inf, axis=2)
    alt_image = others.min(axis=2)
    if m > 1:
        two = np.partition(distance2, 1, axis=1)[:, :2, :]  # (C, 2, N)
    else:
        two = np.concatenate([distance2, np.full_like(distance2, np.inf)], axis=1)
    first = np.take_along_axis(two[:, 0], col, axis=1)
    second = np.take_along_axis(two[:, 1], col, axis=1)
    alt_structure = np.where(own <= first, second, first)
    return matched & (own < 0.25 * np.minimum(alt_image, alt_structure))


def _fit_assignments(xyz_h: np.ndarray, uv_n: np.ndarray, assignment: np.ndarray,
                     use: np.ndarray | None = None) -> DLTBatch:
    """One DLT per candidate assignment (:func:`solver.dlt_batch.fit_dlt_batch`).

    Parameters
    ----------
    xyz_h : ndarray of shape (M, 4)
        Normalised homogeneous structure points (centroid at the origin).
    uv_n : ndarray of shape (N, 2)
        Normalised image points.
    assignment : ndarray of shape (C, M), int
        Image index per structure point, -1 where unmatched.
    use : ndarray of shape (C, M), bool, optional
        Matched points to fit (default: all matched).

    Returns
    -------
    DLTBatch
        ``p`` (C, 3, 4) normalised, ``conditioned`` (C,), ``deleted2`` (C, M).
    """
    use = assignment >= 0 if use is None else use & (assignment >= 0)
    return fit_dlt_batch(xyz_h, uv_n[np.maximum(assignment, 0)], use)
