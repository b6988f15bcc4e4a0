"""Refinement: batched DLT fits, re-matching with a shrinking gate, and growth.

Owns the second step of the search (``docs/control-points.md``): every
hypothesis is matched, fitted by a batched DLT, re-projected and re-matched
while the gate shrinks from the affine stage's to the final one, the best
candidates are grown by the beads their fit left out, and (for the
decision) each can be refitted without its worst points. :func:`_search`
runs hypotheses, refinement and growth and returns the refined candidates
in normalised image units.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.dlt import MIN_CONTROL_POINTS
from solver.dlt_batch import project_batch, right_handed
from tracker.identify.geometry import _distinct, _fit_assignments, _gated_assignments, _similarity
from tracker.identify.hypotheses import _hypotheses, _regional_hypotheses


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
    (:func:`~solver.dlt_batch.fit_dlt_batch`) exceeds 3 times the candidate's median (and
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
            enough = trusted.sum(axis=1, keepdims=True) >= MIN_CONTROL_POINTS + 1
            use = np.where(enough, trusted, matched)
            _, _, deleted = _fit_assignments(xyz_h, uv_n, assignment, use)
            counted = np.isfinite(deleted).any(axis=1)
            typical = np.full(len(deleted), np.inf)
            typical[counted] = np.nanmedian(deleted[counted], axis=1)
            keep = ~(deleted > np.maximum(9.0 * typical, floor)[:, None])
            fewer = use & keep
            use = np.where(fewer.sum(axis=1, keepdims=True) > MIN_CONTROL_POINTS, fewer, use)
        p, conditioned, _ = _fit_assignments(xyz_h, uv_n, assignment, use)
        projected, _ = project_batch(p, xyz_h)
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
    p, conditioned, _ = _fit_assignments(xyz_h, uv_n, assignment)
    projected, depth = project_batch(p, xyz_h)
    matched = assignment >= 0
    target = uv_n[np.where(matched, assignment, 0)]
    residual2 = np.where(matched, np.sum((projected - target) ** 2, axis=2), np.inf)
    residual2 = np.where(np.isnan(residual2), np.inf, residual2)
    valid = conditioned & right_handed(p, depth, matched)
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
    p, _, _ = _fit_assignments(xyz_h, uv_n, base)
    projected, _ = project_batch(p, xyz_h)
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
    (:func:`~solver.dlt_batch.fit_dlt_batch`) under the fit without the ones already dropped,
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
        _, _, deleted = _fit_assignments(xyz_h, uv_n, assignment, use)
        if protected is not None:
            deleted = np.where(protected[None], np.nan, deleted)
        droppable &= np.isfinite(deleted).any(axis=1)
        worst = np.argmax(np.where(np.isfinite(deleted), deleted, -1.0), axis=1)
        dropped[droppable, k] = worst[droppable]
        use[np.flatnonzero(droppable), worst[droppable]] = False
    p, conditioned, _ = _fit_assignments(xyz_h, uv_n, assignment, use)
    projected, depth = project_batch(p, xyz_h)
    target = uv_n[np.maximum(assignment, 0)]
    residual2 = np.where(matched, np.sum((projected - target) ** 2, axis=2), np.inf)
    residual2 = np.where(np.isnan(residual2), np.inf, residual2)
    counted = use | ~matched
    cost = np.where(counted, np.minimum(residual2, gate_n**2), 0.0).sum(axis=1)
    ok = droppable & conditioned & right_handed(p, depth, use)
    return np.where(ok, cost, np.inf), np.where(droppable[:, None], dropped, -1), residual2


@dataclass(frozen=True, eq=False)
class _Search:
    """Refined assignments with their residuals, in normalised image units."""

    xyz_h: np.ndarray  # (M, 4)
    uv_n: np.ndarray  # (N, 2)
    scale: float  # normalised units per px
    assignment: np.ndarray  # (C, M) int
    residual2: np.ndarray  # (C, M)
    valid: np.ndarray  # (C,) bool


def _search(xyz, points, allowed, forced, *, gate_px, n_subsets, keep_per_subset,
            max_candidates, n_regions: int = 4) -> _Search:
    """Hypotheses, refinement and growth (``docs/control-points.md``, steps 1-2)."""
    m = len(xyz)
    centre_3d, scale_3d = _similarity(xyz)
    xyz_n = (xyz - centre_3d) * scale_3d
    xyz_h = np.column_stack([xyz_n, np.ones(m)])
    centre_2d, scale_2d = _similarity(points)
    uv_n = (points - centre_2d) * scale_2d
    # Gate for the affine stage: perspective makes a 4-point affine camera
    # miss the other points by a fraction of the constellation's size.
    affine_gate_n = max(0.25, 2.0 * gate_px * scale_2d)
    initial, trusted = _hypotheses(xyz_n, uv_n, allowed, forced, n_subsets=n_subsets,
                                   keep_per_subset=keep_per_subset, gate_n=affine_gate_n)
    if len(points) > m + 6:
        # Clutter: also hypotheses from compact neighbourhoods of the image.
        local, local_trusted, _ = _regional_hypotheses(
            xyz_n, points, allowed, forced, gate_px=gate_px, region_size=m + 6,
            n_regions=n_regions, n_subsets=max(8, n_subsets // 3),
            keep_per_subset=max(20, keep_per_subset // 2))
        initial, first = np.unique(np.concatenate([initial.reshape(-1, m), local]), axis=0,
                                   return_index=True)
        trusted = np.concatenate([trusted.reshape(-1, m), local_trusted])[first]
    gate_n = gate_px * scale_2d
    if len(initial) == 0:
        empty = np.empty((0, m))
        return _Search(xyz_h, uv_n, scale_2d, initial, empty, np.zeros(0, dtype=bool))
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
    return _Search(xyz_h, uv_n, scale_2d, assignment, residual2, valid)
