"""Static background: bright spots that stay put through the motion frames.

Posters, floor texture, shelf items and the parked calibration structure make
marker-sized bright spots that :mod:`tracker.blobs` cannot tell from markers
in one frame. Over the motion frames they can be told: a marker on a moving
body moves, a spot of the room is found at the same pixel again and again,
from the first motion frame to the last. :func:`static_spots` learns where
those spots are from the detections of the motion frames (a few numbers per
blob, so it runs after the streamed scan, which keeps every detection:
the calibration frames, where the structure standing still *is* the signal,
are untouched); :func:`at_static_spots` flags each frame's detections that
lie on one, so that the tracker gets the markers and not the room.

A spot is static when it is seen

* in at least ``min_presence`` of the frames of at least ``min_span`` of the
  equal time bins the motion frames are cut into: seen throughout, not in one
  stretch, so a marker that pauses (a foot in stance) is not a spot;
* for at least ``min_seconds`` in all: a pause as long as a short trial is
  not taken for one either;

with its detections within ``radius_px`` of their median. A marker passing
over a static spot loses its detections there for the frame or two it is
within ``radius_px`` of it (the tracker coasts through).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from tracker.errors import ConfigError, check_positive_fields

__all__ = ["StaticParams", "static_spots", "at_static_spots"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StaticParams:
    """Options of :func:`static_spots`, checked on construction.

    Attributes
    ----------
    radius_px : float
        Detections within this of a spot's median position are the spot, px.
    min_presence : float
        Fraction of a time bin's frames a spot must be seen in for the bin to count.
    min_span : float
        Fraction of the time bins a spot must count in.
    bins : int
        Time bins the motion frames are cut into.
    min_seconds : float
        Least time a spot must be seen in all, s.
    """

    radius_px: float = 1.0
    min_presence: float = 0.3
    min_span: float = 0.8
    bins: int = 10
    min_seconds: float = 1.0

    def __post_init__(self) -> None:
        check_positive_fields(self)
        for name in ("min_presence", "min_span"):
            if getattr(self, name) > 1:
                raise ConfigError(f"StaticParams.{name} is {getattr(self, name)}; give a fraction in (0, 1].")
        if int(self.bins) != self.bins:
            raise ConfigError(f"StaticParams.bins is {self.bins}; give an integer.")


def static_spots(
    frames_uv: Sequence[np.ndarray],
    times: np.ndarray,
    params: StaticParams = StaticParams(),
    keep_near: np.ndarray | None = None,
) -> np.ndarray:
    """Positions of the spots that stay put through the given frames.

    Parameters
    ----------
    frames_uv : sequence of F ndarrays of shape (n_i, 2)
        Each frame's detections ``(u, v)``, px.
    times : ndarray of shape (F,)
        The frames' times, s, ascending.
    params : StaticParams
    keep_near : ndarray of shape (M, 2), optional
        Positions, px, that are not to be taken for static spots (a person
        named a target there): spots within 3 ``radius_px`` of one are kept
        out.

    Returns
    -------
    ndarray of shape (K, 2)
        Median position of each static spot's detections, px.
    """
    times = np.asarray(times, float)
    counts = np.array([len(uv) for uv in frames_uv], dtype=np.int64)
    if len(frames_uv) < params.bins or counts.sum() == 0:
        return np.zeros((0, 2))
    uv = np.concatenate([np.asarray(f, float).reshape(-1, 2) for f in frames_uv])
    frame = np.repeat(np.arange(len(frames_uv)), counts)
    good = np.isfinite(uv).all(axis=1)
    uv, frame = uv[good], frame[good]
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    # The fewest detections a static spot has (seen in min_presence of the
    # frames of min_span of the bins), and at least min_seconds' worth.
    least = max(params.min_presence * params.min_span * len(frames_uv), params.min_seconds / max(step, 1e-12))
    if uv.shape[0] < least:
        return np.zeros((0, 2))
    tree = cKDTree(uv)
    spots = [p for p in _candidates(uv, tree, least, params.radius_px)]
    if not spots:
        return np.zeros((0, 2))
    edges = np.linspace(0, len(frames_uv), int(params.bins) + 1).round().astype(np.int64)
    found = []
    for p in spots:
        members = tree.query_ball_point(p, params.radius_px)
        centre = np.median(uv[members], axis=0)
        seen = np.unique(frame[tree.query_ball_point(centre, params.radius_px)])
        if _stays(seen, edges, step, params):
            found.append(centre)
    found = _thin(np.array(found).reshape(-1, 2), params.radius_px)
    if keep_near is not None and len(keep_near) and len(found):
        d, _ = cKDTree(np.asarray(keep_near, float).reshape(-1, 2)).query(found)
        found = found[d > 3 * params.radius_px]
    log.debug("static_spots: %d over %d frames", len(found), len(frames_uv))
    return found


def _candidates(uv: np.ndarray, tree: cKDTree, least: float, radius: float) -> list[np.ndarray]:
    """Positions (px) with at least ``least`` detections within ``radius``: the densest first, one per place.

    Detections are counted on a grid of ``radius`` cells (3 × 3 cells
    around each); only cells that reach ``least`` are looked at, each once.
    """
    cell = np.floor(uv / radius).astype(np.int64)
    cell -= cell.min(axis=0) - 1  # from 1, so that the neighbours' keys below are all >= 0
    width = int(cell[:, 0].max()) + 2
    keys, inverse, per_cell = np.unique(cell[:, 1] * width + cell[:, 0], return_inverse=True, return_counts=True)
    around = np.zeros(keys.size, np.int64)
    for offset in (dv * width + du for du in (-1, 0, 1) for dv in (-1, 0, 1)):
        at = np.minimum(np.searchsorted(keys, keys + offset), keys.size - 1)
        around += np.where(keys[at] == keys + offset, per_cell[at], 0)
    dense = np.flatnonzero(around >= least)
    dense = dense[np.argsort(-around[dense], kind="stable")]
    out: list[np.ndarray] = []
    for k in dense:
        p = uv[inverse.ravel() == k].mean(axis=0)
        if all(np.hypot(*(p - q)) > 2 * radius for q in out):
            out.append(p)
    return out


def _stays(seen: np.ndarray, edges: np.ndarray, step: float, params: StaticParams) -> bool:
    """Whether a spot seen in the frames ``seen`` (indices) is there throughout (bins cut at ``edges``)."""
    if len(seen) * step < params.min_seconds:
        return False
    per_bin = np.histogram(seen, bins=edges)[0] / np.maximum(np.diff(edges), 1)
    return bool(np.mean(per_bin >= params.min_presence) >= params.min_span)


def _thin(points: np.ndarray, radius: float) -> np.ndarray:
    """``points`` (K, 2) less those within ``radius`` of an earlier one."""
    keep: list[np.ndarray] = []
    for p in points:
        if all(np.hypot(*(p - q)) > radius for q in keep):
            keep.append(p)
    return np.array(keep).reshape(-1, 2)


def at_static_spots(frames_uv: Sequence[np.ndarray], spots: np.ndarray, radius_px: float) -> list[np.ndarray]:
    """Per frame, which detections (bool (n_i,)) lie within ``radius_px`` of a static spot (K, 2) px."""
    if len(spots) == 0:
        return [np.zeros(len(uv), bool) for uv in frames_uv]
    uv = [np.asarray(f, float).reshape(-1, 2) for f in frames_uv]
    if not uv:
        return []
    # One query for every frame's detections: each point's nearest spot is
    # found on its own, whatever else is asked with it.
    d, _ = cKDTree(np.asarray(spots, float)).query(np.nan_to_num(np.concatenate(uv), nan=-1e9))
    return np.split(d <= radius_px, np.cumsum([len(f) for f in uv])[:-1])
