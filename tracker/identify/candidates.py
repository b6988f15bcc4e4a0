"""How bead-like each static point is: what makes the structure the structure.

The structure's beads are many points of one size, seen steadily in every
calibration frame, each bright against its own surroundings. Clutter in a
room (highlights on posters, objects on shelves) is static too, but comes in
all sizes, is often dim (near the detection threshold, so it comes and goes)
and rarely twelve of a kind. :func:`bead_likeness` scores each static point
by these properties so that, when a room offers more candidates than the
identification searches, the least bead-like are the ones set aside; which
are beads is still decided by the fit of a DLT (:mod:`.identify`).
"""

from __future__ import annotations

import numpy as np

from tracker.identify.static import StaticConstellation

#: Beads of one size differ in image diameter by perspective (the structure's
#: depth over the camera distance, ~+-15 %) and measurement: within this factor.
_SIZE_FACTOR = 1.3


def _kin_fraction(log_values: np.ndarray, weight: np.ndarray, width: float,
                  n_beads: int) -> np.ndarray:
    """Share of ``n_beads - 1`` kin each point has: others within ``width`` in log value.

    Parameters
    ----------
    log_values : ndarray of shape (N,)
    weight : ndarray of shape (N,)
        How much each other point counts (its presence), 0..1.
    width : float
        Log-ratio within which two points are of a kind.
    n_beads : int

    Returns
    -------
    ndarray of shape (N,), in [0, 1]
        1 when at least ``n_beads - 1`` (weighted) others are of its kind.
    """
    near = np.abs(log_values[:, None] - log_values[None, :]) <= width
    np.fill_diagonal(near, False)
    kin = near.astype(float) @ weight
    return np.minimum(kin / max(n_beads - 1, 1), 1.0)


def bead_likeness(constellation: StaticConstellation, n_frames: int, *,
                  n_beads: int) -> np.ndarray:
    """A score in [0, 1] per static point: how much it looks like one of the beads.

    Parameters
    ----------
    constellation : StaticConstellation
        Static points of the calibration frames; ``attributes`` (N, 2) the
        median blob diameter (px) and background-subtracted peak (grey
        levels), or (N, 0) when unknown (then only presence counts).
    n_frames : int
        Number of calibration frames the constellation was built from.
    n_beads : int
        Number of points in the structure.

    Returns
    -------
    ndarray of shape (N,)
        The product of: the fraction of frames the point was seen in; the
        share of ``n_beads - 1`` other points within a factor 1.3 of its
        diameter (beads are of one size; a poster's spots are of many); and
        its peak relative to the median peak of the ``n_beads`` brightest
        (clutter near the detection threshold is dim), capped at 1.
    """
    presence = np.clip(constellation.count / max(n_frames, 1), 0.0, 1.0)
    score = presence.astype(float)
    attributes = constellation.attributes
    if attributes.shape[1] >= 1 and len(score):
        diameter = np.maximum(attributes[:, 0], 1e-6)
        score = score * _kin_fraction(np.log(diameter), presence, np.log(_SIZE_FACTOR), n_beads)
    if attributes.shape[1] >= 2 and len(score):
        peak = np.maximum(attributes[:, 1], 0.0)
        reference = np.median(np.sort(peak)[::-1][:n_beads])
        if reference > 0:
            score = score * np.minimum(peak / reference, 1.0)
    return score
