"""Reading a video's timing lights frame by frame: sample each frame's lamps, decode.

Owns :func:`sample_lamp_levels` (the mean level of each lamp's inner disc
through the panel's precomputed pixel indices),
:func:`read_frame_time` (sample and decode one frame) and
:class:`LightReader` (sample every frame of a video, decode them all at once
at the end: the per-frame cost of one-frame decoding goes away).
"""

from __future__ import annotations

import numpy as np

from tracker.errors import InputError
from tracker.lights.decode import LampCalibration, LightReading, decode_level_stack, decode_levels
from tracker.lights.layout import N_COLUMNS, N_ROWS
from tracker.lights.panel import PanelLocation
from tracker.lights.rolling import LampRows

__all__ = ["LightReader", "read_frame_time", "sample_lamp_levels"]


def sample_lamp_levels(grey: np.ndarray, panel: PanelLocation) -> np.ndarray:
    """Mean grey level of each lamp's inner disc.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
        Grey frame (any real dtype, 0–255 scale).
    panel : PanelLocation
        The panel in this camera.

    Returns
    -------
    ndarray of shape (10, 4)
        Mean level per lamp ``[digit, column]``.
    """
    flat_index, lamp, count = panel.sampler(grey.shape)
    values = grey.reshape(-1)[flat_index]
    return (np.bincount(lamp, weights=values, minlength=count.size) / count).reshape(
        N_ROWS, N_COLUMNS
    )


def read_frame_time(
    grey: np.ndarray,
    panel: PanelLocation,
    *,
    exposure_s: float | None = None,
    calibration: LampCalibration | None = None,
) -> LightReading:
    """Read one frame's time from the timing lights.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
        Grey frame, 0–255 scale.
    panel : PanelLocation
        The panel in this camera (:func:`tracker.lights.panel.find_panel`, once per video).
    exposure_s : float, optional
        The camera's exposure duration, seconds (estimate it over many frames
        with :func:`tracker.lights.calibrate.learn_lamp_calibration` and pass it back in). Needed when
        fewer than three thousandths lamps are lit.
    calibration : LampCalibration, optional
        The camera's learned lamp levels; its exposure is used unless
        ``exposure_s`` is given.

    Returns
    -------
    LightReading
        Time modulo 10 s at mid-exposure, confidence, lamp levels.

    Notes
    -----
    Decoding one frame is dominated by numpy's per-call overhead; over a
    video, :class:`LightReader` samples each frame and decodes all of them at
    once, and :func:`tracker.lights.timeline.build_timeline` decodes them
    again with the camera's learned calibration anyway (costs:
    docs/timing-lights.md).
    """
    if grey.ndim != 2:
        raise InputError(
            f"read_frame_time needs a grey (H, W) frame, got shape {grey.shape}; convert to grey first"
        )
    levels = sample_lamp_levels(grey, panel)
    return decode_levels(levels, exposure_s=exposure_s, calibration=calibration)


class LightReader:
    """Streaming reader of one video's timing lights: sample every frame, decode once.

    Sampling a frame's 40 lamps is a gather and a ``bincount``; decoding is
    vectorised over all frames at the end, so the per-call overhead of
    decoding one frame at a time (:func:`read_frame_time`) is paid once.

    Parameters
    ----------
    panel : PanelLocation
        The panel in this camera.

    Examples
    --------
    >>> reader = LightReader(find_panel(first_frame))      # doctest: +SKIP
    >>> for _, grey in video.frames():                      # doctest: +SKIP
    ...     reader.add(grey)
    >>> timeline = build_timeline(reader.readings())        # doctest: +SKIP
    """

    def __init__(self, panel: PanelLocation):
        self.panel = panel
        self._levels: list[np.ndarray] = []
        self._shape: tuple[int, int] | None = None

    def add(self, grey: np.ndarray) -> np.ndarray:
        """Sample one frame's lamps; returns its levels (10, 4)."""
        levels = sample_lamp_levels(grey, self.panel)
        self._levels.append(levels)
        self._shape = grey.shape[:2]
        return levels

    def lamp_rows(self) -> LampRows:
        """Where the lamps sampled are among the image rows (for a rolling shutter), from the frames added.

        Raises
        ------
        InputError
            If no frame was added yet (the image height is not known).
        """
        if self._shape is None:
            raise InputError("LightReader.lamp_rows: add a frame first (the image height comes from it)")
        return self.panel.lamp_rows(self._shape)

    def __len__(self) -> int:
        return len(self._levels)

    def readings(
        self, *, exposure_s: float | None = None, calibration: LampCalibration | None = None
    ) -> list[LightReading]:
        """Decode every frame added so far (see :func:`tracker.lights.decode.decode_level_stack`)."""
        if not self._levels:
            return []
        return decode_level_stack(
            np.stack(self._levels), exposure_s=exposure_s, calibration=calibration
        )
