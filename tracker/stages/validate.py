"""What is doubtful about a run: the report's ``WARNING`` lines, and the validation.

Every check returns plain sentences; the report stage prefixes them with
``WARNING``. Thresholds are module constants so the report can state them.
"""

from __future__ import annotations


import numpy as np

from solver.structure import Structure
from solver.validation import leave_out_combinations, leave_out_validation
from tracker.stages.lenses import board_lens_figures

__all__ = [
    "MAX_CALIBRATION_RMS_PX",
    "MAX_DROPPED_FRACTION",
    "MAX_RESIDUAL_PX",
    "MIN_IDENTIFICATION_MARGIN",
    "validate_calibration",
    "gaps",
    "outside_volume",
    "timing_warnings",
    "calibration_warnings",
    "merged_warnings",
    "point_warnings",
    "dropped_rays",
    "dropped_warnings",
    "lens_figures",
]

MAX_CALIBRATION_RMS_PX = 1.0
"""A camera whose control points reproject worse than this (RMS px) is doubtful."""
MAX_RESIDUAL_PX = 2.0
"""A 3D sample whose rays miss by more than this (RMS px) is doubtful."""
MIN_IDENTIFICATION_MARGIN = 3.0
"""Runner-up / best identification RMS below this: the control points were nearly ambiguous."""
MAX_DROPPED_FRACTION = 0.05
"""A camera whose ray of a target is dropped as an outlier in more than this fraction of the
target's samples seen by three or more cameras is doubtful (its calibration or its tracking)."""


def validate_calibration(identifications, structure: Structure, *, max_combinations: int = 40) -> dict:
    """Leave-out validation of the control points (thesis section VI, Figure 13).

    With all control points known, the radius of error of each point (its
    intersected position against its known one); then, with 6, 8 and 10 of
    them known (at most ``max_combinations`` seeded combinations each), the
    radius of error of the points left out.

    Parameters
    ----------
    identifications : sequence of Identification
        Every camera's identified control points (``.uv`` (M, 2) px, NaN missing).
    structure : Structure

    Returns
    -------
    dict
        ``all_known`` (per-point radius, mean, max) and ``leave_out`` (per
        number of knowns, the summary of :func:`solver.validation.leave_out_combinations`),
        in the structure's unit; or ``skipped`` with the reason.
    """
    image_points = np.stack([i.uv for i in identifications])  # (C, M, 2)
    seen = np.all(np.isfinite(image_points).all(axis=2), axis=0)
    if seen.sum() < 8:
        return {"skipped": f"only {int(seen.sum())} control points seen by every camera; 8 needed"}
    views, known = image_points[:, seen], structure.points[seen]
    names = [n for n, s in zip(structure.names, seen) if s]
    everything = leave_out_validation(views, known, np.ones(len(names), bool))
    out = {
        "unit": structure.unit,
        "all_known": {
            "radius_per_point": dict(zip(names, np.round(everything.radius, 5).tolist())),
            "mean": everything.known_mean,
            "max": everything.known_max,
        },
        "leave_out": {},
    }
    for n_known in (6, 8, 10):
        if n_known < len(names):
            summary = leave_out_combinations(views, known, n_known, max_combinations=max_combinations)
            out["leave_out"][f"{n_known}_known"] = summary.summary()
    return out


def gaps(times: np.ndarray, present: np.ndarray) -> list[tuple[float, float, int]]:
    """Runs of missing samples strictly inside the trajectory.

    Parameters
    ----------
    times : ndarray of shape (T,)
    present : ndarray of shape (T,), bool

    Returns
    -------
    list of (start s, stop s, samples)
        Leading and trailing missing samples are not gaps (the target was
        not yet / no longer in view).
    """
    idx = np.flatnonzero(present)
    if len(idx) < 2:
        return []
    inner = ~present[idx[0] : idx[-1] + 1]
    out = []
    edges = np.diff(np.concatenate([[0], inner.astype(np.int8), [0]]))
    for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        a, b = idx[0] + s, idx[0] + e - 1
        out.append((float(times[a]), float(times[b]), int(e - s)))
    return out


def outside_volume(points: np.ndarray, structure: Structure) -> np.ndarray:
    """Distance (structure unit) of each point outside the control points' bounding box.

    Parameters
    ----------
    points : ndarray of shape (..., 3)

    Returns
    -------
    ndarray of shape (...)
        0 inside the box, NaN where the point is NaN.
    """
    low, high = structure.points.min(axis=0), structure.points.max(axis=0)
    excess = np.maximum(low - points, 0) + np.maximum(points - high, 0)
    return np.linalg.norm(excess, axis=-1)


def timing_warnings(camera: str, scans) -> list[str]:
    """Frames of a camera's scans whose lights were doubtful (misread, unreadable, duplicate …)."""
    out = []
    for scan in scans:
        flags = scan.timeline.flag
        bad = flags != ""
        if bad.any():
            kinds, counts = np.unique(flags[bad], return_counts=True)
            listing = ", ".join(f"{c} {k}" for k, c in zip(kinds, counts))
            frames = np.flatnonzero(bad)
            shown = ", ".join(str(f) for f in frames[:8]) + (" …" if len(frames) > 8 else "")
            out.append(
                f"{camera}: timing lights doubtful in {int(bad.sum())} of {len(flags)} frames of "
                f"{scan.path} ({listing}; frames {shown}); their times come from the camera's fitted rate"
            )
    return out


def target_count_warnings(naming) -> list[str]:
    """A sentence when fewer targets were found than the number stated (``--targets`` or the corrections)."""
    stated, found = naming.stated_targets, len(naming.cameras_per_target)
    if stated is None or found >= stated:
        return []
    return [f"{stated} targets were stated but only {found} were seen consistently by two or more cameras; "
            "check the videos where markers are hidden, or place the missing ones in the corrections file"]


def merged_warnings(camera: str, tracks) -> list[str]:
    """Targets whose image merged with another's in a camera, and in which frames.

    ``tracks`` is the camera's Tracks2D with the final target names; its
    ``merged`` rows are ``predicted``, so they never enter 3D.
    """
    out = []
    for name, frames in tracks.merged_frames().items():
        out.append(f"{camera}: target {name}: its image merged with another target's in {len(frames)} "
                   f"frame(s) ({_frame_runs(frames)}); its position there is the tracker's prediction, "
                   "not used in 3D")
    return out


def _frame_runs(frames: np.ndarray, shown: int = 4) -> str:
    """Sorted frame numbers as runs, ``"33-43, 57"``; the first ``shown`` runs, then "…"."""
    breaks = np.flatnonzero(np.diff(frames) != 1)
    starts = np.concatenate([[0], breaks + 1])
    stops = np.concatenate([breaks, [len(frames) - 1]])
    runs = [f"{frames[a]}" if a == b else f"{frames[a]}-{frames[b]}" for a, b in zip(starts, stops)]
    return ", ".join(runs[:shown]) + (", …" if len(runs) > shown else "")


def calibration_warnings(names, calibrated, dlt) -> list[str]:
    """Cameras whose calibration is doubtful: large residuals, missing points, a thin margin."""
    out = []
    for name, cal, camera in zip(names, calibrated, dlt):
        ident = cal.identification
        if camera.rms > MAX_CALIBRATION_RMS_PX:
            out.append(f"{name}: control points reproject with {camera.rms:.2f} px RMS "
                       f"(> {MAX_CALIBRATION_RMS_PX} px): check the calibration frames")
        missing = np.flatnonzero(~np.isfinite(ident.uv).all(axis=1))
        if len(missing):
            out.append(f"{name}: {len(missing)} control point(s) not found in the calibration frames")
        margin = ident.runner_up_rms / max(ident.rms, 1e-9)
        if np.isfinite(margin) and margin < MIN_IDENTIFICATION_MARGIN:
            out.append(f"{name}: control-point identification nearly ambiguous "
                       f"(best {ident.rms:.2f} px, runner-up {ident.runner_up_rms:.2f} px)")
    return out


def point_warnings(points, structure: Structure) -> list[str]:
    """Targets with gaps, large residuals, or outside the control volume."""
    out = []
    if points is None or len(points.times) == 0:
        return out
    for p, name in enumerate(points.names):
        present = np.isfinite(points.points[:, p, 0])
        if not present.any():
            out.append(f"target {name}: no 3D sample (seen by fewer than two cameras at every time)")
            continue
        for start, stop, n in gaps(points.times, present):
            out.append(f"target {name}: 3D missing for {n} sample(s), {start:.3f}–{stop:.3f} s "
                       "(fewer than two cameras saw it)")
        residual = points.residual[:, p]
        big = residual > MAX_RESIDUAL_PX
        if big.any():
            out.append(f"target {name}: {int(big.sum())} sample(s) with ray residual above "
                       f"{MAX_RESIDUAL_PX} px (max {np.nanmax(residual):.2f} px): cameras disagree there")
        distance = outside_volume(points.points[:, p], structure)
        far = distance > 0
        if far.any():
            out.append(f"target {name}: outside the control volume in {int(far.sum())} sample(s), by up to "
                       f"{np.nanmax(distance):.1f} (structure units); accuracy falls off outside it")
    return out


def dropped_rays(points, cameras) -> dict:
    """Rays dropped as outliers per camera and target: ``{camera: {target: count}}``, nonzero only."""
    out = {}
    if points is None or points.dropped is None:
        return out
    counts = points.dropped.sum(axis=0)                       # (P, C)
    for c, camera in enumerate(cameras):
        per_target = {name: int(n) for name, n in zip(points.names, counts[:, c]) if n}
        if per_target:
            out[camera] = per_target
    return out


def dropped_warnings(points, cameras) -> list[str]:
    """Cameras whose rays of a target were dropped as outliers often (:data:`MAX_DROPPED_FRACTION`).

    One line per camera, naming each target whose ray it lost in more than
    that fraction of the target's samples seen by three or more cameras.
    """
    out = []
    if points is None or points.dropped is None:
        return out
    tested = ((points.n_cameras + points.dropped.sum(axis=-1)) >= 3).sum(axis=0)   # (P,)
    counts = points.dropped.sum(axis=0)                                         # (P, C)
    for c, camera in enumerate(cameras):
        often = [(name, int(counts[p, c]), int(tested[p])) for p, name in enumerate(points.names)
                 if counts[p, c] and counts[p, c] > MAX_DROPPED_FRACTION * tested[p]]
        if often:
            listing = ", ".join(f"{name} in {n} of {of}" for name, n, of in often)
            out.append(f"{camera}: ray dropped as an outlier in more than {100 * MAX_DROPPED_FRACTION:.0f} % "
                       f"of the samples seen by three or more cameras (target {listing}): check its "
                       "calibration or its tracking of those targets")
    return out


def lens_figures(fit) -> dict:
    """A camera's lens model (:class:`solver.distortion.LensFit`) as report and calibration.json figures.

    ``model``, the fitted ``terms``, the distortion's ``centre_px`` and
    ``scale_px``, the control-point RMS of the 11-coefficient DLT
    (``rms_px_before``) and of the chosen model (``rms_px_after``), and each
    model's leave-one-out RMS (``leave_out_rms_px``, ``None`` where not
    determined), and ``notes`` saying which larger model was not determined
    and what was kept instead.
    """
    if fit.model == "board":  # a lens file's camera (process --lens)
        return board_lens_figures(fit)
    lens = fit.camera.distortion
    out = {"model": fit.model}
    if lens is not None:
        out["terms"] = {t: lens.terms[t] for t in fit.terms}
        out["centre_px"] = list(lens.centre)
        out["scale_px"] = lens.scale
    out["rms_px_before"] = round(float(fit.rms_before_px), 4)
    out["rms_px_after"] = round(float(fit.rms_after_px), 4)
    out["leave_out_rms_px"] = {name: (round(v, 4) if np.isfinite(v) else None)
                               for name, v in fit.leave_out_px.items()}
    if fit.notes:
        out["notes"] = list(fit.notes)
    return out
