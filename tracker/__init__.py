"""cine3d's pixel side: videos, timing lights, blobs, tracking, the pipeline.

The command line is ``cine3d`` (:mod:`tracker.cli`); the pipeline's stages
are in :mod:`tracker.stages`; the pure math is the :mod:`solver` package.
"""

from tracker.blobs import BlobParams, Blobs, detect_blobs
from tracker.controlpoints import Identification, identify_control_points, static_constellation
from tracker.corrections import Corrections, read_corrections
from tracker.errors import (
    CalibrationError,
    Cine3dError,
    ConfigError,
    CorrectionsError,
    OutputError,
    TimingError,
    VideoError,
)
from tracker.lights import LightReader, PanelLocation, find_panel, panel_mask, read_frame_time
from tracker.timeline import Timeline, build_timeline
from tracker.tracking import FrameDetections, ManualPoint, Tracks2D, TrackingParams, link, link_iter
from tracker.trial import MemoryTrial, TrialFolder
from tracker.video import VideoReader

__all__ = [
    "BlobParams",
    "Blobs",
    "CalibrationError",
    "Cine3dError",
    "ConfigError",
    "Corrections",
    "CorrectionsError",
    "FrameDetections",
    "Identification",
    "LightReader",
    "ManualPoint",
    "MemoryTrial",
    "OutputError",
    "PanelLocation",
    "Timeline",
    "TimingError",
    "TrackingParams",
    "Tracks2D",
    "TrialFolder",
    "VideoError",
    "VideoReader",
    "build_timeline",
    "detect_blobs",
    "find_panel",
    "identify_control_points",
    "link",
    "link_iter",
    "panel_mask",
    "read_corrections",
    "read_frame_time",
    "static_constellation",
]
