"""Gated Hungarian assignment of tracks to one frame's detections.

The cost of a pair is ``d² + ln det S`` (``d`` the Mahalanobis distance of
the innovation, ``S`` its covariance), plus a brightness term when the
detections carry blob sizes; pairs outside the chi-square gate (and the
``min_gate_px`` floor) are excluded. ``scipy.optimize.linear_sum_assignment``
solves it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from .kalman import _Track
from .params import TrackingParams

_INFEASIBLE = 1e12


def _assign(tracks: Sequence[_Track], dets: np.ndarray, gate: float, min_gate_px: float,
            max_px: np.ndarray | None = None, penalty: np.ndarray | None = None
            ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Gated Hungarian assignment of ``tracks`` to detections ``dets`` (N, 2).

    ``max_px`` (T,), optional: per track, the farthest a detection may lie
    from its prediction (px; inf for no limit). ``penalty`` (T, N),
    optional: added to the cost of each pair (the brightness term).

    Returns
    -------
    pairs : list of (track index, detection index)
    in_gate : ndarray of shape (T, N), bool
    """
    if not tracks or dets.shape[0] == 0:
        return [], np.zeros((len(tracks), dets.shape[0]), bool)
    u, v, s_uu, s_uv, s_vu, s_vv = np.array([t.prediction() for t in tracks]).T[:, :, None]  # each (T, 1)
    yu, yv = dets[:, 0] - u, dets[:, 1] - v  # innovations, (T, N)
    # yᵀ S⁻¹ y and det S with the 2 × 2 inverse written out: for a handful of
    # tracks, np.linalg.inv and det cost more than all the arithmetic.
    det = s_uu * s_vv - s_uv * s_vu
    d2 = (s_vv * yu * yu - (s_uv + s_vu) * yu * yv + s_uu * yv * yv) / det
    in_gate = (d2 <= gate) | (np.hypot(yu, yv) <= min_gate_px)
    if max_px is not None:
        in_gate &= np.hypot(yu, yv) <= max_px[:, None]
    cost = np.where(in_gate, d2 + np.log(det) + (0.0 if penalty is None else penalty), _INFEASIBLE)
    rows, cols = linear_sum_assignment(cost)
    pairs = [(r, c) for r, c in zip(rows.tolist(), cols.tolist()) if in_gate[r, c]]
    return pairs, in_gate


def _brightness_penalty(tracks: Sequence[_Track], brightness: list[float], free: list[int],
                        params: TrackingParams) -> np.ndarray | None:
    """(T, len(free)) cost of each detection's brightness against each track's steady reference.

    ``(ln(b / reference) / brightness_sigma)²``, like a squared Mahalanobis
    term, for tracks with a steady reference (0 for the others); None when no
    track has one. A track that passes a spot of the room keeps its own
    marker's blob rather than the spot nearer its prediction, unless the
    spot is as bright.
    """
    refs = np.array([tr.reference_brightness() or np.nan for tr in tracks])
    steady = np.isfinite(refs)
    if not steady.any() or not free:
        return None
    b = np.maximum(np.asarray(brightness, float)[free], 1e-9)
    ratio = np.log(b[None, :] / refs[steady, None]) / math.log(params.brightness_sigma)
    square = ratio * ratio
    if not np.isfinite(square).all():  # a NaN brightness counts 0, as a track without a reference does
        square = np.nan_to_num(square, nan=0.0)
    penalty = np.zeros((len(tracks), len(free)))
    penalty[steady] = square
    return penalty


def _untaken(free: list[int], pairs: list[tuple[int, int]]) -> list[int]:
    """The detections of ``free`` left after ``pairs`` (track, position in ``free``)."""
    taken = {b for _, b in pairs}
    return [j for b, j in enumerate(free) if b not in taken]

