"""Targets across occlusions, and which targets are the markers.

Cross-camera naming (:mod:`tracker.stages.naming`) already keeps a target's
name when one camera loses it: the returning track is joined through the
other cameras' view. A marker hidden from *every* camera at once (a limb in
front of it) comes back as a new target. :func:`rejoin_hidden` joins such a
target to the one it continues when, at most ``max_rejoin_gap_s`` later,

- where the ended target had two or more rigid neighbours (targets of its
  body: their distance to it stayed constant over its last
  ``_RIGID_WINDOW_S``), its distances to them are those the ended target
  had (within ``_RIGID_TOLERANCE``), or
- with fewer, its first 3D position is where the ended target's path,
  extrapolated at constant velocity from its last samples, leads: less
  than a quarter as far from it as any other target there.

Among several candidates the one nearest the extrapolated path wins.

:func:`choose_targets` then decides which targets are reported: those a
person named, and those seen by two or more cameras whose rays met; when
the number of markers is known (``NamingParams.targets``), the best
supported ones up to it (most samples in the most cameras). Tracks that no
reported target took are left out and counted.
"""

from __future__ import annotations

import logging

import numpy as np

from solver.intersection import intersect
from tracker.stages.targets import NamingParams, _compatible, _joined, _Target, target_uv, track_samples

log = logging.getLogger(__name__)

__all__ = ["rejoin_hidden", "choose_targets"]

_RIGID_WINDOW_S = 0.3  # how long a neighbour's distance must have held, s
_RIGID_TOLERANCE = 0.05  # relative change of a rigid neighbour's distance allowed across the gap
_PATH_SAMPLES = 5  # samples the ended path is extrapolated from
# Without rigid neighbours, the return must lie this share of the distance to the nearest
# other target from the extrapolated path: a path extrapolated over a few tenths of a
# second can be centimetres off (4.8 cm over 0.17 s on the realistic preset, seed 0).
_PATH_SHARE = 0.25


def _trajectory(cameras, tracks, target: _Target, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A target's 3D samples: times (n,) s and points (n, 3), where ≥ 2 of its cameras saw it."""
    if len(target.members) < 2:
        return np.zeros(0), np.zeros((0, 3))
    reference = max(target.members, key=lambda c: sum(len(track_samples(tracks[c], n)[0])
                                                      for n in target.members[c]))
    times = np.sort(np.concatenate([track_samples(tracks[reference], n)[0] for n in target.members[reference]]))
    order = sorted(target.members)
    views = np.stack([target_uv(tracks[c], target.members[c], times, max_gap_s) for c in order])
    result = intersect([cameras[c] for c in order], views)
    ok = result.n_cameras >= 2
    return times[ok], result.points[ok]


def _position(times: np.ndarray, points: np.ndarray, t: float, tolerance_s: float) -> np.ndarray | None:
    """The sample nearest ``t`` if within ``tolerance_s``, else None."""
    if len(times) == 0:
        return None
    k = int(np.argmin(np.abs(times - t)))
    return points[k] if abs(times[k] - t) <= tolerance_s else None


def _predicted(times: np.ndarray, points: np.ndarray, t: float) -> np.ndarray:
    """Constant-velocity extrapolation of the last samples to ``t``."""
    tt, pp = times[-_PATH_SAMPLES:], points[-_PATH_SAMPLES:]
    if len(tt) < 2:
        return pp[-1]
    slope = np.polyfit(tt - tt[-1], pp, 1)  # (2, 3)
    return slope[1] + slope[0] * (t - tt[-1])


def _rigid_agree(paths, a: int, b: int, t_end: float, t_start: float, tolerance_s: float) -> tuple[int, bool]:
    """Rigid neighbours of the ended target ``a`` and whether ``b``'s distances to them agree."""
    times_a, points_a = paths[a]
    recent = times_a >= t_end - _RIGID_WINDOW_S
    b_start = paths[b][1][0]
    n_rigid, agree = 0, True
    for k, (times_k, points_k) in enumerate(paths):
        if k in (a, b) or len(times_k) == 0:
            continue
        then = np.array([_position(times_k, points_k, t, tolerance_s) is not None for t in times_a[recent]])
        now = _position(times_k, points_k, t_start, tolerance_s)
        if now is None or len(then) < 3 or not then.all():
            continue
        d = np.array([np.linalg.norm(p - _position(times_k, points_k, t, tolerance_s))
                      for p, t in zip(points_a[recent], times_a[recent])])
        if d.std() > _RIGID_TOLERANCE / 3 * d.mean():
            continue
        n_rigid += 1
        agree &= abs(np.linalg.norm(b_start - now) - d[-1]) <= _RIGID_TOLERANCE * d.mean()
    return n_rigid, agree


def _continues(paths, a: int, b: int, params: NamingParams, tolerance_s: float) -> float:
    """How far (3D units) ``b``'s start lies from ``a``'s predicted path, or inf when ``b`` does not continue ``a``."""
    (times_a, points_a), (times_b, points_b) = paths[a], paths[b]
    t_end, t_start = times_a[-1], times_b[0]
    if not 0 < t_start - t_end <= params.max_rejoin_gap_s:
        return np.inf
    error = float(np.linalg.norm(points_b[0] - _predicted(times_a, points_a, t_start)))
    others = [_position(*paths[k], t_start, tolerance_s) for k in range(len(paths)) if k not in (a, b)]
    nearest = min((float(np.linalg.norm(p - points_b[0])) for p in others if p is not None), default=np.inf)
    n_rigid, agree = _rigid_agree(paths, a, b, t_end, t_start, tolerance_s)
    if n_rigid >= 2:
        # The body says where it is; a path extrapolated over a long gap may not.
        return error if agree else np.inf
    return error if error < _PATH_SHARE * nearest else np.inf


def rejoin_hidden(cameras, tracks, targets: list[_Target], params: NamingParams) -> list[_Target]:
    """``targets`` with those that return after being hidden from every camera joined to their past.

    Parameters
    ----------
    cameras : sequence of DLTCamera
    tracks : sequence of Tracks2D
    targets : list of _Target
        From the cross-camera grouping.
    params : NamingParams
        ``max_rejoin_gap_s`` and ``max_gap_s`` are used.
    """
    if params.max_rejoin_gap_s <= 0:
        return targets
    targets = list(targets)
    tolerance_s = max(params.max_gap_s, 0.02)
    while True:
        paths = [_trajectory(cameras, tracks, t, params.max_gap_s) for t in targets]
        options = []
        for a, (times_a, _) in enumerate(paths):
            for b, (times_b, _) in enumerate(paths):
                if a == b or len(times_a) < 2 or len(times_b) == 0:
                    continue
                named = targets[a].manual_names, targets[b].manual_names
                if all(named) and named[0] != named[1]:
                    continue
                if not _compatible(targets[a], targets[b], tracks):
                    continue
                error = _continues(paths, a, b, params, tolerance_s)
                if np.isfinite(error):
                    options.append((error, a, b))
        if not options:
            return targets
        _, a, b = min(options)
        log.debug("target of cameras %s returns as the target of cameras %s", targets[a].members, targets[b].members)
        targets[a] = _joined(targets[a], targets[b])
        del targets[b]


def _support(tracks, target: _Target) -> int:
    return sum(len(track_samples(tracks[c], n)[0]) for c, names in target.members.items() for n in names)


def choose_targets(cameras, tracks, targets: list[_Target], params: NamingParams
                   ) -> tuple[list[_Target], dict[str, int], str]:
    """The targets to report, the tracks left out by reason, and a sentence on how the number was decided."""
    named = [t for t in targets if t.manual_names]
    seen = sorted((t for t in targets if not t.manual_names and len(t.members) >= 2),
                  key=lambda t: (-len(t.members), -_support(tracks, t)))
    single = [t for t in targets if not t.manual_names and len(t.members) < 2]
    if params.targets is None:
        kept = named + seen
        decision = (f"{len(kept)} targets from the evidence: {len(named)} named in the corrections file, "
                    f"{len(seen)} seen by two or more cameras whose rays met over time")
        extra = []
    else:
        room = max(params.targets - len(named), 0)
        kept, extra = named + seen[:room], seen[room:]
        decision = f"{params.targets} targets as stated; {len(kept)} found"
    left_out = {}
    n_single = sum(len(n) for t in single for n in t.members.values())
    if n_single:
        left_out["seen by one camera only"] = n_single
    n_extra = sum(len(n) for t in extra for n in t.members.values())
    if n_extra:
        left_out["beyond the stated number of targets"] = n_extra
    return kept, left_out, decision
