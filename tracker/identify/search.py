"""The search for assignments: hypotheses, refinement, growth and ranking."""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from solver.errors import CalibrationError, InputError
from tracker.identify.geometry import (
    _BATCH,
    _MIN_DLT_POINTS,
    _distinct,
    _fit_dlt_batch,
    _gated_assignments,
    _image_subsets,
    _project_batch,
    _right_handed,
    _similarity,
    _structure_tuples,
)

logger = logging.getLogger(__name__)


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


@functools.lru_cache(maxsize=4)
def _structure_mixing(xyz_n_bytes: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The structure's usable 4-tuples (H, 4) and mixing matrices (H, M, 4), float32.

    Row ``j`` of a tuple's mixing matrix is ``[X_j, 1] inv([X_t, 1])``: times
    an image subset's (4, 2) points it is the affine projection of point
    ``j``. Kept for the last few structures (one per camera's call, or per
    neighbourhood of a cluttered image, would otherwise repeat it).
    """
    xyz_n = np.frombuffer(xyz_n_bytes, dtype=np.float64).reshape(-1, 3)
    tuples, inverse = _structure_tuples(xyz_n)
    xyz_h = np.column_stack([xyz_n, np.ones(len(xyz_n))])
    mixing = (xyz_h @ inverse).astype(np.float32)  # ranking only: float32 halves the traffic
    tuples.setflags(write=False)
    mixing.setflags(write=False)
    return tuples, mixing


def _hypotheses(
    xyz_n: np.ndarray,
    uv_n: np.ndarray,
    allowed: np.ndarray,
    forced: np.ndarray,
    *,
    n_subsets: int,
    keep_per_subset: int,
    gate_n: float,
    core: np.ndarray | None = None,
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
    core : ndarray of int, optional
        The image points the 4-subsets are drawn from (default: all).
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
    tuples, mixing = _structure_mixing(np.ascontiguousarray(xyz_n, dtype=np.float64).tobytes())
    if len(tuples) == 0:
        raise CalibrationError(
            "the structure has no 4 non-coplanar points; a DLT needs control points off "
            "a single plane: fix the structure file."
        )
    m = len(xyz_n)
    gate2 = gate_n**2
    manual_rows = np.flatnonzero(forced.any(axis=1))
    manual_cols = forced[manual_rows].argmax(axis=1)
    generic_rows = np.flatnonzero(allowed.any(axis=1) & ~forced.any(axis=1))
    generic_cols = allowed[generic_rows].any(axis=0) if len(generic_rows) else \
        np.zeros(len(uv_n), dtype=bool)
    nearest = _NearestGrid(uv_n[generic_cols], gate_n)
    found: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    core = np.arange(len(uv_n)) if core is None else np.asarray(core, dtype=np.intp)
    for subset in core[_image_subsets(uv_n[core], n_subsets)]:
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
    gate: float  # px: the footing of a rival that matches nothing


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
                   n_matched=n_matched, gate=gate_px)


def _regions(uv: np.ndarray, m: int, size: int, count: int) -> list[np.ndarray]:
    """Compact neighbourhoods of the image points that may hold the structure.

    The structure's beads are ``m`` points close together; clutter (posters'
    highlights, objects on shelves) is spread over the room. Each point's
    ``size`` nearest neighbours form a neighbourhood, ranked by the radius
    that holds ``m`` of them (the densest first); a neighbourhood sharing
    more than three quarters of its points with one already taken is
    skipped.

    Parameters
    ----------
    uv : ndarray of shape (N, 2)
        Image points, px.
    m : int
        Number of structure points.
    size : int
        Points per neighbourhood (at least ``m``).
    count : int
        Most neighbourhoods returned.

    Returns
    -------
    list of ndarray of int
        Each an index array into ``uv`` of length ``min(size, N)``, nearest
        to the seed first (the seed itself leads).
    """
    size = min(size, len(uv))
    distance, index = cKDTree(uv).query(uv, k=size)
    radius = distance[:, min(m, size) - 1]
    taken: list[np.ndarray] = []
    for seed in np.argsort(radius, kind="stable"):
        members = index[seed]
        if any(np.intersect1d(members, other).size > 0.75 * size for other in taken):
            continue
        taken.append(members)
        if len(taken) == count:
            break
    return taken


def _regional_hypotheses(
    xyz_n: np.ndarray,
    points: np.ndarray,
    allowed: np.ndarray,
    forced: np.ndarray,
    *,
    gate_px: float,
    region_size: int,
    n_regions: int,
    n_subsets: int,
    keep_per_subset: int,
) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`_hypotheses` within each of :func:`_regions`, in the caller's indices.

    Scoring a hypothesis against every point of a cluttered image lets a
    wrong camera collect clutter inside its (wide, affine) gate; within a
    neighbourhood the gate is set by the neighbourhood's own size, and the
    4-subsets are drawn from its core, the ``M`` points nearest its seed
    (the structure's beads are where the image is densest).

    Parameters
    ----------
    xyz_n : ndarray of shape (M, 3)
        Normalised structure points.
    points : ndarray of shape (N, 2)
        Image points, px (manual ones included: they join every region).
    allowed, forced : ndarray of shape (M, N), bool
    gate_px : float
        Final matching gate, px.
    region_size, n_regions, n_subsets, keep_per_subset : int

    Returns
    -------
    assignment : ndarray of shape (C, M), int
        Index into ``points`` per structure point, -1 unmatched.
    trusted : ndarray of shape (C, M), bool
    affine_gate_px : float
        The affine stage's gate, px (median over the regions).
    """
    m = len(xyz_n)
    manual_cols = np.flatnonzero(forced.any(axis=0))
    generic = np.setdiff1d(np.arange(len(points)), manual_cols)
    found: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    gates = []
    for region in _regions(points[generic], m, region_size, n_regions):
        members = np.concatenate([generic[region], manual_cols])
        core = np.concatenate([np.arange(min(m, len(region))),
                               len(region) + np.arange(len(manual_cols))])
        if len(members) < _MIN_DLT_POINTS:
            continue
        centre, scale = _similarity(points[members])
        affine_gate_n = max(0.25, 2.0 * gate_px * scale)
        gates.append(affine_gate_n / scale)
        local, trusted = _hypotheses(
            xyz_n, (points[members] - centre) * scale, allowed[:, members], forced[:, members],
            n_subsets=n_subsets, keep_per_subset=keep_per_subset, gate_n=affine_gate_n,
            core=core)
        mapped = np.where(local >= 0, members[np.maximum(local, 0)], -1)
        for assignment, trust in zip(mapped, trusted):
            found.setdefault(assignment.tobytes(), (assignment, trust))
    if not found:
        return np.empty((0, m), dtype=np.intp), np.empty((0, m), dtype=bool), 2.0 * gate_px
    assignment, trusted = zip(*found.values())
    return np.array(assignment, dtype=np.intp), np.array(trusted), float(np.median(gates))


def _leave_worst_out(
    xyz_h: np.ndarray, uv_n: np.ndarray, assignment: np.ndarray, gate_n: float,
    protected: np.ndarray | None = None, n_drop: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each assignment refitted without its ``n_drop`` worst points, and its gated cost.

    A bead detected a few pixels off (its image merged with a poster's spot)
    raises the true assignment's residual until a rotated rival looks nearly
    as good; without that bead the true fit is clean again, while a
    rotation's misfit, spread over many beads, stays. Each candidate drops,
    one at a time, the matched point with the largest deleted residual
    (:func:`_fit_dlt_batch`) under the fit without the ones already dropped,
    so winner and rivals are judged alike.

    Parameters
    ----------
    xyz_h : ndarray of shape (M, 4)
    uv_n : ndarray of shape (N, 2)
    assignment : ndarray of shape (C, M), int
    gate_n : float
        Final gate, normalised units.
    protected : ndarray of shape (M,), bool, optional
        Structure points never dropped (placed by hand: the corrections file wins).
    n_drop : int, default 1

    Returns
    -------
    cost : ndarray of shape (C,)
        ``sum_j min(r_j^2, g^2)`` over the structure points but the dropped
        ones (an unmatched point costs ``g^2``), normalised units; inf where
        the candidate has too few redundant points to drop or the refit is
        invalid.
    dropped : ndarray of shape (C, n_drop), int
        The structure points left out, -1 where none.
    residual2 : ndarray of shape (C, M)
        Squared residuals under the refit (the dropped points' included),
        inf where unmatched.
    """
    c, m = assignment.shape
    matched = assignment >= 0
    use = matched.copy()
    dropped = np.full((c, n_drop), -1, dtype=np.intp)
    droppable = np.ones(c, dtype=bool)
    for k in range(n_drop):
        _, _, deleted = _fit_dlt_batch(xyz_h, uv_n, assignment, use)
        if protected is not None:
            deleted = np.where(protected[None], np.nan, deleted)
        droppable &= np.isfinite(deleted).any(axis=1)
        worst = np.argmax(np.where(np.isfinite(deleted), deleted, -1.0), axis=1)
        dropped[droppable, k] = worst[droppable]
        use[np.flatnonzero(droppable), worst[droppable]] = False
    p, conditioned, _ = _fit_dlt_batch(xyz_h, uv_n, assignment, use)
    projected, depth = _project_batch(p, xyz_h)
    target = uv_n[np.maximum(assignment, 0)]
    residual2 = np.where(matched, np.sum((projected - target) ** 2, axis=2), np.inf)
    residual2 = np.where(np.isnan(residual2), np.inf, residual2)
    counted = use | ~matched
    cost = np.where(counted, np.minimum(residual2, gate_n**2), 0.0).sum(axis=1)
    ok = droppable & conditioned & _right_handed(p, depth, use)
    return np.where(ok, cost, np.inf), np.where(droppable[:, None], dropped, -1), residual2
