"""Which image point is which control point: the entry point and its inputs.

Owns :func:`identify_control_points`: the arguments checked, the image
points worth searching chosen (:func:`_most_bead_like`), the corrections
file's placed beads merged in (:func:`_prepare_fixed`), then either the
calibration from six or more placed beads (:mod:`.placed`) or the search
(:mod:`.hypotheses`, :mod:`.refine`) and the decision (:mod:`.decide`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from functools import partial

import numpy as np
from scipy.spatial import cKDTree

from solver.dlt import MIN_CONTROL_POINTS
from solver.errors import CalibrationError, InputError
from tracker.identify.decide import _decide, _Rules
from tracker.identify.distorted import _identify_distorted, _Problem
from tracker.identify.placed import identify_from_placed
from tracker.identify.refine import _search
from tracker.identify.results import Identification

#: A point whose bead-likeness is below this share of the m-th best point's
#: is not searched (a bead seen in only half the frames keeps about half).
_PRIORITY_SHARE = 0.4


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
    priority=None,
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
        ``min(7, M)``, and ``min(9, M)`` among more than ``M + 6`` candidates.
        Six points leave one redundant equation, so almost any
        assignment of 6 of 12 beads fits and the residual cannot tell right
        from wrong (``docs/control-points.md``); each point beyond adds two.
    n_subsets : int, default 24
        Image 4-subsets used to make hypotheses.
    keep_per_subset : int, default 80
        Hypotheses per subset carried into DLT refinement.
    max_candidates : int, default 300
        Candidates kept between refinement iterations.
    max_points : int, default 40
        At most this many image points are searched: beyond it the least
        bead-like are dropped (lowest ``priority``, else the points in the
        sparsest surroundings); placed points are always kept.
    priority : array_like of shape (N,), optional
        How bead-like each image point is (larger is more; e.g. from
        :func:`tracker.identify.candidates.bead_likeness`); used only to drop
        points beyond ``max_points``.

    Returns
    -------
    Identification

    Raises
    ------
    InputError
        Malformed arguments.
    CalibrationError
        Too few or collinear points; the best assignment matches
        fewer than ``min_matched`` points or leaves more than ``max_rms_px``;
        or the assignment is ambiguous (the message names the best
        candidates, how they differ, and the corrections rows that settle it).

    Notes
    -----
    With six or more points placed in ``fixed`` no search is made: the
    placed points calibrate the camera and detections join where it
    projects their bead within ``gate_px / 2`` (:mod:`.placed`). Otherwise
    hypotheses (:mod:`.hypotheses`) are refined (:mod:`.refine`) and judged
    (:mod:`.decide`), as ``docs/control-points.md`` describes with the
    measured success rates; with more than ``M + 6`` image points the
    hypotheses also come from compact neighbourhoods of the image (clutter
    spread over a room cannot spoil them). Time grows as
    ``M (M-1) (M-2) (M-3)`` with the number of structure points (figures in
    ``docs/control-points.md``).

    Examples
    --------
    >>> from solver.structure import THESIS_STRUCTURE
    >>> found = identify_control_points(constellation.uv, THESIS_STRUCTURE,
    ...                                 camera_name="cam1")  # doctest: +SKIP
    >>> found.uv[THESIS_STRUCTURE.index("CP6")]  # doctest: +SKIP
    """
    names = tuple(structure.names)
    xyz = np.asarray(structure.points, dtype=np.float64)
    img = _checked_points(image_points, xyz, names, max_rms_px, min_ratio, gate_px,
                          noise_floor_px)
    label = camera_name or "CAMERA"
    prefix = "" if camera_name is None else f"{camera_name}: "
    hint = (f"place control points in the corrections file (rows such as "
            f"'{label},{frame},{names[0]},u,v')")
    keep = _most_bead_like(img, priority, fixed, len(names), max_points, gate_px / 2.0)
    points, original, allowed, manual, hidden = _prepare_fixed(names, img[keep], fixed,
                                                               gate_px / 2.0)
    original = np.array([keep[i] if i >= 0 else -1 for i in original], dtype=np.intp)
    m = len(names)
    if manual.sum() >= MIN_CONTROL_POINTS:
        n_detected = int((original >= 0).sum())
        placed_uv = np.full((m, 2), np.nan)
        placed_uv[manual] = points[n_detected + np.arange(manual.sum())]
        found = identify_from_placed(names, xyz, points[:n_detected], placed_uv, hidden,
                                     gate_px=gate_px / 2.0, max_rms_px=max_rms_px,
                                     label=label, frame=frame)
        index = np.asarray(found.image_index)
        return replace(found, image_index=np.where(index >= 0, original[np.maximum(index, 0)],
                                                   -1))
    if len(points) < MIN_CONTROL_POINTS:
        raise CalibrationError(
            f"{prefix}only {len(points)} bead candidates in the calibration frames, a DLT "
            f"needs {MIN_CONTROL_POINTS}; make the structure's beads visible or {hint}."
        )
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if singular[-1] <= 1e-6 * max(singular[0], 1e-300):
        raise CalibrationError(
            f"{prefix}the {len(points)} bead candidates in the calibration frames are "
            f"collinear or coincide, so they cannot be the structure's beads; {hint}."
        )
    search = _search(xyz, points, allowed, allowed & manual[:, None], gate_px=gate_px,
                     n_subsets=n_subsets, keep_per_subset=keep_per_subset,
                     max_candidates=max_candidates)
    if not search.valid.any():
        raise CalibrationError(
            f"{prefix}no assignment of the {len(points)} bead candidates to the structure "
            f"gives a valid camera; check the structure file, or place at least 6 control "
            f"points in the corrections file (rows such as '{label},{frame},{names[0]},u,v')."
        )
    if min_matched is None:
        # Among many spurious points a wrong assignment of 7 can fit by chance
        # (seen in the benchmark); with 9 (7 redundant equations) it does not.
        min_matched = min(m, 9) if len(points) > m + 6 else min(7, m)
    rules = _Rules(max_rms_px, min_ratio, noise_floor_px, min_matched)
    messages = dict(label=label, prefix=prefix, frame=frame, hint=hint)
    # A refusal (or a doubtful acceptance) may be a wide lens's doing: judged through one.
    problem = _Problem(xyz, names, points, original, manual, allowed, allowed & manual[:, None],
                       rules, gate_px, dict(n_subsets=n_subsets, keep_per_subset=keep_per_subset,
                                            max_candidates=max_candidates), messages)
    retry = partial(_identify_distorted, search=search, problem=problem)
    return _decide(search, xyz, names, points, original, manual, rules, gate_px, **messages,
                   retry=retry)


def _checked_points(image_points, xyz, names, max_rms_px, min_ratio, gate_px,
                    noise_floor_px) -> np.ndarray:
    """The image points as an (N, 2) float array, the arguments checked."""
    where = "identify_control_points"
    img = np.asarray(image_points, dtype=np.float64)
    if img.size == 0:
        img = img.reshape(0, 2)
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
    return img


def _most_bead_like(img: np.ndarray, priority, fixed, m: int, max_points: int,
                    snap_px: float) -> np.ndarray:
    """Indices (sorted) of the at most ``max_points`` image points worth searching.

    With a ``priority``, points scoring below ``_PRIORITY_SHARE`` of the
    ``m``-th best are set aside first (the structure's beads all score alike).

    Without a ``priority`` the points in the densest surroundings (smallest
    radius holding ``m`` points) are kept: the structure's beads stand close
    together, clutter is spread over the room. Detections within ``snap_px``
    of a placed point are kept whatever their rank (the placed point takes
    them over).
    """
    n = len(img)
    keep = np.ones(n, dtype=bool)
    if priority is not None and n > m:
        # The beads are all near the top: far below the m-th best is not one.
        priority = np.asarray(priority, dtype=np.float64).reshape(n)
        keep = priority >= _PRIORITY_SHARE * np.sort(priority)[::-1][m - 1]
    if keep.sum() > max_points:
        if priority is not None:
            rank = -priority
        else:
            distance, _ = cKDTree(img).query(img, k=min(m, n))
            rank = distance[:, -1]
        rank = np.where(keep, rank, np.inf)
        keep = np.zeros(n, dtype=bool)
        keep[np.argsort(rank, kind="stable")[:max_points]] = True
    placed = [v for v in (fixed or {}).values() if np.isfinite(np.asarray(v, float)).all()]
    if placed:
        distance, _ = cKDTree(np.asarray(placed, float).reshape(-1, 2)).query(img, k=1)
        keep |= distance <= snap_px
    return np.flatnonzero(keep)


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
