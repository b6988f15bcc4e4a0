"""Calibration frames: the points that stay put, and how long they do."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from solver.errors import InputError

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Static constellation
# --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StaticConstellation:
    """Points that stay put through the calibration frames.

    Attributes
    ----------
    uv : ndarray of shape (N, 2)
        Mean position of each static point over the frames it was seen in, px.
    spread : ndarray of shape (N,)
        RMS distance of the per-frame positions from that mean, px.
    count : ndarray of shape (N,)
        Number of frames in which the point was seen (int).
    attributes : ndarray of shape (N, K)
        Median over those frames of each per-detection attribute passed
        (e.g. diameter and peak); K = 0 when none were.
    """

    uv: np.ndarray
    spread: np.ndarray
    count: np.ndarray
    attributes: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.attributes is None:
            object.__setattr__(self, "attributes", np.empty((len(self.uv), 0)))


def _check_frames(frames_uv: Sequence[np.ndarray], where: str) -> list[np.ndarray]:
    """Validate a sequence of per-frame (N_i, 2) point arrays."""
    frames = []
    for index, points in enumerate(frames_uv):
        array = np.asarray(points, dtype=np.float64)
        if array.size == 0:
            array = array.reshape(0, 2)
        if array.ndim != 2 or array.shape[1] != 2:
            raise InputError(
                f"{where}: frame {index} points must have shape (N, 2), got "
                f"{array.shape}; pass one (u, v) row per detected blob."
            )
        if not np.isfinite(array).all():
            raise InputError(
                f"{where}: frame {index} has NaN or inf coordinates; pass only "
                "detected blobs."
            )
        frames.append(array)
    if not frames:
        raise InputError(f"{where}: no frames given; pass the calibration frames' blobs.")
    return frames


def _group_median(values: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """Median of ``values`` (K,) within each of ``n_groups`` groups (K,) int, all non-empty."""
    order = np.lexsort((values, group))
    size = np.bincount(group, minlength=n_groups)
    start = np.concatenate([[0], np.cumsum(size)[:-1]])
    sorted_values = values[order]
    return 0.5 * (sorted_values[start + (size - 1) // 2] + sorted_values[start + size // 2])


def _stacked_attributes(attributes, frames: list[np.ndarray]) -> np.ndarray:
    """Per-detection attributes of all frames as one (B, K) array (K = 0 without)."""
    total = sum(len(f) for f in frames)
    if attributes is None:
        return np.empty((total, 0))
    arrays = [np.asarray(a, dtype=np.float64).reshape(len(f), -1)
              for a, f in zip(attributes, frames, strict=True)]
    return np.concatenate(arrays) if arrays else np.empty((total, 0))


def static_constellation(
    frames_uv: Sequence[np.ndarray],
    *,
    tolerance_px: float = 1.0,
    min_fraction: float = 0.5,
    attributes: Sequence[np.ndarray] | None = None,
) -> StaticConstellation:
    """Points present at the same place in most calibration frames, averaged.

    Parameters
    ----------
    frames_uv : sequence of ndarray of shape (N_i, 2)
        Detected blob centres of each calibration frame, px.
    tolerance_px : float, default 1.0
        How far (px) one frame's detection of a static point may lie from the
        point's median position.
    min_fraction : float, default 0.5
        A point is static if it is seen in more than this fraction of the
        frames.
    attributes : sequence of ndarray of shape (N_i, K), optional
        Per-detection values (e.g. blob diameter and peak) whose per-point
        median is returned in ``attributes``.

    Returns
    -------
    StaticConstellation
        Sorted by ``v`` then ``u`` (top to bottom, then left to right).

    Raises
    ------
    InputError
        If a frame's array has the wrong shape or non-finite values, or the
        parameters are out of range.

    Notes
    -----
    All detections are pooled and linked when closer than ``tolerance_px``
    (connected components of a k-d tree's neighbour pairs). A component is a
    static point if its members come from more than ``min_fraction`` of the
    frames; within it, each frame contributes the one detection nearest the
    component's median and only if within ``tolerance_px`` of it, so a moving
    target passing a bead neither drags the mean nor adds a point.
    """
    frames = _check_frames(frames_uv, "static_constellation")
    if not tolerance_px > 0:
        raise InputError(
            f"static_constellation: tolerance_px must be > 0, got {tolerance_px}."
        )
    if not 0.0 <= min_fraction < 1.0:
        raise InputError(
            f"static_constellation: min_fraction must be in [0, 1), got {min_fraction}."
        )
    n_frames = len(frames)
    points = np.concatenate(frames)
    frame_of = np.repeat(np.arange(n_frames), [len(f) for f in frames])
    values = _stacked_attributes(attributes, frames)
    empty = StaticConstellation(np.empty((0, 2)), np.empty(0), np.empty(0, dtype=int),
                                np.empty((0, values.shape[1])))
    if len(points) == 0:
        return empty

    pairs = cKDTree(points).query_pairs(tolerance_px, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
        shape=(len(points), len(points)),
    )
    n_components, label = connected_components(graph, directed=False)
    frames_per_component = np.zeros(n_components, dtype=int)
    unique_pairs = np.unique(np.stack([label, frame_of], axis=1), axis=0)
    np.add.at(frames_per_component, unique_pairs[:, 0], 1)
    candidates = np.flatnonzero(frames_per_component > min_fraction * n_frames)

    member = np.isin(label, candidates)
    label, frame_of, xy, values = label[member], frame_of[member], points[member], values[member]
    _, group = np.unique(label, return_inverse=True)
    n_groups = len(candidates)
    median = np.stack([_group_median(xy[:, k], group, n_groups) for k in range(2)], axis=1)
    distance = np.linalg.norm(xy - median[group], axis=1)
    # per (point, frame): the detection nearest the point's median, if close
    order = np.lexsort((distance, frame_of, group))
    first = np.ones(len(order), dtype=bool)
    first[1:] = (group[order][1:] != group[order][:-1]) | (
        frame_of[order][1:] != frame_of[order][:-1])
    chosen = order[first]
    chosen = chosen[distance[chosen] <= tolerance_px]
    count = np.bincount(group[chosen], minlength=n_groups)
    static = count > min_fraction * n_frames
    if not static.any():
        return empty
    total = np.stack([np.bincount(group[chosen], xy[chosen, k], n_groups) for k in range(2)],
                     axis=1)
    mean = total / np.maximum(count, 1)[:, None]
    squared = np.sum((xy[chosen] - mean[group[chosen]]) ** 2, axis=1)
    spread = np.sqrt(np.bincount(group[chosen], squared, n_groups) / np.maximum(count, 1))
    medians = np.empty((n_groups, values.shape[1]))
    for k in range(values.shape[1]):
        # every static group has a chosen detection; the others are dropped below
        medians[:, k] = np.nan
        seen = np.bincount(group[chosen], minlength=n_groups) > 0
        _, local = np.unique(group[chosen], return_inverse=True)
        medians[seen, k] = _group_median(values[chosen, k], local, int(seen.sum()))
    uv, spread, count, medians = mean[static], spread[static], count[static], medians[static]
    order = np.lexsort((uv[:, 0], uv[:, 1]))
    result = StaticConstellation(uv=uv[order], spread=spread[order], count=count[order],
                                 attributes=medians[order])
    logger.debug(
        "static_constellation: %d static points in %d frames (%d detections)",
        len(uv), n_frames, len(points),
    )
    return result


def count_static_frames(
    frames_uv: Sequence[np.ndarray],
    *,
    tolerance_px: float = 1.0,
    min_frames: int = 5,
    min_fraction: float = 0.75,
    reference: np.ndarray | None = None,
) -> int:
    """How many leading frames show the same static constellation.

    Parameters
    ----------
    frames_uv : sequence of ndarray of shape (N_i, 2)
        Detected blob centres of the video's frames in order, px (at least
        the calibration sequence and a little beyond it).
    tolerance_px : float, default 1.0
        Distance (px) within which a frame's detection counts as a
        constellation point.
    min_frames : int, default 5
        The constellation is taken from the first ``min_frames`` frames; a
        calibration sequence shorter than this is not one.
    min_fraction : float, default 0.75
        A frame shows the constellation when it holds at least this fraction
        of what the first ``min_frames`` frames typically hold (below).
    reference : ndarray of shape (K, 2), optional
        Positions known to be the structure's (control points placed in the
        corrections file), px; they join the constellation with full weight.

    Returns
    -------
    int
        Length of the leading run of frames that show the constellation, or
        0 when that run is shorter than ``min_frames`` or the first frames
        share no static point.

    Raises
    ------
    InputError
        If a frame's array is malformed or the parameters are out of range.

    Notes
    -----
    Each point of the first frames' constellation weighs by the fraction of
    those frames it was seen in, and a frame's score is the weighted
    fraction of the points it shows. A room's clutter near the detection
    threshold comes and goes, so no frame shows every point; a frame is
    still when its score is at least ``min_fraction`` times the median score
    of the first ``min_frames`` frames. When the structure is taken away its
    beads go at once, and the score falls by their share.
    """
    frames = _check_frames(frames_uv, "count_static_frames")
    if int(min_frames) != min_frames or min_frames < 1:
        raise InputError(
            f"count_static_frames: min_frames must be a positive integer, got {min_frames}."
        )
    if not 0.0 < min_fraction <= 1.0:
        raise InputError(
            f"count_static_frames: min_fraction must be in (0, 1], got {min_fraction}."
        )
    if len(frames) < min_frames:
        return 0
    first = static_constellation(frames[:min_frames], tolerance_px=tolerance_px)
    points, weight = first.uv, first.count / min_frames
    if reference is not None and len(reference):
        reference = np.asarray(reference, dtype=np.float64).reshape(-1, 2)
        if len(points):
            distance, _ = cKDTree(reference).query(points, k=1)
            points, weight = points[distance > tolerance_px], weight[distance > tolerance_px]
        points = np.concatenate([points, reference])
        weight = np.concatenate([weight, np.ones(len(reference))])
    if len(points) == 0:
        return 0

    def score(frame_points: np.ndarray) -> float:
        if len(frame_points) == 0:
            return 0.0
        distance, _ = cKDTree(frame_points).query(points, k=1)
        return float(np.sum(weight * (distance <= tolerance_px)) / np.sum(weight))

    typical = float(np.median([score(f) for f in frames[:min_frames]]))
    if typical == 0.0:
        return 0
    run = 0
    for frame_points in frames:
        if score(frame_points) < min_fraction * typical:
            break
        run += 1
    return run if run >= min_frames else 0
