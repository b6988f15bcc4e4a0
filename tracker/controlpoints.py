"""Calibration frames: the static bead constellation and which bead is which.

Each camera's video opens with the calibration structure standing still
(SPEC.md section 1). This module turns the blob detections of those frames
into control points:

* :func:`static_constellation` keeps the points that stay at the same place in
  most calibration frames and averages them (the static frames' mean is more
  precise than any single frame);
* :func:`count_static_frames` says how many leading frames show that same
  constellation (where the calibration sequence ends when the clock does not
  jump);
* :func:`identify_control_points` decides, with no help, which image point is
  which structure point, by weighing every plausible assignment by the DLT
  reprojection residual it leaves, and refuses with a
  :class:`~solver.errors.CalibrationError` naming the candidates when no
  assignment is a clear winner.

Pixel coordinates follow SPEC.md section 2: ``u`` to the right, ``v`` down,
the centre of the top-left pixel at ``(0, 0)``. Object coordinates are in the
structure's frame and unit (cm for the default structure).

The search (see ``docs/control-points.md`` for the reasoning and the figures):

1. *Hypotheses.* A few well-spread 4-subsets of the image points are each
   paired with every ordered 4-tuple of non-coplanar structure points
   (12 * 11 * 10 * 9 = 11880 for the default structure). Four correspondences
   fix an affine camera (8 degrees of freedom) exactly; all hypotheses of a
   subset are solved at once from precomputed inverses of the (H, 4, 4)
   homogeneous structure tuples, and scored by the truncated squared distance
   of every projected structure point to its nearest image point.
2. *Refinement.* The best hypotheses are matched (Hungarian method with a
   gate, unmatched beads and spurious image points allowed), then refined by a
   batched DLT (equation (2) on normalised coordinates) on the matched points,
   re-projected and re-matched with a shrinking gate. Each fit leaves out the
   matches that are not distinct (two beads close in the image) and those
   whose leave-one-out residual stands out, so one swapped pair cannot pull
   the camera into a wrong local minimum. Then the best candidates are
   *grown*: each unmatched structure point is tried on its nearest free image
   point within a wide reach and refitted, twice, since a DLT fitted to 7 or
   8 points can predict a further bead tens of pixels off.
3. *Decision.* Each refined assignment is scored by the MSAC cost
   ``sum_j min(r_j^2, g^2)`` over all structure points (an unmatched point
   costs ``g^2``), with ``g`` the final gate. Mirror-image cameras (a
   left-handed ``P``, which a DLT fits as well as the real one because a
   reflection of the structure is an affine map) are rejected by cheirality.
   The winner must leave a small RMS and the best conflicting assignment must
   leave ``min_ratio`` times more.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from solver.dlt import DLTCamera, calibrate_dlt
from solver.errors import CalibrationError, InputError

__all__ = [
    "StaticConstellation",
    "static_constellation",
    "count_static_frames",
    "Candidate",
    "Identification",
    "identify_control_points",
]

logger = logging.getLogger(__name__)

#: A DLT needs at least this many matched control points (2 equations each).
_MIN_DLT_POINTS = 6

#: Relative size below which structure points are taken as coplanar: |det| of
#: a normalised homogeneous 4-tuple (no affine camera from it), and the
#: smallest/largest scatter singular value of a candidate's matched points.
_COPLANAR_TOL = 0.05

#: Hypotheses evaluated per numpy batch (bounds the (H, M, 2) arrays to a few MB).
_BATCH = 20000


# --------------------------------------------------------------------------
# Static constellation
# --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StaticConstellation:
    """Points that stay put through the calibration frames.

    Attributes
    ----------
    uv : ndarray of shape (N, 2)
        Mean position of each static point over the frames it was seen in, px.
    spread : ndarray of shape (N,)
        RMS distance of the per-frame positions from that mean, px.
    count : ndarray of shape (N,)
        Number of frames in which the point was seen (int).
    """

    uv: np.ndarray
    spread: np.ndarray
    count: np.ndarray


def _check_frames(frames_uv: Sequence[np.ndarray], where: str) -> list[np.ndarray]:
    """Validate a sequence of per-frame (N_i, 2) point arrays."""
    frames = []
    for index, points in enumerate(frames_uv):
        array = np.asarray(points, dtype=np.float64)
        if array.size == 0:
            array = array.reshape(0, 2)
        if array.ndim != 2 or array.shape[1] != 2:
            raise InputError(
                f"{where}: frame {index} points must have shape (N, 2), got "
                f"{array.shape}; pass one (u, v) row per detected blob."
            )
        if not np.isfinite(array).all():
            raise InputError(
                f"{where}: frame {index} has NaN or inf coordinates; pass only "
                "detected blobs."
            )
        frames.append(array)
    if not frames:
        raise InputError(f"{where}: no frames given; pass the calibration frames' blobs.")
    return frames


def _group_median(values: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """Median of ``values`` (K,) within each of ``n_groups`` groups (K,) int, all non-empty."""
    order = np.lexsort((values, group))
    size = np.bincount(group, minlength=n_groups)
    start = np.concatenate([[0], np.cumsum(size)[:-1]])
    sorted_values = values[order]
    return 0.5 * (sorted_values[start + (size - 1) // 2] + sorted_values[start + size // 2])


def static_constellation(
    frames_uv: Sequence[np.ndarray],
    *,
    tolerance_px: float = 1.0,
    min_fraction: float = 0.5,
) -> StaticConstellation:
    """Points present at the same place in most calibration frames, averaged.

    Parameters
    ----------
    frames_uv : sequence of ndarray of shape (N_i, 2)
        Detected blob centres of each calibration frame, px.
    tolerance_px : float, default 1.0
        How far (px) one frame's detection of a static point may lie from the
        point's median position.
    min_fraction : float, default 0.5
        A point is static if it is seen in more than this fraction of the
        frames.

    Returns
    -------
    StaticConstellation
        Sorted by ``v`` then ``u`` (top to bottom, then left to right).

    Raises
    ------
    InputError
        If a frame's array has the wrong shape or non-finite values, or the
        parameters are out of range.

    Notes
    -----
    All detections are pooled and linked when closer than ``tolerance_px``
    (connected components of a k-d tree's neighbour pairs). A component is a
    static point if its members come from more than ``min_fraction`` of the
    frames; within it, each frame contributes the one detection nearest the
    component's median and only if within ``tolerance_px`` of it, so a moving
    target passing a bead neither drags the mean nor adds a point.
    """
    frames = _check_frames(frames_uv, "static_constellation")
    if not tolerance_px > 0:
        raise InputError(
            f"static_constellation: tolerance_px must be > 0, got {tolerance_px}."
        )
    if not 0.0 <= min_fraction < 1.0:
        raise InputError(
            f"static_constellation: min_fraction must be in [0, 1), got {min_fraction}."
        )
    n_frames = len(frames)
    points = np.concatenate(frames)
    frame_of = np.repeat(np.arange(n_frames), [len(f) for f in frames])
    empty = StaticConstellation(np.empty((0, 2)), np.empty(0), np.empty(0, dtype=int))
    if len(points) == 0:
        return empty

    pairs = cKDTree(points).query_pairs(tolerance_px, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
        shape=(len(points), len(points)),
    )
    n_components, label = connected_components(graph, directed=False)
    frames_per_component = np.zeros(n_components, dtype=int)
    unique_pairs = np.unique(np.stack([label, frame_of], axis=1), axis=0)
    np.add.at(frames_per_component, unique_pairs[:, 0], 1)
    candidates = np.flatnonzero(frames_per_component > min_fraction * n_frames)

    member = np.isin(label, candidates)
    label, frame_of, xy = label[member], frame_of[member], points[member]
    _, group = np.unique(label, return_inverse=True)
    n_groups = len(candidates)
    median = np.stack([_group_median(xy[:, k], group, n_groups) for k in range(2)], axis=1)
    distance = np.linalg.norm(xy - median[group], axis=1)
    # per (point, frame): the detection nearest the point's median, if close
    order = np.lexsort((distance, frame_of, group))
    first = np.ones(len(order), dtype=bool)
    first[1:] = (group[order][1:] != group[order][:-1]) | (
        frame_of[order][1:] != frame_of[order][:-1])
    chosen = order[first]
    chosen = chosen[distance[chosen] <= tolerance_px]
    count = np.bincount(group[chosen], minlength=n_groups)
    static = count > min_fraction * n_frames
    if not static.any():
        return empty
    total = np.stack([np.bincount(group[chosen], xy[chosen, k], n_groups) for k in range(2)],
                     axis=1)
    mean = total / np.maximum(count, 1)[:, None]
    squared = np.sum((xy[chosen] - mean[group[chosen]]) ** 2, axis=1)
    spread = np.sqrt(np.bincount(group[chosen], squared, n_groups) / np.maximum(count, 1))
    uv, spread, count = mean[static], spread[static], count[static]
    order = np.lexsort((uv[:, 0], uv[:, 1]))
    result = StaticConstellation(uv=uv[order], spread=spread[order], count=count[order])
    logger.debug(
        "static_constellation: %d static points in %d frames (%d detections)",
        len(uv), n_frames, len(points),
    )
    return result


def count_static_frames(
    frames_uv: Sequence[np.ndarray],
    *,
    tolerance_px: float = 1.0,
    min_frames: int = 5,
    min_fraction: float = 0.75,
) -> int:
    """How many leading frames show the same static constellation.

    Parameters
    ----------
    frames_uv : sequence of ndarray of shape (N_i, 2)
        Detected blob centres of the video's frames in order, px (at least
        the calibration sequence and a little beyond it).
    tolerance_px : float, default 1.0
        Distance (px) within which a frame's detection counts as a
        constellation point.
    min_frames : int, default 5
        The constellation is taken from the first ``min_frames`` frames; a
        calibration sequence shorter than this is not one.
    min_fraction : float, default 0.75
        A frame shows the constellation when at least this fraction of its
        points have a detection within ``tolerance_px``.

    Returns
    -------
    int
        Length of the leading run of frames that show the constellation, or
        0 when that run is shorter than ``min_frames`` or the first frames
        share no static point.

    Raises
    ------
    InputError
        If a frame's array is malformed or the parameters are out of range.
    """
    frames = _check_frames(frames_uv, "count_static_frames")
    if int(min_frames) != min_frames or min_frames < 1:
        raise InputError(
            f"count_static_frames: min_frames must be a positive integer, got {min_frames}."
        )
    if not 0.0 < min_fraction <= 1.0:
        raise InputError(
            f"count_static_frames: min_fraction must be in (0, 1], got {min_fraction}."
        )
    if len(frames) < min_frames:
        return 0
    reference = static_constellation(frames[:min_frames], tolerance_px=tolerance_px).uv
    if len(reference) == 0:
        return 0
    run = 0
    for points in frames:
        if len(points) == 0:
            break
        distance, _ = cKDTree(points).query(reference, k=1)
        if np.mean(distance <= tolerance_px) < min_fraction:
            break
        run += 1
    return run if run >= min_frames else 0


# --------------------------------------------------------------------------
# Identification: results
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Candidate:
    """One refined assignment of image points to structure points.

    Attributes
    ----------
    assignment : tuple of int, length M
        Index into the image points for each structure point, -1 unmatched.
    rms : float
        RMS residual in px on the winner's footing: ``sqrt((cost - g^2 u_w) /
        n_w)`` with ``u_w``, ``n_w`` the winner's unmatched and matched counts,
        so a structure point this assignment leaves unmatched counts as off
        by the gate ``g``. For the winner it is its plain DLT RMS.
    fit_rms : float
        Plain DLT RMS over this assignment's own matched points, px.
    n_matched : int
        Number of structure points matched.
    differences : str
        How it differs from the winner, e.g. ``"CP1<->CP3, CP2->CP4->CP2"``
        (empty for the winner).
    """

    assignment: tuple[int, ...]
    rms: float
    fit_rms: float
    n_matched: int
    differences: str


@dataclass(frozen=True, eq=False)
class Identification:
    """Which image point is which control point, and the camera it implies.

    Attributes
    ----------
    names : tuple of str, length M
        The structure's point names (``CP1`` ... ``CP12`` for the default).
    uv : ndarray of shape (M, 2)
        Image position of each structure point, px; NaN where not found.
    camera : DLTCamera
        Fitted by :func:`solver.dlt.calibrate_dlt` to the matched points; its
        ``residuals`` (M,) are per control point, px, NaN where unmatched.
    rms : float
        RMS of the matched points' residuals, px.
    runner_up_rms : float
        The best conflicting assignment's RMS on the winner's footing (see
        :attr:`Candidate.rms`), px; at most the final gate, and the gate when
        the search found no conflicting assignment.
    matched : ndarray of shape (M,), bool
        True where the structure point was found.
    manual : ndarray of shape (M,), bool
        True where the position came from ``fixed`` (the corrections file).
    image_index : ndarray of shape (M,), int
        Index into the ``image_points`` given, -1 where unmatched or manual.
    candidates : tuple of Candidate
        The winner first, then the best distinct alternatives (for the report).
    """

    names: tuple[str, ...]
    uv: np.ndarray
    camera: DLTCamera
    rms: float
    runner_up_rms: float
    matched: np.ndarray
    manual: np.ndarray
    image_index: np.ndarray
    candidates: tuple[Candidate, ...]

    @property
    def residuals(self) -> np.ndarray:
        """ndarray of shape (M,): per control point DLT residual, px (NaN unmatched)."""
        return self.camera.residuals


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


# --------------------------------------------------------------------------
# Identification: the search
# --------------------------------------------------------------------------


def _prepare_fixed(
    names: tuple[str, ...],
    image_points: np.ndarray,
    fixed: Mapping[str, tuple[float, float]] | None,
    snap_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Merge manual correspondences into the image points.

    Returns
    -------
    points : ndarray of shape (N', 2)
        Image points with detections within ``snap_px`` of a manual point
        removed and the manual points appended.
    original : ndarray of shape (N',), int
        Index into the caller's ``image_points``, -1 for manual points.
    allowed : ndarray of shape (M, N'), bool
        Which structure point may take which image point.
    manual : ndarray of shape (M,), bool
        Structure points placed by hand.
    hidden : ndarray of shape (M,), bool
        Structure points declared not visible (NaN in ``fixed``).
    """
    m = len(names)
    manual = np.zeros(m, dtype=bool)
    hidden = np.zeros(m, dtype=bool)
    manual_uv = np.full((m, 2), np.nan)
    for name, value in (fixed or {}).items():
        if name not in names:
            raise InputError(
                f"identify_control_points: fixed point {name!r} is not in the "
                f"structure ({', '.join(names)}); fix the corrections file's target name."
            )
        try:
            uv = np.asarray(value, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            uv = np.empty(0)
        if uv.shape != (2,):
            raise InputError(
                f"identify_control_points: fixed point {name!r} must be (u, v), got {value!r}."
            )
        j = names.index(name)
        if np.isnan(uv).all():
            hidden[j] = True
        elif np.isfinite(uv).all():
            manual[j] = True
            manual_uv[j] = uv
        else:
            raise InputError(
                f"identify_control_points: fixed point {name!r} has a half-empty or "
                f"infinite position {value!r}; give both u and v, or neither."
            )
    keep = np.ones(len(image_points), dtype=bool)
    if manual.any() and len(image_points):
        distance, _ = cKDTree(manual_uv[manual]).query(image_points, k=1)
        keep = distance > snap_px
    points = np.concatenate([image_points[keep], manual_uv[manual]])
    original = np.concatenate([np.flatnonzero(keep), np.full(manual.sum(), -1)])
    n_detected = int(keep.sum())
    allowed = np.ones((m, len(points)), dtype=bool)
    allowed[manual | hidden] = False
    allowed[:, n_detected:] = False
    allowed[np.flatnonzero(manual), n_detected + np.arange(manual.sum())] = True
    return points, original.astype(np.intp), allowed, manual, hidden


class _NearestGrid:
    """Truncated squared distance to the nearest image point, tabulated.

    Scoring 10^4 hypotheses x M projected points against N image points
    exactly costs an (H, M, N) array per image subset; a table of the
    truncated nearest distance on a grid of cell ``gate / 8`` (built once with
    a k-d tree) answers each look-up in O(1) with an error below ``gate / 11``,
    which only ranks hypotheses (the refinement uses exact distances).

    Parameters
    ----------
    points : ndarray of shape (N, 2)
        Image points (normalised units) a generic structure point may take.
    gate : float
        Truncation distance, same units.
    """

    def __init__(self, points: np.ndarray, gate: float) -> None:
        self.gate2 = gate**2
        self.cell = gate / 8.0
        if len(points) == 0:
            self.lo = np.zeros(2)
            self.table = np.full((1, 1), self.gate2)
            return
        self.lo = points.min(axis=0) - gate
        shape = np.ceil((points.max(axis=0) + gate - self.lo) / self.cell).astype(int) + 1
        axes = [self.lo[k] + self.cell * np.arange(shape[k]) for k in range(2)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
        distance, _ = cKDTree(points).query(centres, k=1, distance_upper_bound=gate)
        self.table = np.minimum(distance**2, self.gate2).reshape(shape).astype(np.float32)

    def __call__(self, uv: np.ndarray) -> np.ndarray:
        """Truncated squared distance for points ``uv`` of shape (..., 2)."""
        # The table's border cells lie a gate away from every point, so
        # clipping a far-off look-up onto the border returns gate^2.
        index = ((uv - (self.lo - 0.5 * self.cell)) * (1.0 / self.cell)).astype(np.intp)
        rows = np.clip(index[..., 0], 0, self.table.shape[0] - 1)
        cols = np.clip(index[..., 1], 0, self.table.shape[1] - 1)
        return self.table[rows, cols]


def _hypotheses(
    xyz_n: np.ndarray,
    uv_n: np.ndarray,
    allowed: np.ndarray,
    forced: np.ndarray,
    *,
    n_subsets: int,
    keep_per_subset: int,
    gate_n: float,
) -> np.ndarray:
    """Affine hypotheses from 4 correspondences, best first, as assignments.

    Parameters
    ----------
    xyz_n : ndarray of shape (M, 3)
        Normalised structure points.
    uv_n : ndarray of shape (N, 2)
        Normalised image points.
    allowed, forced : ndarray of shape (M, N), bool
        Permitted pairs; manual pairs (see :func:`_gated_assignment`).
    n_subsets, keep_per_subset : int
        Image 4-subsets tried; hypotheses kept from each.
    gate_n : float
        Gate in normalised image units for the truncated score and matching.

    Returns
    -------
    assignment : ndarray of shape (C, M), int
        Distinct initial assignments (image index per structure point, -1).
    trusted : ndarray of shape (C, M), bool
        Matches fit for the first DLT (see :func:`_distinct`).

    Notes
    -----
    For a hypothesis pairing image points ``u_k`` with structure points
    ``X_k`` (k = 1..4) the affine camera ``A`` (4, 2) solves
    ``[X_k, 1] A = u_k`` exactly: ``A = inv([X, 1]) u``, with the inverses of
    all structure 4-tuples computed once. Its score is
    ``sum_j min(d_j^2, gate^2)``, ``d_j`` the distance of structure point
    ``j``'s projection ``[X_j, 1] A`` to the nearest image point it may take.
    """
    tuples, inverse = _structure_tuples(xyz_n)
    if len(tuples) == 0:
        raise CalibrationError(
            "identify_control_points: the structure has no 4 non-coplanar points; "
            "a DLT needs control points off a single plane."
        )
    m = len(xyz_n)
    xyz_h = np.column_stack([xyz_n, np.ones(m)])
    gate2 = gate_n**2
    manual_rows = np.flatnonzero(forced.any(axis=1))
    manual_cols = forced[manual_rows].argmax(axis=1)
    generic_rows = np.flatnonzero(allowed.any(axis=1) & ~forced.any(axis=1))
    generic_cols = allowed[generic_rows].any(axis=0) if len(generic_rows) else \
        np.zeros(len(uv_n), dtype=bool)
    nearest = _NearestGrid(uv_n[generic_cols], gate_n)
    found: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    # (H, M, 4): row j of each hypothesis' [X_j, 1] inv([X_t, 1]); times the
    # subset's (4, 2) image points it is the projection of every point.
    mixing = (xyz_h @ inverse).astype(np.float32)  # ranking only: float32 halves the traffic
    for subset in _image_subsets(uv_n, n_subsets):
        hyp_mixing = mixing
        if not allowed.all():
            hyp_mixing = mixing[np.all(allowed[tuples, subset[None, :]], axis=1)]
        scores = np.full(len(hyp_mixing), gate2 * (m - len(generic_rows) - len(manual_rows)))
        for start in range(0, len(hyp_mixing), _BATCH):
            stop = start + _BATCH
            projected = hyp_mixing[start:stop] @ uv_n[subset].astype(np.float32)  # (H, M, 2)
            if len(generic_rows) < m:
                scores[start:stop] += nearest(projected[:, generic_rows]).sum(axis=1)
                offset = projected[:, manual_rows] - uv_n[manual_cols]
                scores[start:stop] += np.minimum(np.sum(offset**2, axis=2), gate2).sum(axis=1)
            else:
                scores[start:stop] += nearest(projected).sum(axis=1)
        best = np.argsort(scores, kind="stable")[:keep_per_subset]
        projected = hyp_mixing[best].astype(np.float64) @ uv_n[subset]
        d2 = np.sum((projected[:, :, None, :] - uv_n[None, None]) ** 2, axis=3)
        assignments = _gated_assignments(d2, gate2, allowed, forced, greedy=True)
        distinct = _distinct(d2, assignments) | forced.any(axis=1)
        for assignment, trusted in zip(assignments, distinct):
            found.setdefault(assignment.tobytes(), (assignment, trusted))
    if not found:
        return np.empty((0, m), dtype=np.intp), np.empty((0, m), dtype=bool)
    assignments, trusted = zip(*found.values())
    return np.array(assignments, dtype=np.intp), np.array(trusted)


def _refine(
    xyz_h: np.ndarray,
    uv_n: np.ndarray,
    assignment: np.ndarray,
    trusted: np.ndarray,
    allowed: np.ndarray,
    forced: np.ndarray,
    gates_n: Sequence[float],
    max_candidates: int,
    *,
    robust: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Iterate DLT fit -> project -> gated re-match over all candidates.

    Each fit but the last uses only the distinct matches
    (:func:`_distinct`) when at least 7 are, all matches otherwise, and of
    those leaves out the points whose deleted residual
    (:func:`_fit_dlt_batch`) exceeds 3 times the candidate's median (and
    a quarter of the final gate). With ``robust=False`` every fit uses all
    matches (to test a deliberately added one). After each re-match only the
    ``max_candidates`` best by the gated cost ``sum_j min(r_j^2, g^2)`` go on.

    Returns
    -------
    assignment : ndarray of shape (C, M), int
    residual2 : ndarray of shape (C, M)
        Squared residual (normalised units) of matched points, inf unmatched.
    valid : ndarray of shape (C,), bool
        Conditioned and right-handed.
    p : ndarray of shape (C, 3, 4)
    """
    floor = (gates_n[-1] / 4.0) ** 2
    for gate_n in gates_n:
        matched = assignment >= 0
        use = matched
        if robust:
            enough = trusted.sum(axis=1, keepdims=True) >= _MIN_DLT_POINTS + 1
            use = np.where(enough, trusted, matched)
            _, _, deleted = _fit_dlt_batch(xyz_h, uv_n, assignment, use)
            counted = np.isfinite(deleted).any(axis=1)
            typical = np.full(len(deleted), np.inf)
            typical[counted] = np.nanmedian(deleted[counted], axis=1)
            keep = ~(deleted > np.maximum(9.0 * typical, floor)[:, None])
            fewer = use & keep
            use = np.where(fewer.sum(axis=1, keepdims=True) > _MIN_DLT_POINTS, fewer, use)
        p, conditioned, _ = _fit_dlt_batch(xyz_h, uv_n, assignment, use)
        projected, _ = _project_batch(p, xyz_h)
        d2 = np.sum((projected[:, :, None, :] - uv_n[None, None]) ** 2, axis=3)
        d2 = np.where(np.isfinite(d2), d2, np.inf)
        assignment[conditioned] = _gated_assignments(
            d2[conditioned], gate_n**2, allowed, forced)
        trusted = _distinct(d2, assignment) | forced.any(axis=1)
        own = np.take_along_axis(d2, np.maximum(assignment, 0)[..., None], axis=2)[..., 0]
        cost = np.where(assignment >= 0, np.minimum(own, gate_n**2), gate_n**2).sum(axis=1)
        cost[~conditioned] = np.inf
        best = np.argsort(cost, kind="stable")[:max_candidates]
        best = best[np.isfinite(cost[best])] if np.isfinite(cost[best]).any() else best
        assignment, trusted = assignment[best], trusted[best]
        assignment, first = np.unique(assignment, axis=0, return_index=True)
        trusted = trusted[first]
    p, conditioned, _ = _fit_dlt_batch(xyz_h, uv_n, assignment)
    projected, depth = _project_batch(p, xyz_h)
    matched = assignment >= 0
    target = uv_n[np.where(matched, assignment, 0)]
    residual2 = np.where(matched, np.sum((projected - target) ** 2, axis=2), np.inf)
    residual2 = np.where(np.isnan(residual2), np.inf, residual2)
    valid = conditioned & _right_handed(p, depth, matched)
    return assignment, residual2, valid, p


def _grow(
    xyz_h: np.ndarray,
    uv_n: np.ndarray,
    assignment: np.ndarray,
    cost: np.ndarray,
    allowed: np.ndarray,
    reach_n: float,
    top: int,
) -> np.ndarray:
    """Variants of the best candidates with one more structure point matched.

    A DLT fitted to 7 or 8 points of an unlucky (near-degenerate) subset can
    predict a further bead tens of pixels off, so the gated re-match never
    takes it although the assignment with it fits far better. Each variant
    gives one unmatched structure point of one of the ``top`` candidates its
    nearest free admissible image point within ``reach_n``; the caller
    refits them with every match used and lets the cost decide.

    Parameters
    ----------
    xyz_h : ndarray of shape (M, 4)
    uv_n : ndarray of shape (N, 2)
    assignment : ndarray of shape (C, M), int
    cost : ndarray of shape (C,)
        Gated cost, inf for invalid candidates.
    allowed : ndarray of shape (M, N), bool
    reach_n : float
        How far (normalised units) from its prediction a point may be taken.
    top : int

    Returns
    -------
    ndarray of shape (V, M), int
    """
    best = np.argsort(cost, kind="stable")[:top]
    best = best[np.isfinite(cost[best])]
    base = assignment[best]
    p, _, _ = _fit_dlt_batch(xyz_h, uv_n, base)
    projected, _ = _project_batch(p, xyz_h)
    d2 = np.sum((projected[:, :, None, :] - uv_n[None, None]) ** 2, axis=3)
    used = np.zeros((len(base), len(uv_n)), dtype=bool)
    rows, cols = np.nonzero(base >= 0)
    used[rows, base[rows, cols]] = True
    d2 = np.where(allowed[None] & ~used[:, None, :] & np.isfinite(d2), d2, np.inf)
    nearest = d2.argmin(axis=2)
    reachable = (base < 0) & (np.take_along_axis(d2, nearest[..., None], axis=2)[..., 0]
                              <= reach_n**2)
    candidate, point = np.nonzero(reachable)
    variants = base[candidate].copy()
    variants[np.arange(len(candidate)), point] = nearest[candidate, point]
    return variants


def _conflicts(winner: np.ndarray, others: np.ndarray) -> np.ndarray:
    """True where an assignment labels some image point differently from the winner.

    Parameters
    ----------
    winner : ndarray of shape (M,), int
    others : ndarray of shape (C, M), int

    Returns
    -------
    ndarray of shape (C,), bool
    """
    both = (winner >= 0)[None] & (others >= 0)
    differ = np.any(both & (others != winner[None]), axis=1)
    # the same image point used for another structure point
    uses_winner_point = np.isin(others, winner[winner >= 0]) & (others != winner[None])
    return differ | np.any(uses_winner_point & (others >= 0), axis=1)


@dataclass(frozen=True, eq=False)
class _Scores:
    """Refined candidates ranked (see :func:`_score`)."""

    best: int
    rivals: np.ndarray  # (R,) indices of conflicting valid candidates, best first
    footing: np.ndarray  # (C,) RMS px on the winner's footing
    fit_rms: np.ndarray  # (C,) plain RMS px over each one's matched points
    n_matched: np.ndarray  # (C,) int


def _score(
    assignment: np.ndarray, residual_px2: np.ndarray, valid: np.ndarray, gate_px: float
) -> _Scores:
    """Rank refined assignments by their gated cost and put rivals on one footing.

    Parameters
    ----------
    assignment : ndarray of shape (C, M), int
    residual_px2 : ndarray of shape (C, M)
        Squared residual, px^2, inf where unmatched.
    valid : ndarray of shape (C,), bool
    gate_px : float

    Returns
    -------
    _Scores

    Notes
    -----
    The cost ``sum_j min(r_j^2, g^2)`` counts an unmatched structure point as
    off by the gate ``g``. To compare a rival with the winner (``n_w`` matched,
    ``u_w`` unmatched) its cost is turned into the RMS it would leave on the
    winner's ``n_w`` points: ``sqrt((cost - g^2 u_w) / n_w)``; for the winner
    that is its own RMS, and a rival matching fewer points pays ``g`` for each.
    """
    gate2 = gate_px**2
    matched = assignment >= 0
    n_matched = matched.sum(axis=1)
    cost = np.where(valid, np.minimum(residual_px2, gate2).sum(axis=1), np.inf)
    fit_rms = np.sqrt(np.where(matched, residual_px2, 0.0).sum(axis=1) / np.maximum(n_matched, 1))
    order = np.argsort(cost, kind="stable")
    best = int(order[0])
    n_w = max(int(n_matched[best]), 1)
    unmatched_w = assignment.shape[1] - n_matched[best]
    footing = np.sqrt(np.maximum(cost - gate2 * unmatched_w, 0.0) / n_w)
    others = order[1:]
    rivals = others[_conflicts(assignment[best], assignment[others]) & valid[others]]
    return _Scores(best=best, rivals=rivals, footing=footing, fit_rms=fit_rms,
                   n_matched=n_matched)


def identify_control_points(
    image_points,
    structure,
    *,
    fixed: Mapping[str, tuple[float, float]] | None = None,
    max_rms_px: float = 2.0,
    min_ratio: float = 3.0,
    gate_px: float = 6.0,
    noise_floor_px: float = 0.15,
    camera_name: str | None = None,
    frame: int = 0,
    min_matched: int | None = None,
    n_subsets: int = 24,
    keep_per_subset: int = 80,
    max_candidates: int = 300,
    max_points: int = 40,
) -> Identification:
    """Decide which image point is which control point, with no help.

    Parameters
    ----------
    image_points : array_like of shape (N, 2)
        Candidate bead positions in one camera (e.g. the static
        constellation's ``uv``), px. Spurious points (targets, reflections)
        are allowed, and beads may be missing.
    structure : Structure
        ``names`` (M,) and ``points`` (M, 3) in the structure's unit, at
        least 6 points not all coplanar.
    fixed : mapping of str to (u, v), optional
        Manual correspondences from the corrections file (SPEC section 4):
        ``{"CP1": (412.5, 233.0)}`` places CP1 there (a detection within
        ``gate_px / 2`` of it is taken as the same bead); ``(nan, nan)`` says
        the point is not visible. Manual points always win.
    max_rms_px : float, default 2.0
        Largest acceptable RMS reprojection residual of the winner, px.
    min_ratio : float, default 3.0
        The best conflicting assignment must leave at least this many times
        the winner's RMS (floored at ``noise_floor_px``).
    gate_px : float, default 6.0
        Final matching gate, px: a projected structure point farther than this
        from every image point is unmatched, and costs ``gate_px**2``.
    noise_floor_px : float, default 0.15
        RMS below which two fits are not told apart (guards against
        near-exact fits of few points).
    camera_name : str, optional
        Camera name (SPEC section 2) for error messages and the suggested
        corrections rows; without it messages carry no camera prefix and the
        rows say ``CAMERA``.
    frame : int, default 0
        Frame number for the suggested corrections rows.
    min_matched : int, optional
        Fewest matched control points accepted (manual points count); default
        ``min(7, M)``. Six points leave one redundant equation, so almost any
        assignment of 6 of 12 beads fits and the residual cannot tell right
        from wrong (``docs/control-points.md``); each point beyond adds two.
    n_subsets : int, default 24
        Image 4-subsets used to make hypotheses.
    keep_per_subset : int, default 80
        Hypotheses per subset carried into DLT refinement.
    max_candidates : int, default 300
        Candidates kept between refinement iterations.
    max_points : int, default 40
        More image points than this is refused (clean the detections first).

    Returns
    -------
    Identification

    Raises
    ------
    InputError
        Malformed arguments.
    CalibrationError
        Too few, collinear or too many points; the best assignment matches
        fewer than ``min_matched`` points or leaves more than ``max_rms_px``;
        or the assignment is ambiguous (the message names the best
        candidates, how they differ, and the corrections rows that settle it).

    Notes
    -----
    The search and the decision rule are described in the module docstring
    and, with measured success rates, in ``docs/control-points.md``. Time is
    about 0.35 s for the 12-point thesis structure on one unloaded core and
    grows as ``M (M-1) (M-2) (M-3)`` with the number of structure points.

    Examples
    --------
    >>> from solver.structure import THESIS_STRUCTURE
    >>> found = identify_control_points(constellation.uv, THESIS_STRUCTURE,
    ...                                 camera_name="cam1")  # doctest: +SKIP
    >>> found.uv[THESIS_STRUCTURE.index("CP6")]  # doctest: +SKIP
    """
    names = tuple(structure.names)
    xyz = np.asarray(structure.points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    if img.size == 0:
        img = img.reshape(0, 2)
    where = "identify_control_points" if camera_name is None else \
        f"{camera_name}: identify_control_points"
    label = camera_name or "CAMERA"
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(xyz) != len(names):
        raise InputError(
            f"{where}: structure points must have shape ({len(names)}, 3), got {xyz.shape}."
        )
    if not np.isfinite(xyz).all():
        raise InputError(f"{where}: structure points have NaN or inf; fix the structure file.")
    if img.ndim != 2 or img.shape[1] != 2:
        raise InputError(f"{where}: image_points must have shape (N, 2), got {img.shape}.")
    if not np.isfinite(img).all():
        raise InputError(f"{where}: image_points have NaN or inf; pass only detected points.")
    if not (max_rms_px > 0 and min_ratio >= 1 and gate_px > 0 and noise_floor_px >= 0):
        raise InputError(
            f"{where}: need max_rms_px > 0, min_ratio >= 1, gate_px > 0, "
            f"noise_floor_px >= 0; got {max_rms_px}, {min_ratio}, {gate_px}, {noise_floor_px}."
        )
    if len(img) > max_points:
        raise CalibrationError(
            f"{where}: {len(img)} candidate points in frame {frame}, more than "
            f"{max_points}; keep only the static constellation (static_constellation) "
            "or raise max_points."
        )

    points, original, allowed, manual, _ = _prepare_fixed(
        names, img, fixed, gate_px / 2.0)
    m = len(names)
    forced = allowed & manual[:, None]
    if len(points) < _MIN_DLT_POINTS:
        raise CalibrationError(
            f"{where}: only {len(points)} candidate points in frame {frame}, a DLT "
            f"needs {_MIN_DLT_POINTS}; make the structure's beads visible or place "
            f"them in the corrections file ('{label},{frame},{names[0]},u,v')."
        )

    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if singular[-1] <= 1e-6 * max(singular[0], 1e-300):
        raise CalibrationError(
            f"{where}: the {len(points)} candidate points in frame {frame} are collinear "
            f"or coincide, so they cannot be the structure's beads; check the detections "
            f"or place control points in the corrections file ('{label},{frame},"
            f"{names[0]},u,v')."
        )
    centre_3d, scale_3d = _similarity(xyz)
    centre_2d, scale_2d = _similarity(points)
    xyz_n = (xyz - centre_3d) * scale_3d
    uv_n = (points - centre_2d) * scale_2d
    xyz_h = np.column_stack([xyz_n, np.ones(m)])
    gate_n = gate_px * scale_2d

    # Gate for the affine stage: perspective makes a 4-point affine camera
    # miss the other points by a fraction of the constellation's size.
    affine_gate_n = max(0.25, 2.0 * gate_n)
    initial, trusted = _hypotheses(
        xyz_n, uv_n, allowed, forced, n_subsets=n_subsets,
        keep_per_subset=keep_per_subset, gate_n=affine_gate_n,
    )
    gates = [*np.geomspace(affine_gate_n, gate_n, 4), gate_n]
    assignment, residual2, valid, _ = _refine(
        xyz_h, uv_n, initial, trusted, allowed, forced, gates, max_candidates)
    for _ in range(2):
        gated = np.where(valid, np.minimum(residual2, gate_n**2).sum(axis=1), np.inf)
        variants = _grow(xyz_h, uv_n, assignment, gated, allowed, 2 * affine_gate_n, top=8)
        if len(variants) == 0:
            break
        grown = _refine(xyz_h, uv_n, variants, variants >= 0, allowed, forced,
                        [gate_n, gate_n], max_candidates, robust=False)
        assignment, first = np.unique(np.concatenate([assignment, grown[0]]), axis=0,
                                      return_index=True)
        residual2 = np.concatenate([residual2, grown[1]])[first]
        valid = np.concatenate([valid, grown[2]])[first]
    if not valid.any():
        raise CalibrationError(
            f"{where}: no assignment of the {len(points)} points in frame {frame} to "
            f"the structure gives a valid DLT; check the structure file, or place "
            f"at least 6 control points in the corrections file "
            f"('{label},{frame},{names[0]},u,v')."
        )

    scored = _score(assignment, residual2 / scale_2d**2, valid, gate_px)
    winner = assignment[scored.best]
    n_w = int(scored.n_matched[scored.best])
    runner_up = scored.rivals[0] if len(scored.rivals) else None
    # A rival matching nothing leaves exactly the gate on the winner's footing,
    # which bounds every rival's figure; it stands in when none was found.
    runner_up_rms = float(scored.footing[runner_up]) if runner_up is not None else gate_px
    candidates = tuple(
        Candidate(
            assignment=tuple(int(original[i]) if i >= 0 else -1 for i in assignment[c]),
            rms=float(scored.footing[c]),
            fit_rms=float(scored.fit_rms[c]),
            n_matched=int(scored.n_matched[c]),
            differences="" if c == scored.best else _describe_differences(
                names, winner, assignment[c]),
        )
        for c in [scored.best, *scored.rivals[:4]]
    )

    uv = np.full((m, 2), np.nan)
    uv[winner >= 0] = points[winner[winner >= 0]]
    camera = calibrate_dlt(xyz, uv)
    rms = camera.rms
    image_index = np.where(winner >= 0, original[np.maximum(winner, 0)], -1)
    logger.info(
        "%s frame %d: %d of %d control points matched, RMS %.3g px, runner-up %.3g px "
        "(%d refined candidates)", where, frame, n_w, m, rms, runner_up_rms,
        len(assignment),
    )

    hint = f"place control points in the corrections file ('{label},{frame},{names[0]},u,v')"
    if min_matched is None:
        min_matched = min(7, m)
    if n_w < max(min_matched, _MIN_DLT_POINTS):
        raise CalibrationError(
            f"{where}: best assignment in frame {frame} matches only {n_w} of {m} control "
            f"points (at least {min_matched} needed to check an assignment); make more "
            f"beads visible or {hint}."
        )
    if rms > max_rms_px:
        raise CalibrationError(
            f"{where}: best assignment in frame {frame} matches {n_w} of {m} control "
            f"points with {rms:.2f} px RMS (limit {max_rms_px:g} px); check the beads' "
            f"detections (a bead merged with another spot?) or {hint}."
        )
    if runner_up is not None and runner_up_rms < min_ratio * max(rms, noise_floor_px):
        disputed = [j for j in range(m) if winner[j] >= 0 and not manual[j]
                    and assignment[runner_up][j] != winner[j]]
        rows = "; ".join(
            f"'{label},{frame},{names[j]},{uv[j, 0]:.2f},{uv[j, 1]:.2f}'"
            for j in (disputed or list(np.flatnonzero(winner >= 0)))[:2])
        prefix = "" if camera_name is None else f"{camera_name}: "
        raise CalibrationError(
            f"{prefix}control points ambiguous in frame {frame}: best "
            f"assignment {rms:.2f} px RMS, next {runner_up_rms:.2f} px "
            f"({candidates[1].differences}); add rows such as {rows} (each the "
            f"point's true name and position) to the corrections file to settle it."
        )
    return Identification(
        names=names,
        uv=uv,
        camera=camera,
        rms=rms,
        runner_up_rms=runner_up_rms,
        matched=winner >= 0,
        manual=manual & (winner >= 0),
        image_index=np.where(manual, -1, image_index),
        candidates=candidates,
    )
