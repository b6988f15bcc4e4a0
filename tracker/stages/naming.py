"""Cross-camera naming: the same target gets the same name in every camera.

Each camera's tracker names its tracks on its own (``T1``, ``T2``, … or a
person's names from the corrections file). Two tracks in two calibrated
cameras belong to the same target when their rays meet, consistently, over
many frames: intersect them at the times both saw the target and take the
median reprojection residual as the cost. Cameras are taken in order; every
new camera's tracks are matched against the targets built so far (with all
the cameras those already have, so a third camera is checked against a 3D
point, not a pair). A track that matches nothing starts a new target, seen by
one camera so far.

Assignment is greedy on ascending cost under two constraints: a target takes
at most one track per camera at any time (tracks of one camera that do not
overlap in time may both join it: a track broken by a long occlusion), and a
track joins at most one target. Greedy on a sorted cost list equals the
Hungarian optimum whenever the costs separate true and false pairs, which
the gate ``max_residual_px`` is chosen to ensure; it also handles the broken
tracks the Hungarian method cannot.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera
from solver.intersection import intersect
from solver.timematch import time_match
from tracker.tracking import Tracks2D

log = logging.getLogger(__name__)

__all__ = ["NamingParams", "TargetNaming", "name_targets", "rename_tracks"]


@dataclass(frozen=True)
class NamingParams:
    """Options of cross-camera naming.

    Attributes
    ----------
    max_residual_px : float
        Largest median reprojection residual (pixels) at which two tracks are
        taken to be the same target.
    min_overlap : int
        Fewest common samples for a cost to count.
    max_gap_s : float
        Longest gap (seconds) bridged when comparing tracks at common times.
    """

    max_residual_px: float = 4.0
    min_overlap: int = 5
    max_gap_s: float = 0.025

    def __post_init__(self):
        if not self.max_residual_px > 0:
            raise ValueError("max_residual_px must be positive")
        if self.min_overlap < 1:
            raise ValueError("min_overlap must be at least 1")


@dataclass
class _Target:
    members: dict[int, list[str]] = field(default_factory=dict)  # camera index -> track names
    manual_names: set[str] = field(default_factory=set)


@dataclass(frozen=True)
class TargetNaming:
    """The result of cross-camera naming.

    Attributes
    ----------
    mapping : list of dict
        Per camera, ``{track name: target name}``.
    cameras_per_target : dict
        ``{target name: number of cameras whose tracks joined it}``.
    costs : dict
        ``{(camera, track): median residual px}`` of each accepted join.
    warnings : list of str
        Conflicts and targets seen by one camera only.
    """

    mapping: list[dict[str, str]]
    cameras_per_target: dict[str, int]
    costs: dict[tuple[int, str], float]
    warnings: list[str]


def _samples(tracks: Tracks2D, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Observed (not predicted) samples of one track: times (n,), uv (n, 2)."""
    keep = (tracks.target == name) & (tracks.source != "predicted")
    keep &= np.isfinite(tracks.u) & np.isfinite(tracks.v) & np.isfinite(tracks.time)  # untimed frames: no time to match
    order = np.argsort(tracks.time[keep], kind="stable")
    times = tracks.time[keep][order]
    uv = np.column_stack([tracks.u[keep], tracks.v[keep]])[order]
    return times, uv


def _uv_at(tracks: Tracks2D, names: list[str], times: np.ndarray, max_gap_s: float) -> np.ndarray:
    """One camera's image position of a target at ``times``, from its tracks.

    Returns (len(times), 2) pixels, NaN where none of the tracks covers the time.
    """
    out = np.full((len(times), 2), np.nan)
    for name in names:
        t, uv = _samples(tracks, name)
        if len(t) == 0:
            continue
        matched = time_match(t, uv, times, method="linear", max_gap=max_gap_s)
        fill = np.isnan(out[:, 0]) & np.isfinite(matched[:, 0])
        out[fill] = matched[fill]
    return out


def _join_cost(
    cameras: Sequence[DLTCamera],
    tracks: Sequence[Tracks2D],
    camera: int,
    track: str,
    target: _Target,
    params: NamingParams,
) -> float:
    """Median residual (px) of intersecting ``track`` with ``target``'s cameras."""
    times, uv = _samples(tracks[camera], track)
    others = sorted(target.members)
    views = [uv] + [_uv_at(tracks[c], target.members[c], times, params.max_gap_s) for c in others]
    image_points = np.stack(views)  # (C, n, 2)
    result = intersect([cameras[camera]] + [cameras[c] for c in others], image_points)
    ok = result.n_cameras >= 2
    if ok.sum() < params.min_overlap:
        return np.inf
    return float(np.median(result.residual[ok]))


def _time_span(tracks: Tracks2D, name: str) -> tuple[float, float]:
    times = tracks.time[tracks.target == name]
    return float(np.nanmin(times)), float(np.nanmax(times))


def _overlaps(tracks: Tracks2D, name: str, others: list[str]) -> bool:
    start, stop = _time_span(tracks, name)
    for other in others:
        o_start, o_stop = _time_span(tracks, other)
        if start <= o_stop and o_start <= stop:
            return True
    return False


def _manual_names(tracks: Tracks2D) -> set[str]:
    return set(np.unique(tracks.target[tracks.source == "manual"]).tolist())


def name_targets(
    cameras: Sequence[DLTCamera],
    tracks: Sequence[Tracks2D],
    camera_names: Sequence[str],
    params: NamingParams = NamingParams(),
) -> TargetNaming:
    """Give each target one name across all cameras.

    Parameters
    ----------
    cameras : sequence of DLTCamera
        The calibrated cameras, in command-line order.
    tracks : sequence of Tracks2D
        Each camera's 2D tracks (motion frames), named by that camera's tracker.
    camera_names : sequence of str
        For messages.
    params : NamingParams

    Returns
    -------
    TargetNaming
        Names taken from the corrections file where a person gave them
        (tracks with ``manual`` rows), otherwise ``T1``, ``T2``, … in order of
        first appearance.
    """
    targets: list[_Target] = []
    costs: dict[tuple[int, str], float] = {}
    warnings: list[str] = []
    for c, camera_tracks in enumerate(tracks):
        manual = _manual_names(camera_tracks)
        names = [str(n) for n in np.unique(camera_tracks.target)]
        pairs = []
        for name in names:
            for g, target in enumerate(targets):
                if c in target.members and _overlaps(camera_tracks, name, target.members[c]):
                    continue
                cost = _join_cost(cameras, tracks, c, name, target, params)
                if cost <= params.max_residual_px:
                    pairs.append((cost, name, g))
        joined: set[str] = set()
        for cost, name, g in sorted(pairs):
            target = targets[g]
            if name in joined:
                continue
            if c in target.members and _overlaps(camera_tracks, name, target.members[c]):
                continue
            target.members.setdefault(c, []).append(name)
            if name in manual:
                target.manual_names.add(name)
            costs[(c, name)] = cost
            joined.add(name)
        for name in names:
            if name not in joined:
                new = _Target(members={c: [name]})
                if name in manual:
                    new.manual_names.add(name)
                targets.append(new)
    return _assign_names(targets, tracks, camera_names, costs, warnings)


def _first_time(target: _Target, tracks: Sequence[Tracks2D]) -> float:
    return min(_time_span(tracks[c], n)[0] for c, names in target.members.items() for n in names)


def _assign_names(targets, tracks, camera_names, costs, warnings) -> TargetNaming:
    targets = sorted(targets, key=lambda t: _first_time(t, tracks))
    used = {n for t in targets for n in t.manual_names}
    mapping: list[dict[str, str]] = [dict() for _ in tracks]
    per_target: dict[str, int] = {}
    counter = 0
    for target in targets:
        if target.manual_names:
            name = sorted(target.manual_names)[0]
            if len(target.manual_names) > 1:
                warnings.append(
                    f"the corrections file names one target {sorted(target.manual_names)} in "
                    f"different cameras; using {name!r}: fix the corrections file"
                )
        else:
            counter += 1
            while f"T{counter}" in used:
                counter += 1
            name = f"T{counter}"
        if name in per_target:  # one manual name on two targets the rays keep apart
            warnings.append(
                f"target {name!r} was named in cameras whose rays do not meet; "
                f"check the corrections file's rows for {name!r}"
            )
        for c, names in target.members.items():
            for track in names:
                mapping[c][track] = name
        per_target[name] = max(per_target.get(name, 0), len(target.members))
    for name, n in per_target.items():
        if n < 2:
            warnings.append(f"target {name} was seen by one camera only: it has no 3D trajectory")
    return TargetNaming(mapping, per_target, costs, warnings)


def rename_tracks(tracks: Tracks2D, mapping: dict[str, str]) -> Tracks2D:
    """A copy of ``tracks`` with target names replaced through ``mapping``."""
    renamed = np.array([mapping.get(str(n), str(n)) for n in tracks.target], dtype=object)
    return dataclasses.replace(tracks, target=renamed)
