"""Batched geometry of the identification: DLT fits, projection, matching."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment


#: A DLT needs at least this many matched control points (2 equations each).
_MIN_DLT_POINTS = 6

#: Relative size below which structure points are taken as coplanar: |det| of
#: a normalised homogeneous 4-tuple (no affine camera from it), and the
#: smallest/largest scatter singular value of a candidate's matched points.
_COPLANAR_TOL = 0.05

#: Hypotheses evaluated per numpy batch (bounds the (H, M, 2) arrays to a few MB).
_BATCH = 20000


# --------------------------------------------------------------------------
# Identification: geometry helpers
# --------------------------------------------------------------------------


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
    keep = np.abs(det) > _COPLANAR_TOL * 8.0 / np.sqrt(2.0)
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


def _fit_dlt_batch(
    xyz_h: np.ndarray, uv_n: np.ndarray, assignment: np.ndarray,
    use: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched DLT (equation (2)) on normalised coordinates, with deleted residuals.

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
    p : ndarray of shape (C, 3, 4)
        Normalised projection matrices with ``p[2, 3] = 1``.
    conditioned : ndarray of shape (C,), bool
        False where fewer than 6 points are used or they are (nearly)
        coplanar in space (smallest scatter eigenvalue below
        ``_COPLANAR_TOL**2`` of the largest).
    deleted2 : ndarray of shape (C, M)
        Squared residual of each used point under the fit *without* it
        (normalised units), NaN where not used.

    Notes
    -----
    Per candidate and used point ``j`` the thesis's two rows, with the
    unknowns ordered ``(A, B, C, D, H, J, K, L, E, F, G)``::

        [X_j 1  0   0  -u_j X_j] p = u_j
        [0   0  X_j 1  -v_j X_j] p = v_j

    solved by batched normal equations ``(D^T D) p = D^T b`` (11 x 11).
    Fixing the denominator's constant at 1 is well posed here because the
    normalised origin is the structure's centroid, which lies in front of the
    camera (denominator = its depth, far from 0); the winner is refitted by
    :func:`solver.dlt.calibrate_dlt`. The deleted residual of point ``j``
    comes from the hat matrix without refitting:
    ``e_(j) = (I - H_jj)^-1 e_j``, ``H_jj = D_j (D^T D)^-1 D_j^T`` (2 x 2).
    One wrong pair among nine pulls an ordinary fit until its own residual
    looks like the others'; its deleted residual stays large.
    """
    c, m = assignment.shape
    use = assignment >= 0 if use is None else use & (assignment >= 0)
    uv = uv_n[np.maximum(assignment, 0)]  # (C, M, 2)
    weighted = xyz_h * use[..., None]
    design = np.zeros((c, m, 2, 11))
    design[:, :, 0, 0:4] = weighted
    design[:, :, 1, 4:8] = weighted
    design[:, :, 0, 8:11] = -uv[..., :1] * weighted[..., :3]
    design[:, :, 1, 8:11] = -uv[..., 1:] * weighted[..., :3]
    rhs = (uv * use[..., None]).reshape(c, 2 * m, 1)
    flat = design.reshape(c, 2 * m, 11)
    normal = np.swapaxes(flat, 1, 2) @ flat
    # Conditioning: at least 6 used points, not coplanar in space (the
    # structure side decides; a 3 x 3 scatter per candidate is cheap).
    count = use.sum(axis=1)
    mean = (xyz_h[:, :3] * use[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    centred = (xyz_h[None, :, :3] - mean[:, None]) * use[..., None]
    spread = np.linalg.eigvalsh(np.swapaxes(centred, 1, 2) @ centred)
    conditioned = (count >= _MIN_DLT_POINTS) & (spread[:, 0] > _COPLANAR_TOL**2 * spread[:, -1])
    normal[~conditioned] = np.eye(11)
    # A ridge of 1e-12 of the mean diagonal changes no real solution but keeps
    # an exactly singular system (collinear image points) from raising.
    ridge = 1e-12 * np.trace(normal, axis1=1, axis2=2) / 11.0
    inverse = np.linalg.inv(normal + ridge[:, None, None] * np.eye(11))
    solution = inverse @ (np.swapaxes(flat, 1, 2) @ rhs)  # (C, 11, 1)
    p = np.concatenate([solution[..., 0], np.ones((c, 1))], axis=1).reshape(c, 3, 4)

    error = (rhs - flat @ solution).reshape(c, m, 2)
    lever = (flat @ inverse).reshape(c, m, 2, 11)
    design = flat.reshape(c, m, 2, 11)
    a = 1.0 - np.sum(lever[:, :, 0] * design[:, :, 0], axis=2)
    b = -np.sum(lever[:, :, 0] * design[:, :, 1], axis=2)
    d = 1.0 - np.sum(lever[:, :, 1] * design[:, :, 1], axis=2)
    det = a * d - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        du = (d * error[..., 0] - b * error[..., 1]) / det
        dv = (a * error[..., 1] - b * error[..., 0]) / det
    deleted2 = du**2 + dv**2
    redundant = conditioned & (use.sum(axis=1) > _MIN_DLT_POINTS)
    usable = use & redundant[:, None] & (det > 1e-9)
    return p, conditioned, np.where(usable, deleted2, np.nan)


def _project_batch(p: np.ndarray, xyz_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project (M, 4) homogeneous points through (C, 3, 4) cameras.

    Returns
    -------
    uv : ndarray of shape (C, M, 2)
        Normalised image coordinates (NaN where the depth is 0).
    depth : ndarray of shape (C, M)
        Third homogeneous coordinate.
    """
    h = np.einsum("cij,mj->cmi", p, xyz_h)
    depth = h[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[..., :2] / depth[..., None]
    return uv, depth


def _right_handed(p: np.ndarray, depth: np.ndarray, matched: np.ndarray) -> np.ndarray:
    """Cheirality: matched points in front of a right-handed camera.

    A real camera ``P = K [R | t]`` (positive focal lengths, ``v`` down,
    proper rotation) has ``det(P[:, :3]) * depth > 0`` for every point in
    front of it, whatever the scale sign of ``P``. A DLT fitted to the mirror
    image of the structure has the opposite sign.

    Parameters
    ----------
    p : ndarray of shape (C, 3, 4)
    depth : ndarray of shape (C, M)
    matched : ndarray of shape (C, M), bool

    Returns
    -------
    ndarray of shape (C,), bool
    """
    det = np.linalg.det(p[:, :, :3])
    signed = det[:, None] * depth
    return np.all((signed > 0) | ~matched, axis=1)


def _describe_differences(
    names: Sequence[str], winner: np.ndarray, other: np.ndarray
) -> str:
    """Say how assignment ``other`` relabels the winner's image points.

    Parameters
    ----------
    names : sequence of str, length M
    winner, other : ndarray of shape (M,), int
        Image index per structure point, -1 unmatched.

    Returns
    -------
    str
        Cycles like ``"CP1<->CP3"`` or ``"CP1->CP2->CP3->CP1"`` (the image
        point the winner calls CP1 is CP2 in ``other`` ...), open chains
        ``"CP5->CP9"``, and ``"CP7's point unused"`` (``other`` leaves the
        winner's CP7 point unassigned) / ``"CP7 on a spare point"`` (``other``
        puts CP7 on a point the winner does not use).
    """
    label_other = {int(i): j for j, i in enumerate(other) if i >= 0}
    relabel: dict[int, int] = {}
    notes = []
    for j, i in enumerate(winner):
        if i < 0:
            if other[j] >= 0 and int(other[j]) not in set(winner.tolist()):
                notes.append(f"{names[j]} on a spare point")
            continue
        k = label_other.get(int(i))
        if k is None:
            notes.append(f"{names[j]}'s point unused")
        elif k != j:
            relabel[j] = k
    parts = []
    seen: set[int] = set()
    starts = [j for j in relabel if j not in relabel.values()] + list(relabel)
    for start in starts:
        if start in seen:
            continue
        chain = [start]
        seen.add(start)
        while chain[-1] in relabel and relabel[chain[-1]] not in seen:
            chain.append(relabel[chain[-1]])
            seen.add(chain[-1])
        closed = relabel.get(chain[-1]) == start
        if closed and len(chain) == 2:
            parts.append(f"{names[chain[0]]}<->{names[chain[1]]}")
        else:
            tail = [names[chain[0]]] if closed else (
                [names[relabel[chain[-1]]]] if chain[-1] in relabel else [])
            parts.append("->".join([names[j] for j in chain] + tail))
    return ", ".join(parts + notes)
