"""A target across cameras: the tracks that are one target, their samples, and the naming options.

What cross-camera naming (:mod:`tracker.stages.naming`) and re-identification
(:mod:`tracker.stages.reidentify`) share: a target is a set of tracks per camera
(:class:`_Target`); :func:`track_samples` and :func:`target_uv` give a
track's and a target's image positions at given times; two targets can
join when no camera sees both at once (:func:`_compatible`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.timematch import time_match
from tracker.artefacts import Tracks2D

__all__ = ["NamingParams", "track_samples", "target_uv"]


@dataclass(frozen=True)
class NamingParams:
    """Options of cross-camera naming.

    Attributes
    ----------
    max_residual_px : float
        Largest reprojection residual (pixels) of a sample at which two
        tracks' rays meet.
    min_overlap : int
        Fewest common samples for a pair to count.
    min_overlap_fraction : float
        Least share of the shorter track's samples that the pair shares.
    min_consistent_fraction : float
        Least share of the common samples whose residual is within
        ``max_residual_px``.
    max_gap_s : float
        Longest gap (seconds) bridged when comparing tracks at common times.
    targets : int or None
        The number of real markers, when known (``--targets`` or the
        corrections file); None decides it from the evidence.
    max_rejoin_gap_s : float
        Longest time (s) a target may be hidden from every camera and still
        be recognised when it returns (:mod:`tracker.stages.reidentify`).
    """

    max_residual_px: float = 4.0
    min_overlap: int = 8
    min_overlap_fraction: float = 0.3
    min_consistent_fraction: float = 0.8
    max_gap_s: float = 0.025
    targets: int | None = None
    max_rejoin_gap_s: float = 0.5

    def __post_init__(self):
        if not self.max_residual_px > 0:
            raise ValueError("max_residual_px must be positive")
        if self.min_overlap < 1:
            raise ValueError("min_overlap must be at least 1")
        for name in ("min_overlap_fraction", "min_consistent_fraction"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must lie in (0, 1]")
        if self.targets is not None and (isinstance(self.targets, bool) or int(self.targets) != self.targets
                                         or self.targets < 1):
            raise ValueError("targets must be a whole number of at least 1")
        if not self.max_rejoin_gap_s >= 0:
            raise ValueError("max_rejoin_gap_s must not be negative")


@dataclass
class _Target:
    members: dict[int, list[str]] = field(default_factory=dict)  # camera index -> track names
    manual_names: set[str] = field(default_factory=set)


def track_samples(tracks: Tracks2D, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Observed (not predicted) samples of one track that have a time: times (n,), uv (n, 2)."""
    keep = (tracks.target == name) & (tracks.source != "predicted")
    keep &= np.isfinite(tracks.u) & np.isfinite(tracks.v) & np.isfinite(tracks.time)
    order = np.argsort(tracks.time[keep], kind="stable")
    times = tracks.time[keep][order]
    uv = np.column_stack([tracks.u[keep], tracks.v[keep]])[order]
    return times, uv


def target_uv(tracks: Tracks2D, names: list[str], times: np.ndarray, max_gap_s: float) -> np.ndarray:
    """One camera's image position of a target at ``times``, from its tracks.

    Returns (len(times), 2) pixels, NaN where none of the tracks covers the time.
    """
    out = np.full((len(times), 2), np.nan)
    for name in names:
        t, uv = track_samples(tracks, name)
        if len(t) == 0:
            continue
        matched = time_match(t, uv, times, method="linear", max_gap=max_gap_s)
        fill = np.isnan(out[:, 0]) & np.isfinite(matched[:, 0])
        out[fill] = matched[fill]
    return out


def _time_span(tracks: Tracks2D, name: str) -> tuple[float, float]:
    times = tracks.time[tracks.target == name]
    times = times[np.isfinite(times)]
    return (float(times.min()), float(times.max())) if len(times) else (np.inf, -np.inf)


def _overlaps(tracks: Tracks2D, name: str, others: list[str]) -> bool:
    start, stop = _time_span(tracks, name)
    for other in others:
        o_start, o_stop = _time_span(tracks, other)
        if start <= o_stop and o_start <= stop:
            return True
    return False


def _compatible(a: _Target, b: _Target, tracks: Sequence[Tracks2D]) -> bool:
    """True when no camera has tracks of ``a`` and ``b`` at the same time."""
    return not any(c in a.members and any(_overlaps(tracks[c], n, a.members[c]) for n in names)
                   for c, names in b.members.items())


def _joined(a: _Target, b: _Target) -> _Target:
    members = {c: list(n) for c, n in a.members.items()}
    for c, names in b.members.items():
        members.setdefault(c, []).extend(names)
    return _Target(members, a.manual_names | b.manual_names)
