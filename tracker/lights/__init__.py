"""The timing lights: find the panel, read each frame's time, fit a camera's frame grid.

One camera's pixels in, its :class:`~tracker.artefacts.Timeline` out:
:func:`find_panel` once per video, a :class:`LightReader` sampling every
frame, :func:`build_timeline` fitting the frame grid (it learns the camera's
lamps with :func:`learn_lamp_calibration` and decodes again). The layout the
renderer shares is :mod:`tracker.lights.layout`. A rolling-shutter camera's
lamps are decoded each at its own rows' time (:mod:`tracker.lights.rolling`,
``TimelineOptions.readout_s``, ``LightReader.lamp_rows``).
"""

from .calibrate import learn_lamp_calibration
from .decode import LampCalibration, LightReading, decode_level_stack, decode_levels, redecode
from .panel import PanelLocation, find_panel, panel_mask
from .reader import LightReader, read_frame_time, sample_lamp_levels
from .rolling import LampRows
from .timeline import TimelineOptions, build_timeline

__all__ = [
    "LampCalibration",
    "LampRows",
    "LightReader",
    "LightReading",
    "PanelLocation",
    "TimelineOptions",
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
