"""cine3d's pixel side: videos, timing lights, blobs, tracking, the pipeline.

The command line is ``cine3d`` (:mod:`tracker.cli`); the pipeline's stages
are in :mod:`tracker.stages`; the pure math is the :mod:`solver` package.
"""

import importlib

#: Public name → the module that defines it. Imported on first use (PEP 562), so
#: a process that needs one module (a camera's worker) does not pay for all.
_EXPORTS = {
    "BlobParams": "tracker.blobs",
    "Blobs": "tracker.blobs",
    "detect_blobs": "tracker.blobs",
    "detect_blobs_batch": "tracker.blobs",
    "Identification": "tracker.identify",
    "identify_control_points": "tracker.identify",
    "static_constellation": "tracker.identify",
    "Corrections": "tracker.corrections",
    "read_corrections": "tracker.corrections",
    "CalibrationError": "tracker.errors",
    "Cine3dError": "tracker.errors",
    "ConfigError": "tracker.errors",
    "CorrectionsError": "tracker.errors",
    "OutputError": "tracker.errors",
    "TimingError": "tracker.errors",
    "VideoError": "tracker.errors",
    "LightReader": "tracker.lights",
    "PanelLocation": "tracker.lights",
    "find_panel": "tracker.lights",
    "panel_mask": "tracker.lights",
    "read_frame_time": "tracker.lights",
    "Timeline": "tracker.timeline",
    "build_timeline": "tracker.timeline",
    "FrameDetections": "tracker.tracking",
    "ManualPoint": "tracker.tracking",
    "Tracks2D": "tracker.artefacts",
    "TrackingParams": "tracker.tracking",
    "link": "tracker.tracking",
    "link_iter": "tracker.tracking",
    "MemoryTrial": "tracker.trial",
    "TrialFolder": "tracker.trial",
    "VideoReader": "tracker.video",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
