"""The identification of a camera whose lens bends the structure's image.

Owns the search's fourth step (``docs/control-points.md``). A wide lens (an
action camera's) bends the image of the twelve beads by pixels that no
11-coefficient DLT can follow: the right names fit little better than a
rotation of them, or the linear search never meets them at all. The step is
taken only when the linear decision leaves what it cannot explain
(:func:`~tracker.identify.decide._unexplained`: an RMS above
``noise_floor_px``, points left out, or beads unmatched while image points
are spare); an identification of every bead at the noise floor never comes
here.

1. **Is there a lens?** The linear search's best ``_PROBE`` candidates are
   refitted with radial distortion (``k1, k2``,
   :func:`solver.distortion.lens_residuals`); unless the fit takes one of
   them below ``_EXPLAINED`` of its linear RMS and within ``_NEAR_FLOOR`` times the
   noise floor, the linear verdict stands.
2. **The lens fit.** The best ``_TOP`` candidates are refitted alike, every
   one with the same freedom, and ranked by the gated cost of those
   residuals (:func:`~tracker.identify.decide._score`); the acceptance rule
   is the linear one (:func:`~tracker.identify.decide._verdict`: enough
   points, at least ``_FIT_POINTS``; an RMS within ``max_rms_px``; every
   conflicting candidate ``min_ratio`` times worse on the winner's footing).
   The winner's lens must be real: :func:`solver.distortion.fit_lens` on its
   points chooses some terms by leave-one-out prediction and takes the RMS
   below ``_EXPLAINED`` of the linear DLT's.
3. **Searches through the lens.** Every image point is undistorted by the
   winner's lens (or, when no winner's lens is real yet, by the lens of the
   best candidate a lens explains) and the whole search runs again on those
   ideal pixels, where the linear DLT holds; its leading candidates join the
   pool and step 2 is repeated. The names are accepted when the same
   winner is accepted again after a search through its own lens (so every
   assignment that search meets has been judged too), at most ``_ROUNDS``
   searches.

If a lens explains the winner but the names are not settled, the camera is
refused in one line (the rows to add); if none does, the linear verdict
stands, unless it accepted names that the same candidates fitted with a lens
do not rank first (then refused as well). The result is in observed pixels,
with the camera :func:`~solver.distortion.fit_lens` chooses for them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from solver.distortion import calibrate_distorted, fit_lens, lens_residuals
from solver.dlt import MIN_CONTROL_POINTS, calibrate_dlt
from solver.errors import CalibrationError
from tracker.identify.decide import _conflicts, _describe_differences, _refusal, _score, _verdict
from tracker.identify.refine import _search
from tracker.identify.results import Candidate, Identification

logger = logging.getLogger(__name__)

#: Candidates of a search (best by its gated cost) refitted with the lens terms.
_TOP = 24

#: Candidates whose lens fit is looked at before any more are refitted.
_PROBE = 3

#: A lens explains a fit's residuals when it leaves below this share of their RMS.
_EXPLAINED = 0.5

#: A lens explains a candidate only when it takes the residuals this near the noise floor
#: (times ``noise_floor_px``): a wrong assignment's pixels of error may halve with two more
#: terms, the right names through a real lens come down to the detection noise.
_NEAR_FLOOR = 3.0

#: A candidate's lens seeds a search only with at least this many points.
_SEED_POINTS = 7

#: Fewest points whose lens fit (11 + 2 unknowns) is judged: fewer are fitted
#: by almost any lens, rightly named or not.
_FIT_POINTS = 9

#: Residual evaluations a candidate's lens fit is given before it counts
#: as far off (a right one settles in about ten; see :func:`_lens_verdict`).
_EVALUATIONS = 40

#: Searches through a fitted lens, at most.
_ROUNDS = 2

#: The terms every candidate is refitted with (radial: a lens's largest).
_TERMS = ("k1", "k2")


@dataclass(frozen=True, eq=False)
class _Problem:
    """What the identification works on (the arguments of :func:`_decide` and the search's)."""

    xyz: np.ndarray  # (M, 3)
    names: tuple
    points: np.ndarray  # (N, 2) observed px, placed ones appended
    original: np.ndarray  # (N,) int into the caller's points, -1 placed
    manual: np.ndarray  # (M,) bool
    allowed: np.ndarray  # (M, N) bool
    forced: np.ndarray  # (M, N) bool
    rules: object  # _Rules
    gate_px: float
    search_options: dict  # n_subsets, keep_per_subset, max_candidates
    messages: dict  # label, prefix, frame, hint


@dataclass(frozen=True, eq=False)
class _Pool:
    """Candidates refitted with the lens terms, in observed pixels."""

    assignment: np.ndarray  # (K, M) int into the problem's points, -1 unmatched
    lens_px2: np.ndarray  # (K, M) squared lens-fit residuals, px^2, inf unmatched
    linear_rms: np.ndarray  # (K,) px, the linear DLT's over the matched points
    settled: np.ndarray  # (K,) bool, False where the lens fit was stopped early

    def joined(self, other: "_Pool") -> "_Pool":
        """Both pools, each assignment once (the first kept, order kept)."""
        assignment = np.concatenate([self.assignment, other.assignment])
        _, first = np.unique(assignment, axis=0, return_index=True)
        first = np.sort(first)
        return _Pool(*(np.concatenate([a, b])[first] for a, b in zip(
            (self.assignment, self.lens_px2, self.linear_rms, self.settled),
            (other.assignment, other.lens_px2, other.linear_rms, other.settled))))

    def explained(self, floor_px: float) -> np.ndarray:
        """(K,) bool: the lens fit leaves below ``_EXPLAINED`` of the linear RMS, itself above the
        floor, and within ``_NEAR_FLOOR`` times the floor."""
        matched = np.isfinite(self.lens_px2)
        n = np.maximum(matched.sum(axis=1), 1)
        lens_rms = np.sqrt(np.where(matched, self.lens_px2, 0.0).sum(axis=1) / n)
        return ((self.linear_rms > floor_px) & (lens_rms < _EXPLAINED * self.linear_rms)
                & (lens_rms <= _NEAR_FLOOR * floor_px))


def _identify_distorted(linear, *, search, problem: _Problem):
    """Identify through a lens fitted to the leading candidates (module notes).

    Parameters
    ----------
    linear : _Verdict
        The linear decision (accepted or refused).
    search : _Search
        The linear search's refined candidates.
    problem : _Problem

    Returns
    -------
    Identification, CalibrationError or None
        The identification through the lens; the refusal to raise when a lens
        explains the winner's residuals but the names are not settled; None
        when no lens explains them (the linear verdict stands).
    """
    floor = problem.rules.noise_floor_px
    leading = _leading(search, np.arange(len(problem.points)), problem.gate_px)
    pool = _refitted(problem, leading[:_PROBE], max_evaluations=None)
    if not pool.explained(floor).any():
        return None
    pool = pool.joined(_refitted(problem, leading[_PROBE:]))
    settled_by_lens, accepted, tried = None, None, set()
    for round_ in range(_ROUNDS + 1):
        verdict, scored, pool = _lens_verdict(problem, pool)
        lens = _explaining_lens(problem, verdict)
        winner = pool.assignment[verdict.best]
        logger.info("%swith lens terms %s the best of %d candidates leaves %.3g px, the "
                    "runner-up %.3g px (linear DLT: %.3g px, %.3g px)%s",
                    problem.messages["prefix"], ",".join(_TERMS), len(pool.assignment),
                    verdict.rms, verdict.runner_up_rms, linear.camera.rms, linear.runner_up_rms,
                    "" if lens is not None else "; no lens explains it")
        if lens is not None:
            settled_by_lens = verdict
            if not verdict.problem:
                # accepted again after searching through its own lens: settled
                if accepted is not None and not _conflicts(accepted, winner[None])[0]:
                    return _identification(problem, winner, verdict, pool, scored)
                accepted = winner
        key = tuple(winner)
        if lens is None or key in tried:
            key, lens = _seed_lens(problem, pool, tried)
        if lens is None or round_ == _ROUNDS:
            break
        tried.add(key)
        found = _through(problem, lens)
        new = ~_known(pool.assignment, found)
        if not new.any():
            break  # the search through that lens meets nothing the pool lacks
        pool = pool.joined(_refitted(problem, found[new]))
    if settled_by_lens is None:
        if linear.problem or not _conflicts(search.assignment[linear.best],
                                            pool.assignment[verdict.best][None])[0]:
            return None
        # the linear DLT accepted what the same candidates fitted with a lens do not rank first
        return _lens_refusal(problem, verdict, pool, unsettled=True)
    return _lens_refusal(problem, settled_by_lens, pool)


def _lens_refusal(problem: _Problem, verdict, pool: _Pool, *,
                  unsettled: bool = False) -> CalibrationError:
    """The one-line refusal when a lens explains the residuals but the names are not settled.

    ``unsettled``: no lens explains the best assignment, but fitted with the
    lens terms the candidates rank another first than the linear DLT did.
    """
    fit = f" with lens terms {','.join(_TERMS)}"
    m = problem.messages
    if unsettled:
        return CalibrationError(
            f"{m['prefix']}control points not settled in frame {m['frame']}: fitted with lens "
            f"terms {','.join(_TERMS)} the candidates rank another assignment first than the "
            f"linear DLT ({verdict.n_matched} of {len(problem.names)} beads, "
            f"{verdict.rms:.2f} px RMS); {m['hint']}."
        )
    if verdict.problem:
        return _refusal(verdict, pool.assignment, problem.names, problem.manual, problem.rules,
                        fit=fit, **problem.messages)
    return CalibrationError(
        f"{m['prefix']}control points not settled in frame {m['frame']}: the best assignment "
        f"leaves {verdict.rms:.2f} px RMS{fit} (next {verdict.runner_up_rms:.2f} px), but a "
        f"search through its lens does not find it again; {m['hint']}."
    )


def _known(pool: np.ndarray, assignment: np.ndarray) -> np.ndarray:
    """(K,) bool: which rows of ``assignment`` (K, M) are already rows of ``pool``."""
    known = {tuple(row) for row in pool.tolist()}
    return np.array([tuple(row) in known for row in assignment.tolist()], dtype=bool)


def _leading(search, usable: np.ndarray, gate_px: float) -> np.ndarray:
    """A search's ``_TOP`` best valid candidates by gated cost, (K, M) into the problem's points.

    ``usable`` (N',) maps the search's image points to the problem's.
    """
    gate2 = (gate_px * search.scale) ** 2
    cost = np.where(search.valid, np.minimum(search.residual2, gate2).sum(axis=1), np.inf)
    order = np.argsort(cost, kind="stable")[:_TOP]
    assignment = search.assignment[order[np.isfinite(cost[order])]]
    return np.where(assignment >= 0, usable[np.maximum(assignment, 0)], -1)


def _uv(problem: _Problem, assignment: np.ndarray) -> np.ndarray:
    """(M, 2) observed px of one assignment, NaN unmatched."""
    uv = np.full((len(problem.xyz), 2), np.nan)
    uv[assignment >= 0] = problem.points[assignment[assignment >= 0]]
    return uv


def _refitted(problem: _Problem, assignment: np.ndarray,
              max_evaluations: int | None = _EVALUATIONS) -> _Pool:
    """Each assignment fitted by the linear DLT and with the lens terms (the same for all)."""
    m = len(problem.xyz)
    lens_px2 = np.full((len(assignment), m), np.inf)
    linear_rms = np.full(len(assignment), np.inf)
    settled = np.ones(len(assignment), dtype=bool)
    for k, row in enumerate(assignment):
        uv = _uv(problem, row)
        try:
            linear_rms[k] = calibrate_dlt(problem.xyz, uv).rms
            residual, settled[k] = lens_residuals(problem.xyz, uv, _TERMS,
                                                  max_evaluations=max_evaluations)
        except CalibrationError:  # too few or degenerate points: no camera at all
            continue
        lens_px2[k] = np.where(row >= 0, residual**2, np.inf)
    return _Pool(assignment.reshape(-1, m), lens_px2, linear_rms, settled)


def _lens_verdict(problem: _Problem, pool: _Pool):
    """The acceptance rule on the pool's lens fits, at least ``_FIT_POINTS`` matched.

    A candidate whose fit was stopped early and that comes within twice the
    margin of the winner (or is the winner) is fitted to the end first: a fit
    stopped early only overstates a rival's residual.

    Returns
    -------
    verdict : _Verdict
    scored : _Scores
    pool : _Pool
        With those fits completed.
    """
    rules = replace(problem.rules, min_matched=max(problem.rules.min_matched, _FIT_POINTS))
    while True:
        scored = _score(pool.assignment, pool.lens_px2, np.isfinite(pool.lens_px2).any(axis=1),
                        problem.gate_px)
        verdict = _verdict(scored, pool.assignment, problem.xyz, problem.points, rules,
                           rms=float(scored.footing[scored.best]))
        bound = 2.0 * rules.min_ratio * max(verdict.rms, rules.noise_floor_px)
        close = ~pool.settled & (verdict.footing < bound)
        close[verdict.best] |= ~pool.settled[verdict.best]
        if not close.any():
            return verdict, scored, pool
        again = _refitted(problem, pool.assignment[close], max_evaluations=None)
        rows = np.flatnonzero(close)
        pool = _Pool(*(_replaced(a, rows, b) for a, b in zip(
            (pool.assignment, pool.lens_px2, pool.linear_rms, pool.settled),
            (again.assignment, again.lens_px2, again.linear_rms, again.settled))))


def _replaced(array: np.ndarray, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A copy of ``array`` with ``rows`` set to ``values``."""
    out = array.copy()
    out[rows] = values
    return out


def _explaining_lens(problem: _Problem, verdict):
    """:func:`fit_lens` of the verdict's points when it chooses terms that explain the residuals, else None."""
    if verdict.n_matched < _FIT_POINTS:
        return None
    lens = fit_lens(problem.xyz, verdict.uv)
    if not lens.terms or lens.rms_after_px > _EXPLAINED * lens.rms_before_px:
        return None
    return lens.camera.distortion


def _seed_lens(problem: _Problem, pool: _Pool, tried: set):
    """The best candidate a lens explains (by its lens fit's gated cost) not yet tried, and its lens.

    A search through that lens may find the assignment the linear search
    missed (a wide lens bends the image beyond the linear search's gates).
    A candidate of fewer than ``_FIT_POINTS`` points gives a lens of ``k1``
    alone (its two terms would fit almost any seven points).

    Returns
    -------
    key : tuple of int or None
        The candidate's assignment.
    lens : LensDistortion or None
    """
    n_matched = (pool.assignment >= 0).sum(axis=1)
    ok = pool.explained(problem.rules.noise_floor_px) & (n_matched >= _SEED_POINTS)
    cost = np.where(ok, np.minimum(pool.lens_px2, problem.gate_px**2).sum(axis=1), np.inf)
    for k in np.argsort(cost, kind="stable"):
        key = tuple(pool.assignment[k])
        if not np.isfinite(cost[k]):
            break
        if key in tried:
            continue
        terms = _TERMS if n_matched[k] >= _FIT_POINTS else _TERMS[:1]
        try:
            return key, calibrate_distorted(problem.xyz, _uv(problem, pool.assignment[k]),
                                            terms).distortion
        except CalibrationError:
            continue
    return None, None


def _through(problem: _Problem, lens) -> np.ndarray:
    """The leading candidates of the whole search on the points undistorted by ``lens``.

    Returns
    -------
    ndarray of shape (K, M), int
        Into the problem's points.
    """
    ideal = lens.undistort(problem.points)
    usable = np.flatnonzero(np.isfinite(ideal).all(axis=1))  # beyond the lens's field: no bead
    if len(usable) < MIN_CONTROL_POINTS:
        return np.empty((0, len(problem.xyz)), dtype=np.intp)
    again = _search(problem.xyz, ideal[usable], problem.allowed[:, usable],
                    problem.forced[:, usable], gate_px=problem.gate_px, **problem.search_options)
    return _leading(again, usable, problem.gate_px)


def _identification(problem: _Problem, winner, verdict, pool: _Pool, scored) -> Identification:
    """The accepted identification in observed pixels, with the lens camera of its points."""
    uv = _uv(problem, winner)
    camera = fit_lens(problem.xyz, uv).camera
    original, names, assignment = problem.original, problem.names, pool.assignment
    best = verdict.best
    candidates = tuple(
        Candidate(
            assignment=tuple(int(original[i]) if i >= 0 else -1 for i in assignment[c]),
            rms=float(verdict.footing[c]), fit_rms=float(scored.fit_rms[c]),
            n_matched=int(scored.n_matched[c]),
            differences="" if c == best else _describe_differences(names, assignment[best],
                                                                   assignment[c]),
        )
        for c in [best, *scored.rivals[:4]]
    )
    image_index = np.where(winner >= 0, original[np.maximum(winner, 0)], -1)
    manual = problem.manual
    return Identification(
        names=tuple(names), uv=uv, camera=camera, rms=camera.rms,
        runner_up_rms=verdict.runner_up_rms, matched=winner >= 0,
        manual=manual & (winner >= 0), image_index=np.where(manual, -1, image_index),
        candidates=candidates,
    )
