"""The timing lights: find the panel, read each frame's time, fit a camera's frame grid."""

from .decode import (
    LampCalibration,
    LightReader,
    LightReading,
    PanelLocation,
    decode_level_stack,
    decode_levels,
    find_panel,
    learn_lamp_calibration,
    panel_mask,
    read_frame_time,
    redecode,
    sample_lamp_levels,
)
from .timeline import build_timeline

__all__ = [
    "LampCalibration",
    "LightReader",
    "LightReading",
    "PanelLocation",
    "build_timeline",
    "decode_level_stack",
    "decode_levels",
    "find_panel",
    "learn_lamp_calibration",
    "panel_mask",
    "read_frame_time",
    "redecode",
    "sample_lamp_levels",
]
