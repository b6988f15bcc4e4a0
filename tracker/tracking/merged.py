"""Merged blobs: two targets whose images overlap give one blob, its centroid between them.

A confirmed track's detection is withheld (the track coasts; its row is
``predicted`` with ``merged`` set) when a confirmed neighbour that got no
detection is predicted within ``merge_distance_px`` and has the detection in
its gate, or pulls it: the innovation towards that neighbour exceeds
``merge_pull_sigma`` standard deviations (:func:`_merged`, :func:`_partner`).
The neighbour coasts too and is flagged. With blob sizes, a detection is
also withheld when its brightness ``peak × diameter²`` exceeds
``merge_brightness`` × the track's reference. A new track takes one
target's brightness from the nearest confirmed track close by, alive or
ended lately (:func:`_born_merged`, :func:`_single_brightness`); until it
has a reference of its own, a detection brighter than ``merge_brightness`` ×
that is two targets (:func:`_still_merged`).
"""

from __future__ import annotations

import math

import numpy as np

from .kalman import _Track
from .params import TrackingParams


def _merged(confirmed: list[_Track], taken: dict[int, int], in_gate: np.ndarray, dets: np.ndarray,
            free: list[int], brightness: list[float] | None, params: TrackingParams
            ) -> tuple[set[int], set[int]]:
    """Indices (into ``confirmed``) of the tracks whose detection is a merged blob, and of their partners.

    Parameters
    ----------
    confirmed : list of _Track
        Predicted to this frame.
    taken : dict
        {track index: position in ``free``} of the assignment.
    in_gate : ndarray of shape (T, len(free)), bool
        Gates of the assignment.
    dets : ndarray of shape (M, 2)
        The frame's detections, px.
    free : list of int
        The rows of ``dets`` the assignment was given.
    brightness : list of float, or None
        ``peak × diameter²`` per row of ``dets``.
    params : TrackingParams

    Returns
    -------
    withheld : set of int
        Tracks whose assigned detection is withheld.
    partners : set of int
        The unassigned neighbours found merged into those detections (for
        the brightness test: those predicted within ``merge_distance_px``).

    Notes
    -----
    A detection is merged when its brightness is ``merge_brightness`` × the
    track's reference (:meth:`_Track.reference_brightness`), or when a
    confirmed neighbour with no detection, predicted within
    ``merge_distance_px``, has it in its gate or pulls it: its innovation
    ``y`` along the unit vector ``e`` to the neighbour exceeds
    ``merge_pull_sigma`` · √(eᵀ S e), S the innovation covariance.
    """
    withheld: set[int] = set()
    partners: set[int] = set()
    unassigned = [b for b in range(len(confirmed)) if b not in taken]
    for a, column in taken.items():
        track, det = confirmed[a], free[column]
        if unassigned:
            partner = _partner(track, [confirmed[b] for b in unassigned], in_gate[unassigned, column], dets[det],
                               params)
            if partner is not None:
                withheld.add(a)
                partners.add(unassigned[partner])
                continue
        if brightness is not None:
            reference = track.reference_brightness()
            if reference is not None and brightness[det] > params.merge_brightness * reference:
                withheld.add(a)
                z = dets[det]
                partners.update(b for b in unassigned if math.hypot(
                    confirmed[b].kf.x.item(0) - z[0], confirmed[b].kf.x.item(confirmed[b].order) - z[1]
                ) < params.merge_distance_px)
    return withheld, partners


def _still_merged(track: _Track, brightness: float, time: float, params: TrackingParams) -> bool:
    """True if ``brightness`` is two targets' by the scale a young track took from a neighbour at birth.

    The scale holds until the track has a reference of its own. For a track
    born on a detection that was not itself merged, at most ``max_coast_s``
    after its birth: a target truly brighter than the neighbour it was born
    beside loses no more than that. A track born merged keeps it (the blob
    of a long merge stays as bright until the targets part).
    """
    if track.inherited is None or track.reference_brightness() is not None:
        return False
    young = track.born_merged or time - track.born <= params.max_coast_s
    return young and brightness > params.merge_brightness * track.inherited


def _single_brightness(z: np.ndarray, tracks: list[_Track], ended: list[tuple[float, float, float, float]],
                       merge_px: float) -> tuple[float | None, list[int]]:
    """One target's brightness near ``z``, and the numbers of the confirmed tracks within ``merge_px``.

    The brightness is the reference of the nearest confirmed track within
    ``merge_px`` of ``z`` (predicted position), alive or ended lately
    (``ended``: time, u, v, reference); None if there is none.
    """
    best, best_d, near = None, merge_px, []
    for tr in tracks:
        if tr.confirmed:
            d = math.hypot(tr.kf.x.item(0) - z[0], tr.kf.x.item(tr.order) - z[1])
            if d < merge_px:
                near.append(tr.number)
                reference = tr.reference_brightness()
                if reference is not None and d < best_d:
                    best, best_d = reference, d
    for _, u, v, reference in ended:
        d = math.hypot(u - z[0], v - z[1])
        if d < best_d:
            best, best_d = reference, d
    return best, near


def _partner(track: _Track, others: list[_Track], in_their_gates: np.ndarray, z: np.ndarray,
             params: TrackingParams) -> int | None:
    """Index into ``others`` (unassigned tracks) of one whose image merged into ``track``'s detection ``z``, or None."""
    u, v, s_uu, s_uv, s_vu, s_vv = track.prediction()
    for k, (other, in_gate) in enumerate(zip(others, in_their_gates.tolist())):
        eu, ev = other.kf.x.item(0) - u, other.kf.x.item(other.order) - v
        separation = math.hypot(eu, ev)
        if separation >= params.merge_distance_px:
            continue
        if in_gate or separation == 0.0:
            return k
        eu, ev = eu / separation, ev / separation
        pull = (z[0] - u) * eu + (z[1] - v) * ev
        variance = s_uu * eu * eu + (s_uv + s_vu) * eu * ev + s_vv * ev * ev
        if pull > params.merge_pull_sigma * math.sqrt(variance):
            return k
    return None



def _born_merged(dets: np.ndarray, free: list[int], brightness: list[float], tracks: list[_Track],
                 ended: list[tuple[float, float, float, float]], hits: dict[int, int], params: TrackingParams
                 ) -> tuple[dict[int, float], set[int], set[int]]:
    """Which of the detections left for births are two targets' images merged.

    Parameters
    ----------
    dets : ndarray of shape (M, 2)
        The frame's detections, px.
    free : list of int
        The rows of ``dets`` no track took: each starts a track.
    brightness : list of float
        ``peak × diameter²`` per row of ``dets``.
    tracks : list of _Track
        Every track, predicted to this frame.
    ended : list of (time, u, v, reference)
        Confirmed tracks that ended lately, with their brightness reference.
    hits : dict
        {track number: row of ``dets``} of this frame's assignment.
    params : TrackingParams

    Returns
    -------
    singles : dict
        {row of ``dets``: one target's brightness near it}, for the rows
        with a confirmed track (alive or ended) close by.
    born_merged : set of int
        Rows brighter than ``merge_brightness`` × that: born as merged blobs.
    partners : set of int
        Numbers of the close confirmed tracks that got no detection: they
        coast for the merged blob.
    """
    singles: dict[int, float] = {}
    born_merged: set[int] = set()
    partners: set[int] = set()
    for j in free:
        single, near = _single_brightness(dets[j], tracks, ended, params.merge_distance_px)
        if single is not None:
            singles[j] = single
            if brightness[j] > params.merge_brightness * single:
                born_merged.add(j)
                partners.update(n for n in near if n not in hits)
    return singles, born_merged, partners
