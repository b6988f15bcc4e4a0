"""Control points a person placed: the calibration straight from the corrections file.

With six or more beads placed (CP rows of the corrections file, SPEC
section 4) a DLT is fixed without any search: the placed beads calibrate the
camera, and the remaining beads are taken from the detections only where the
placed beads' camera projects them within a few pixels of one.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.optimize import linear_sum_assignment

from solver.dlt import MIN_CONTROL_POINTS, calibrate_dlt, project
from solver.errors import CalibrationError
from tracker.identify.results import Candidate, Identification

logger = logging.getLogger(__name__)


def _match_free_beads(
    predicted: np.ndarray, detected: np.ndarray, free: np.ndarray, gate_px: float
) -> np.ndarray:
    """Each free structure point's detection within ``gate_px`` of its projection.

    Parameters
    ----------
    predicted : ndarray of shape (M, 2)
        Projected structure points, px.
    detected : ndarray of shape (N, 2)
        Detections not taken by a placed bead, px.
    free : ndarray of shape (M,), bool
        Structure points neither placed nor declared hidden.
    gate_px : float

    Returns
    -------
    ndarray of shape (M,), int
        Index into ``detected``, -1 where none (one detection per bead).
    """
    out = np.full(len(predicted), -1, dtype=np.intp)
    rows = np.flatnonzero(free & np.isfinite(predicted).all(axis=1))
    if len(rows) == 0 or len(detected) == 0:
        return out
    distance = np.linalg.norm(predicted[rows, None, :] - detected[None], axis=2)
    cost = np.where(distance <= gate_px, distance, 1e6)
    r, c = linear_sum_assignment(cost)
    good = cost[r, c] <= gate_px
    out[rows[r[good]]] = c[good]
    return out


def identify_from_placed(
    names: tuple[str, ...],
    xyz: np.ndarray,
    detected: np.ndarray,
    placed_uv: np.ndarray,
    hidden: np.ndarray,
    *,
    gate_px: float,
    max_rms_px: float,
    label: str,
    frame: int,
) -> Identification:
    """Calibrate from the placed beads, adding detected beads that agree.

    Parameters
    ----------
    names : tuple of str, length M
    xyz : ndarray of shape (M, 3)
        Structure points.
    detected : ndarray of shape (N, 2)
        Candidate bead positions not taken by a placed bead, px.
    placed_uv : ndarray of shape (M, 2)
        Placed positions, px; NaN where not placed (at least 6 placed).
    hidden : ndarray of shape (M,), bool
        Points the corrections file declares not visible.
    gate_px : float
        A detection joins when the camera projects its bead within this
        distance of it, and again after the refit.
    max_rms_px : float
        Largest acceptable RMS of the placed beads' own fit (7 or more
        placed), px.
    label : str
        Camera name for messages.
    frame : int
        Calibration frame for the messages' suggested rows.

    Returns
    -------
    Identification
        ``manual`` True for the placed beads; ``runner_up_rms`` NaN (no
        search was made, so no rival was weighed).

    Raises
    ------
    CalibrationError
        The placed beads are coplanar, or (7 or more placed) leave more than
        ``max_rms_px``; the message names the row farthest off.
    """
    manual = np.isfinite(placed_uv).all(axis=1)
    try:
        camera = calibrate_dlt(xyz, placed_uv)
    except CalibrationError as error:
        raise CalibrationError(
            f"{label}: the {int(manual.sum())} control points placed in the corrections file "
            f"give no camera ({error}); place beads on more than one level of the structure."
        ) from None
    if manual.sum() > MIN_CONTROL_POINTS and camera.rms > max_rms_px:
        worst = int(np.nanargmax(camera.residuals))
        raise CalibrationError(
            f"{label}: the control points placed in the corrections file disagree: "
            f"{camera.rms:.2f} px RMS (limit {max_rms_px:g} px), {names[worst]} "
            f"{camera.residuals[worst]:.1f} px off the others' fit; check the row "
            f"'{label},{frame},{names[worst]},{placed_uv[worst, 0]:.2f},{placed_uv[worst, 1]:.2f}'."
        )
    free = ~manual & ~hidden
    index = np.full(len(names), -1, dtype=np.intp)
    for _ in range(2):
        index = _match_free_beads(project(camera, xyz), detected, free, gate_px)
        uv = placed_uv.copy()
        uv[index >= 0] = detected[index[index >= 0]]
        camera = calibrate_dlt(xyz, uv)
    # A detection the refit leaves off by more than the gate is not that bead.
    off = (index >= 0) & ~(camera.residuals <= gate_px)
    if off.any():
        index[off] = -1
        uv[off] = np.nan
        camera = calibrate_dlt(xyz, uv)
    logger.info("%s: %d control points placed, %d detected beads added, RMS %.3g px",
                label, int(manual.sum()), int((index >= 0).sum()), camera.rms)
    matched = np.isfinite(uv).all(axis=1)
    winner = Candidate(assignment=tuple(int(i) for i in index), rms=float(camera.rms),
                       fit_rms=float(camera.rms), n_matched=int(matched.sum()), differences="")
    return Identification(
        names=names, uv=uv, camera=camera, rms=float(camera.rms), runner_up_rms=float("nan"),
        matched=matched, manual=manual, image_index=index, candidates=(winner,),
    )
