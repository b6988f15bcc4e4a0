"""Which image point is which control point: the decision."""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np

from solver.dlt import calibrate_dlt
from solver.errors import CalibrationError, InputError
from tracker.controlpoints.geometry import _MIN_DLT_POINTS, _describe_differences, _similarity
from tracker.controlpoints.results import Candidate, Identification
from tracker.controlpoints.search import _grow, _hypotheses, _prepare_fixed, _refine, _score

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
