"""What a re-run changed: warnings gone and new, targets renamed, 3D samples moved.

Pure comparisons of two snapshots of a trial's outputs (in memory),
so the page can say in a line what the person's corrections did.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from tracker.artefacts import Points3D, Tracks2D

__all__ = ["Snapshot", "snapshot", "compare"]


@dataclass(frozen=True)
class Snapshot:
    """The outputs a re-run is compared on.

    Attributes
    ----------
    warnings : tuple of str
    tracks : dict of str to Tracks2D
        Each camera's ``tracks2d.csv`` rows.
    points : Points3D or None
    """

    warnings: tuple[str, ...]
    tracks: Mapping[str, Tracks2D]
    points: Points3D | None


def snapshot(trial) -> Snapshot:
    """A :class:`Snapshot` of a :class:`~tracker.review.model.ReviewTrial` as it is now."""
    return Snapshot(tuple(w.text for w in trial.warnings), trial.tracks, trial.points)


def renamed(before, after, *, min_share: float = 0.5) -> list[dict]:
    """Tracks that kept their detected positions but changed name, per camera.

    A target of ``after`` whose detected ``(frame, u, v)`` rows are, for at
    least ``min_share`` of them, rows of one other target of ``before`` in
    the same camera was renamed from it.

    Returns
    -------
    list of dict
        ``{"camera", "from", "to"}``.
    """
    def rows(tracks: Mapping[str, Tracks2D]):
        for camera, t in tracks.items():
            keep = t.source == "detected"
            yield from zip([camera] * int(keep.sum()), t.frame[keep], np.round(t.u[keep], 3),
                           np.round(t.v[keep], 3), t.target[keep])

    owner = {(c, int(f), float(u), float(v)): t for c, f, u, v, t in rows(before)}
    votes: dict[tuple[str, str], Counter] = defaultdict(Counter)
    totals: Counter = Counter()
    for c, f, u, v, t in rows(after):
        totals[(c, t)] += 1
        old = owner.get((c, int(f), float(u), float(v)))
        if old is not None:
            votes[(c, t)][old] += 1
    out = []
    for (camera, target), counter in sorted(votes.items()):
        old, count = counter.most_common(1)[0]
        if old != target and count >= min_share * totals[(camera, target)]:
            out.append({"camera": camera, "from": old, "to": target})
    return out


def moved_samples(before, after, tolerance: float = 1e-6) -> dict[str, dict]:
    """Per target: 3D samples before and after, and how many changed (moved, appeared or went)."""
    out = {}
    if before is None or after is None:
        return out
    for name in dict.fromkeys(list(before.names) + list(after.names)):
        def series(points):
            if name not in points.names:
                return {}
            p = points.names.index(name)
            return {round(float(t), 6): points.points[i, p] for i, t in enumerate(points.times)
                    if np.isfinite(points.points[i, p]).all()}
        old, new = series(before), series(after)
        changed = sum(1 for t in set(old) | set(new)
                      if t not in old or t not in new or np.abs(old[t] - new[t]).max() > tolerance)
        out[name] = {"before": len(old), "after": len(new), "changed": changed}
    return out


def compare(before: Snapshot, after: Snapshot) -> dict:
    """What changed between two snapshots, JSON-able."""
    return {
        "warnings_gone": [w for w in before.warnings if w not in after.warnings],
        "warnings_new": [w for w in after.warnings if w not in before.warnings],
        "renamed": renamed(before.tracks, after.tracks),
        "points": moved_samples(before.points, after.points),
    }
