"""One camera's 2D tracking: detections in, named tracks out.

:func:`~tracker.tracking.linker.link` (or the frame-by-frame :func:`~tracker.tracking.linker.link_iter`) Kalman-tracks one
camera's detections into a :class:`tracker.artefacts.Tracks2D`;
:func:`filter_tracks` drops the tracks that do not behave like markers;
:func:`static_spots` / :func:`at_static_spots` find the room's spots that
stay put through the motion frames, so they are not tracked. The rejoining
of targets hidden from every camera is a cross-camera step:
:mod:`tracker.stages.reidentify`.
"""

from .markers import (REASONS, MarkerTestParams, background_rows, filter_tracks, split_tracks, track_behaviour,
                      verdicts, without_tracks)
from .params import Assignment, FrameDetections, ManualPoint, TrackingParams
from .static_spots import StaticParams, at_static_spots, static_spots

# The linker (tracker.tracking.linker: link, link_iter) is imported from its
# module, not with the package: it brings filterpy and scipy.stats (about a
# second), which a run that tracks nothing (every camera's tracks cached)
# never needs.

__all__ = [
    "Assignment",
    "FrameDetections",
    "ManualPoint",
    "TrackingParams",
    "REASONS",
    "MarkerTestParams",
    "background_rows",
    "filter_tracks",
    "split_tracks",
    "track_behaviour",
    "verdicts",
    "without_tracks",
    "StaticParams",
    "at_static_spots",
    "static_spots",
]
