"""Cross-camera naming: the same target gets the same name in every camera.

Each camera's tracker names its tracks on its own (``T1``, ``T2``, … or a
person's names from the corrections file). Two tracks in two calibrated
cameras belong to the same target when their rays meet, consistently, over
time: at the times both saw it, intersect them (the cameras' DLTs) and look
at the reprojection residual of every sample. A pair is a candidate when

- they share at least ``min_overlap`` samples, and at least
  ``min_overlap_fraction`` of the shorter track's samples;
- at least ``min_consistent_fraction`` of the shared samples have a
  residual within ``max_residual_px`` (a robust test: rays of two clutter
  tracks cross in a few frames by chance, not in most of them; a track that
  followed a marker and then a spot of the room fails it);

its cost is the median residual. Candidates are joined greedily on
ascending cost into targets (union of the two tracks' targets) under two
constraints: a target takes at most one track per camera at any time
(tracks of one camera that do not overlap in time may both join it: the
pieces of a track broken by an occlusion, re-associated through the other
cameras' view of the target), and where the joined target is seen by three
or more cameras, every track of the smaller side must meet the other side's
cameras (the 3D point they give, reprojected) by the same test.

Targets hidden from every camera at once come back as new targets; they are
joined to the target they continue by :mod:`tracker.stages.reidentify` (predicted
path and rigid neighbours). Which targets are reported — the number of real
markers — is decided there too.

Greedy on a sorted cost list equals the Hungarian optimum whenever the costs
separate true and false pairs, which the gate ensures; it also handles the
broken tracks the Hungarian method cannot.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera
from solver.intersection import intersect
from tracker.artefacts import Tracks2D
from tracker.stages.reidentify import choose_targets, rejoin_hidden
from tracker.stages.targets import NamingParams, _compatible, _joined, _Target, _time_span, target_uv, track_samples

log = logging.getLogger(__name__)

__all__ = ["TargetNaming", "name_targets", "rename_tracks"]


@dataclass(frozen=True)
class TargetNaming:
    """The result of cross-camera naming.

    Attributes
    ----------
    mapping : list of dict
        Per camera, ``{track name: target name}``; tracks not in it are not
        any reported target's (see ``left_out``).
    cameras_per_target : dict
        ``{target name: number of cameras whose tracks joined it}``.
    costs : dict
        ``{(camera, track): median residual px}`` of each accepted join.
    warnings : list of str
        Conflicts and targets seen by one camera only.
    left_out : dict
        ``{reason: number of tracks}`` of the tracks no reported target took.
    decision : str
        How the number of targets was decided, for the report.
    stated_targets : int or None
        The number of targets stated (``NamingParams.targets``).
    """

    mapping: list[dict[str, str]]
    cameras_per_target: dict[str, int]
    costs: dict[tuple[int, str], float]
    warnings: list[str]
    left_out: dict[str, int] = field(default_factory=dict)
    decision: str = ""
    stated_targets: int | None = None


def _meet(cameras: Sequence[DLTCamera], tracks: Sequence[Tracks2D], camera: int, track: str,
          members: dict[int, list[str]], params: NamingParams) -> float:
    """Median residual (px) of ``track``'s rays with ``members``' cameras, or inf when they do not meet.

    ``members``: {camera: track names} of the other side. The robust tests of
    the module notes decide whether they meet.
    """
    times, uv = track_samples(tracks[camera], track)
    others = sorted(members)
    views = [uv] + [target_uv(tracks[c], members[c], times, params.max_gap_s) for c in others]
    result = intersect([cameras[camera]] + [cameras[c] for c in others], np.stack(views))
    ok = result.n_cameras >= 2
    n = int(ok.sum())
    other_n = sum(len(track_samples(tracks[c], m)[0]) for c in others for m in members[c])
    if n < params.min_overlap or n < params.min_overlap_fraction * min(len(times), max(other_n, 1)):
        return np.inf
    residual = result.residual[ok]
    if np.mean(residual <= params.max_residual_px) < params.min_consistent_fraction:
        return np.inf
    return float(np.median(residual))


def _manual_names(tracks: Tracks2D) -> set[str]:
    return set(np.unique(tracks.target[tracks.source == "manual"]).tolist())


def _candidate_pairs(cameras, tracks, params) -> list[tuple[float, int, str, int, str]]:
    """(cost, camera, track, camera, track) of every pair of tracks whose rays meet."""
    names = [[str(n) for n in np.unique(t.target)] for t in tracks]
    spans = [{n: _time_span(t, n) for n in ns} for t, ns in zip(tracks, names)]
    pairs = []
    for a in range(len(tracks)):
        for b in range(a + 1, len(tracks)):
            for na in names[a]:
                for nb in names[b]:
                    (s0, e0), (s1, e1) = spans[a][na], spans[b][nb]
                    if s0 > e1 or s1 > e0:
                        continue
                    cost = _meet(cameras, tracks, a, na, {b: [nb]}, params)
                    if np.isfinite(cost):
                        pairs.append((cost, a, na, b, nb))
    return sorted(pairs)


def _group(cameras, tracks, params) -> tuple[list[_Target], dict[tuple[int, str], float]]:
    """Tracks grouped into targets by their candidate pairs, cheapest first."""
    owner: dict[tuple[int, str], _Target] = {}
    for c, t in enumerate(tracks):
        manual = _manual_names(t)
        for n in np.unique(t.target):
            owner[(c, str(n))] = _Target({c: [str(n)]}, {str(n)} if n in manual else set())
    costs: dict[tuple[int, str], float] = {}
    for cost, a, na, b, nb in _candidate_pairs(cameras, tracks, params):
        x, y = owner[(a, na)], owner[(b, nb)]
        if x is y or not _compatible(x, y, tracks):
            continue
        if len(set(x.members) | set(y.members)) >= 3 and not _consistent(cameras, tracks, x, y, params):
            continue
        union = _joined(x, y)
        for c, names in union.members.items():
            for n in names:
                owner[(c, n)] = union
        costs.setdefault((a, na), cost)
        costs.setdefault((b, nb), cost)
    unique = list({id(t): t for t in owner.values()}.values())
    return unique, costs


def _consistent(cameras, tracks, x: _Target, y: _Target, params: NamingParams) -> bool:
    """True when every track of the smaller of ``x``, ``y`` meets the other's cameras."""
    small, large = sorted((x, y), key=lambda t: sum(map(len, t.members.values())))
    return all(np.isfinite(_meet(cameras, tracks, c, n, large.members, params))
               for c, names in small.members.items() for n in names)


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
        first appearance; only the targets reported (see
        :func:`tracker.stages.reidentify.choose_targets`) are in ``mapping``.
    """
    targets, costs = _group(cameras, tracks, params)
    targets = rejoin_hidden(cameras, tracks, targets, params)
    kept, left_out, decision = choose_targets(cameras, tracks, targets, params)
    naming = _assign_names(kept, tracks, camera_names, costs, [], left_out, decision)
    return dataclasses.replace(naming, stated_targets=params.targets)


def _first_time(target: _Target, tracks: Sequence[Tracks2D]) -> float:
    return min(_time_span(tracks[c], n)[0] for c, names in target.members.items() for n in names)


def _assign_names(targets, tracks, camera_names, costs, warnings, left_out, decision) -> TargetNaming:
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
    kept_costs = {k: v for k, v in costs.items() if k[1] in mapping[k[0]]}
    return TargetNaming(mapping, per_target, kept_costs, warnings, left_out, decision)


def rename_tracks(tracks: Tracks2D, mapping: dict[str, str]) -> Tracks2D:
    """The rows of the tracks in ``mapping``, their target names replaced through it."""
    keep = np.isin(tracks.target, list(mapping))
    sel = np.flatnonzero(keep)
    renamed = np.array([mapping[str(n)] for n in tracks.target[sel]], dtype=object)
    return dataclasses.replace(
        tracks, frame=tracks.frame[sel], time=tracks.time[sel], target=renamed, u=tracks.u[sel],
        v=tracks.v[sel], source=tracks.source[sel], merged=tracks.merged[sel],
    )
