"""The decision: accept the best assignment with a margin, or refuse saying what to add.

Owns the third step of the search (``docs/control-points.md``): refined
candidates ranked by their gated (MSAC) cost, rivals put on the winner's
footing, the acceptance rule (enough points, a small RMS, the best
conflicting assignment ``min_ratio`` times worse), its reading with one or
two worst points left out when only the ratio fails, and the one-line
:class:`~solver.errors.CalibrationError` naming the rows that settle a
refusal.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from solver.dlt import MIN_CONTROL_POINTS, DLTCamera, calibrate_dlt, project
from solver.errors import CalibrationError
from tracker.identify.refine import _Search, _leave_worst_out
from tracker.identify.results import Candidate, Identification

logger = logging.getLogger(__name__)

#: At most this many points are left out to judge an ambiguous identification
#: (two beads merged with a poster's spots, say).
_MAX_LEFT_OUT = 2

#: A point is left out of a calibration settled by leaving points out when the
#: others' fit leaves it farther off than this (px) and 5 x their typical residual.
_LEFT_OUT_PX = 3.0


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


@dataclass(frozen=True)
class _Rules:
    """The acceptance rule (see :func:`identify_control_points`)."""

    max_rms_px: float
    min_ratio: float
    noise_floor_px: float
    min_matched: int


def _decide(search: _Search, xyz, names, points, original, manual, rules: _Rules,
            gate_px: float, *, label: str, prefix: str, frame: int,
            hint: str, retry=None) -> Identification:
    """Accept the best assignment, or refuse with what the user can do.

    The plain rule first (the best conflicting assignment leaves at least
    ``min_ratio`` times the winner's RMS). When only the ratio fails, the
    same rule on every candidate refitted without its worst point, then its
    two worst (:func:`_leave_worst_out`): a bead or two detected a few pixels
    off then no longer bring the true assignment close to a rotated one.
    Points the accepted camera leaves far off are then left out of the
    calibration (:func:`_without_far_points`).

    ``retry`` (the identification through a lens, :mod:`.distorted`) is
    called with the verdict when the linear DLT leaves what it cannot
    explain (:func:`_unexplained`); it returns an Identification that
    replaces the verdict, a CalibrationError to raise (a lens explains the
    residuals, but not which bead is which), or None (no lens explains
    them: the verdict stands).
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
    if retry is not None and _unexplained(chosen, n_left_out, len(points), m, rules):
        found = retry(chosen)
        if isinstance(found, Identification):
            return found
        if found is not None:  # a lens explains the residuals but does not settle the names
            raise found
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


def _unexplained(verdict, n_left_out: int, n_points: int, m: int, rules: _Rules) -> bool:
    """Whether the linear DLT's verdict leaves what a lens might explain (:mod:`.distorted`).

    Its RMS above ``noise_floor_px`` (refused for the RMS or the margin, or
    accepted), or an acceptance that left points out or left beads unmatched
    while image points were spare: a wide lens's bending makes the right
    assignment fit worse than a wrong one of a few points. An identification
    of every bead at the noise floor is never looked at again, so a camera
    without distortion keeps the linear verdict at no cost.
    """
    if verdict.problem == "few":
        return False
    if verdict.camera.rms > rules.noise_floor_px:
        return True
    return verdict.problem == "" and (n_left_out > 0 or verdict.n_matched < min(m, n_points))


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
    if n_w - spare < max(rules.min_matched, MIN_CONTROL_POINTS):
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
             prefix: str, frame: int, hint: str, fit: str = "") -> CalibrationError:
    """The one-line error for a refused identification, saying what to add.

    ``fit`` names the model the RMS figures are of when it is not the
    linear DLT (e.g. ``" with lens terms k1,k2"``).
    """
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
            f"{verdict.rms:.2f} px RMS{fit} (limit {rules.max_rms_px:g} px): a bead merged with "
            f"another spot, or clutter taken for beads; {hint}."
        )
    rival = assignment[verdict.rivals[0]]
    disputed = [j for j in range(m) if winner[j] >= 0 and not manual[j]
                and rival[j] != winner[j]]
    rows = "; ".join(
        f"'{label},{frame},{names[j]},{verdict.uv[j, 0]:.2f},{verdict.uv[j, 1]:.2f}'"
        for j in (disputed or list(np.flatnonzero(winner >= 0)))[:2])
    return CalibrationError(
        f"{prefix}control points ambiguous in frame {frame}{fit}: best assignment "
        f"{verdict.rms:.2f} px RMS, next {verdict.runner_up_rms:.2f} px "
        f"({_describe_differences(names, winner, rival)}); add rows such as {rows} (each "
        f"the point's true name and position) to the corrections file to settle it."
    )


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
