"""One camera's 2D tracking: detections in, named tracks out.

:func:`link` (or the frame-by-frame :func:`link_iter`) Kalman-tracks one
camera's detections into a :class:`tracker.artefacts.Tracks2D`;
:func:`filter_tracks` drops the tracks that do not behave like markers;
:func:`static_spots` / :func:`at_static_spots` find the room's spots that
stay put through the motion frames, so they are not tracked. The rejoining
of targets hidden from every camera is a cross-camera step:
:mod:`tracker.stages.reidentify`.
"""

from .markers import (REASONS, MarkerTestParams, background_rows, filter_tracks, split_tracks, track_behaviour,
                      verdicts)
from .params import Assignment, FrameDetections, ManualPoint, TrackingParams
from .static_spots import StaticParams, at_static_spots, static_spots

# The linker brings filterpy and scipy.stats (about a second to import): imported when first used,
# so that a run that tracks nothing (every camera's tracks cached) never pays for it.
_LAZY = {
    "link": ".linker",
    "link_iter": ".linker",
}


def __getattr__(name: str):
    """A name of :data:`_LAZY`, its module imported on first use."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    globals()[name] = value
    return value

__all__ = [
    "Assignment",
    "FrameDetections",
    "ManualPoint",
    "TrackingParams",
    "link",
    "link_iter",
    "REASONS",
    "MarkerTestParams",
    "background_rows",
    "filter_tracks",
    "split_tracks",
    "track_behaviour",
    "verdicts",
    "StaticParams",
    "at_static_spots",
    "static_spots",
]
