"""Which image point is which control point: the decision."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from solver.dlt import DLTCamera, calibrate_dlt, project
from solver.errors import CalibrationError, InputError
from tracker.identify.geometry import _MIN_DLT_POINTS, _describe_differences, _similarity
from tracker.identify.results import Candidate, Identification
from tracker.identify.placed import identify_from_placed
from tracker.identify.search import (
    _grow,
    _hypotheses,
    _leave_worst_out,
    _prepare_fixed,
    _refine,
    _regional_hypotheses,
    _score,
)

logger = logging.getLogger(__name__)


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
        :func:`tracker.identify.bead_candidates`); used only to drop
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
    the search and the decision rule are described in the package docstring
    and, with measured success rates, in ``docs/control-points.md``; with
    more than ``M + 6`` image points the hypotheses come from compact
    neighbourhoods of the image (clutter spread over a room cannot spoil
    them). Time is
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
    if manual.sum() >= _MIN_DLT_POINTS:
        n_detected = int((original >= 0).sum())
        placed_uv = np.full((m, 2), np.nan)
        placed_uv[manual] = points[n_detected + np.arange(manual.sum())]
        found = identify_from_placed(names, xyz, points[:n_detected], placed_uv, hidden,
                                     gate_px=gate_px / 2.0, max_rms_px=max_rms_px,
                                     label=label, frame=frame)
        index = np.asarray(found.image_index)
        return replace(found, image_index=np.where(index >= 0, original[np.maximum(index, 0)],
                                                   -1))
    if len(points) < _MIN_DLT_POINTS:
        raise CalibrationError(
            f"{prefix}only {len(points)} bead candidates in the calibration frames, a DLT "
            f"needs {_MIN_DLT_POINTS}; make the structure's beads visible or {hint}."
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
    return _decide(search, xyz, names, points, original, manual, rules, gate_px,
                   label=label, prefix=prefix, frame=frame, hint=hint)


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


#: At most this many points are left out to judge an ambiguous identification
#: (two beads merged with a poster's spots, say).
_MAX_LEFT_OUT = 2

#: A point is left out of a calibration settled by leaving points out when the
#: others' fit leaves it farther off than this (px) and 5 x their typical residual.
_LEFT_OUT_PX = 3.0

#: A point whose bead-likeness is below this share of the m-th best point's
#: is not searched (a bead seen in only half the frames keeps about half).
_PRIORITY_SHARE = 0.4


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
    """Hypotheses, refinement and growth (see the package docstring)."""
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


@dataclass(frozen=True)
class _Rules:
    """The acceptance rule (see :func:`identify_control_points`)."""

    max_rms_px: float
    min_ratio: float
    noise_floor_px: float
    min_matched: int


def _decide(search: _Search, xyz, names, points, original, manual, rules: _Rules,
            gate_px: float, *, label: str, prefix: str, frame: int,
            hint: str) -> Identification:
    """Accept the best assignment, or refuse with what the user can do.

    The plain rule first (the best conflicting assignment leaves at least
    ``min_ratio`` times the winner's RMS). When only the ratio fails, the
    same rule on every candidate refitted without its worst point, then its
    two worst (:func:`_leave_worst_out`): a bead or two detected a few pixels
    off then no longer bring the true assignment close to a rotated one.
    Points the accepted camera leaves far off are then left out of the
    calibration (:func:`_without_far_points`).
    """
    m = len(names)
    scored = _score(search.assignment, search.residual2 / search.scale**2, search.valid,
                    gate_px)
    plain = _verdict(scored, search.assignment, xyz, points, rules)
    chosen, n_left_out = plain, 0
    for n_drop in range(1, _MAX_LEFT_OUT + 1):
        if chosen.problem != "ambiguous":
            break
        robust = _robust_verdict(search, xyz, points, manual, rules, gate_px, n_drop)
        if robust is not None and robust.problem == "":
            chosen, n_left_out = robust, n_drop
    logger.info(
        "%sframe %d: %d of %d control points matched, RMS %.3g px, runner-up %.3g px "
        "(%d refined candidates)%s", prefix, frame, chosen.n_matched, m, chosen.camera.rms,
        chosen.runner_up_rms, len(search.assignment),
        f" after leaving {n_left_out} point(s) out" if n_left_out else "")
    if chosen.problem:
        raise _refusal(plain, search.assignment, names, manual, rules, label=label,
                       prefix=prefix, frame=frame, hint=hint)
    winner = search.assignment[chosen.best].copy()
    uv = chosen.uv.copy()
    camera = chosen.camera
    if chosen is not plain:
        winner, uv, camera = _without_far_points(winner, uv, camera, xyz, manual, names, prefix)
    candidates = tuple(
        Candidate(
            assignment=tuple(int(original[i]) if i >= 0 else -1 for i in search.assignment[c]),
            rms=float(chosen.footing[c]),
            fit_rms=float(scored.fit_rms[c]),
            n_matched=int(scored.n_matched[c]),
            differences="" if c == chosen.best else _describe_differences(
                names, search.assignment[chosen.best], search.assignment[c]),
        )
        for c in [chosen.best, *chosen.rivals[:4]]
    )
    image_index = np.where(winner >= 0, original[np.maximum(winner, 0)], -1)
    return Identification(
        names=tuple(names), uv=uv, camera=camera, rms=camera.rms,
        runner_up_rms=chosen.runner_up_rms, matched=winner >= 0,
        manual=manual & (winner >= 0), image_index=np.where(manual, -1, image_index),
        candidates=candidates,
    )


@dataclass(frozen=True, eq=False)
class _Verdict:
    """One reading of the ranked candidates: the winner and what is wrong with it."""

    best: int  # index into the search's candidates
    rivals: np.ndarray  # (R,) conflicting candidates, best first
    footing: np.ndarray  # (C,) px, on the winner's footing
    n_matched: int
    uv: np.ndarray  # (M, 2) the winner's image points, px
    camera: DLTCamera  # fitted to all of them
    rms: float  # the figure the ratio test uses, px
    runner_up_rms: float
    problem: str  # "", "few", "rms" or "ambiguous"


def _without_far_points(winner, uv, camera, xyz, manual, names, prefix):
    """Leave out of the calibration, one at a time, points far off the others' fit.

    Used when an identification was settled by leaving points out: those the
    camera fitted to the others leaves more than ``_LEFT_OUT_PX`` and 5 times
    their typical (root median square) residual off (at most
    ``_MAX_LEFT_OUT``, never a placed one) are detections of something else
    (a bead merged with a poster's spot), not the bead.
    """
    winner, uv = winner.copy(), uv.copy()
    for _ in range(_MAX_LEFT_OUT):
        residual = np.where(manual, np.nan, camera.residuals)
        if not np.isfinite(residual).any():
            break
        j = int(np.nanargmax(residual))
        without = uv.copy()
        without[j] = np.nan
        others = calibrate_dlt(xyz, without)
        off = float(np.linalg.norm(project(others, xyz[j:j + 1])[0] - uv[j]))
        # the others' typical residual, robust to a second point off
        typical = float(np.sqrt(np.nanmedian(others.residuals**2)))
        if off <= max(_LEFT_OUT_PX, 5.0 * typical):
            break
        logger.warning("%s%s left out of the calibration: %.1f px off the other beads' fit",
                       prefix, names[j], off)
        winner[j] = -1
        uv, camera = without, others
    return winner, uv, camera


def _verdict(scored, assignment, xyz, points, rules: _Rules, *, index=None, rms=None,
             spare: int = 0) -> _Verdict:
    """Apply the acceptance rule to ``scored`` (see :func:`_decide`).

    ``index`` maps ``scored``'s candidates to ``assignment``'s rows; ``rms``
    replaces the winner's plain RMS and ``spare`` points are not counted
    toward ``min_matched`` (the robust reading, one point left out).
    """
    index = np.arange(len(assignment)) if index is None else index
    best, rivals = int(index[scored.best]), index[scored.rivals]
    footing = np.full(len(assignment), np.inf)
    footing[index] = scored.footing
    winner = assignment[best]
    n_w = int(scored.n_matched[scored.best])
    # A rival matching nothing leaves exactly the gate on the winner's footing,
    # which bounds every rival's figure; it stands in when none was found.
    runner_up_rms = float(footing[rivals[0]]) if len(rivals) else scored.gate
    uv = np.full((len(xyz), 2), np.nan)
    uv[winner >= 0] = points[winner[winner >= 0]]
    camera = calibrate_dlt(xyz, uv)
    rms = camera.rms if rms is None else rms
    problem = ""
    if n_w - spare < max(rules.min_matched, _MIN_DLT_POINTS):
        problem = "few"
    elif rms > rules.max_rms_px:
        problem = "rms"
    elif len(rivals) and runner_up_rms < rules.min_ratio * max(rms, rules.noise_floor_px):
        problem = "ambiguous"
    return _Verdict(best, rivals, footing, n_w, uv, camera, rms, runner_up_rms, problem)


def _robust_verdict(search: _Search, xyz, points, manual, rules: _Rules, gate_px: float,
                    n_drop: int, top: int = 100) -> _Verdict | None:
    """The acceptance rule on the best candidates refitted without their worst points.

    Points placed by hand (``manual``, (M,) bool) are never left out.

    Returns
    -------
    _Verdict or None
        None when no candidate has ``n_drop`` points to spare.
    """
    cost = np.where(search.valid, np.minimum(search.residual2, (gate_px * search.scale) ** 2)
                    .sum(axis=1), np.inf)
    index = np.argsort(cost, kind="stable")[:top]
    index = index[np.isfinite(cost[index])]
    assignment = search.assignment[index]
    refit, dropped, residual2 = _leave_worst_out(search.xyz_h, search.uv_n, assignment,
                                                 gate_px * search.scale, protected=manual,
                                                 n_drop=n_drop)
    if not np.isfinite(refit).any():
        return None
    residual_px2 = residual2 / search.scale**2
    counted = residual_px2.copy()
    rows, k = np.nonzero(dropped >= 0)
    counted[rows, dropped[rows, k]] = 0.0
    scored_r = _score(assignment, counted, np.isfinite(refit), gate_px)
    n_w = int(scored_r.n_matched[scored_r.best])
    # Put every footing on the winner's n_w - n_drop points that were fitted.
    scored_r = replace(scored_r, footing=scored_r.footing * np.sqrt(
        n_w / max(n_w - n_drop, 1)))
    winner = scored_r.best
    return _verdict(scored_r, search.assignment, xyz, points, rules, index=index,
                    rms=float(scored_r.footing[winner]), spare=n_drop)


def _refusal(verdict: _Verdict, assignment, names, manual, rules: _Rules, *, label: str,
             prefix: str, frame: int, hint: str) -> CalibrationError:
    """The one-line error for a refused identification, saying what to add."""
    m = len(names)
    winner = assignment[verdict.best]
    if verdict.problem == "few":
        return CalibrationError(
            f"{prefix}only {verdict.n_matched} of the structure's {m} beads were found in "
            f"the calibration frames (at least {rules.min_matched} are needed to check "
            f"which is which); make more beads visible or {hint}."
        )
    if verdict.problem == "rms":
        return CalibrationError(
            f"{prefix}the best assignment of the beads in frame {frame} leaves "
            f"{verdict.rms:.2f} px RMS (limit {rules.max_rms_px:g} px): a bead merged with "
            f"another spot, or clutter taken for beads; {hint}."
        )
    rival = assignment[verdict.rivals[0]]
    disputed = [j for j in range(m) if winner[j] >= 0 and not manual[j]
                and rival[j] != winner[j]]
    rows = "; ".join(
        f"'{label},{frame},{names[j]},{verdict.uv[j, 0]:.2f},{verdict.uv[j, 1]:.2f}'"
        for j in (disputed or list(np.flatnonzero(winner >= 0)))[:2])
    return CalibrationError(
        f"{prefix}control points ambiguous in frame {frame}: best assignment "
        f"{verdict.rms:.2f} px RMS, next {verdict.runner_up_rms:.2f} px "
        f"({_describe_differences(names, winner, rival)}); add rows such as {rows} (each "
        f"the point's true name and position) to the corrections file to settle it."
    )
