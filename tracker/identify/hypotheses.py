"""Hypotheses: affine cameras from four correspondences, scored in bulk.

Owns the first step of the search (``docs/control-points.md``): well-spread
image 4-subsets, each paired with every ordered non-coplanar 4-tuple of
structure points, give affine cameras; each is scored by the truncated
squared distance of every projected structure point to its nearest image
point, and the best become initial assignments. In a cluttered image,
hypotheses also come from its densest neighbourhoods (:func:`_regions`).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import cKDTree

from solver.dlt import MIN_CONTROL_POINTS
from solver.errors import CalibrationError
from tracker.identify.geometry import (
    _distinct,
    _gated_assignments,
    _image_subsets,
    _similarity,
    _structure_tuples,
)

#: Hypotheses evaluated per numpy batch (bounds the (H, M, 2) arrays to a few MB).
_BATCH = 20000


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
        if len(members) < MIN_CONTROL_POINTS:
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
