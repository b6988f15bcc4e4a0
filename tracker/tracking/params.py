"""The inputs and options of 2D tracking: detections, manual points, parameters, rows.

:class:`FrameDetections` (one frame's detections) and :class:`ManualPoint`
(a person's correction) are what :func:`tracker.tracking.linker.link` takes;
:class:`TrackingParams` its options, checked on construction (a
``ConfigError`` names the field); :class:`Assignment` one row
:func:`tracker.tracking.linker.link_iter` yields. ``_normalise_manual`` and
``_detections`` check the inputs (``InputError``) and put them in the form
the linker reads.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from tracker.errors import ConfigError, InputError

__all__ = ["FrameDetections", "ManualPoint", "TrackingParams", "Assignment"]


@dataclass(frozen=True)
class FrameDetections:
    """One frame's detections in one camera.

    Attributes
    ----------
    frame : int
        Frame index in the video (SPEC §2).
    time : float
        Mid-exposure time of the frame, s (timing-light clock, unwrapped).
    uv : ndarray of shape (N, 2)
        Detected positions, px; rows with NaN are ignored.
    diameter : ndarray of shape (N,), optional
        Blob diameters (``Blobs.diameter``, FWHM-equivalent), px.
    peak : ndarray of shape (N,), optional
        Background-subtracted blob peaks (``Blobs.peak``), grey levels. With
        ``diameter``, a blob far brighter (``peak × diameter²``) than the
        track's recent detections is taken as two images merged. None (the
        default) leaves only the neighbour test.
    """

    frame: int
    time: float
    uv: np.ndarray
    diameter: np.ndarray | None = None
    peak: np.ndarray | None = None


@dataclass(frozen=True)
class ManualPoint:
    """A person's correction (SPEC §4): a target placed at ``uv``, or not visible.

    Attributes
    ----------
    frame : int
        Frame index.
    target : str
        Target name.
    uv : ndarray of shape (2,) or None
        Position, px; None (or NaN) says the target is not visible.
    """

    frame: int
    target: str
    uv: np.ndarray | None = None

    @property
    def visible(self) -> bool:
        """True when the point places the target (finite ``uv``)."""
        return self.uv is not None and bool(np.all(np.isfinite(np.asarray(self.uv, float))))


@dataclass(frozen=True)
class TrackingParams:
    """Options of :func:`link_iter` / :func:`link`, checked on construction.

    Attributes
    ----------
    model : {"velocity", "acceleration"}
        Constant-velocity or constant-acceleration motion model.
    process_noise : float, optional
        Spectral density of the white noise driving the highest derivative:
        px²/s³ (velocity model) or px²/s⁵ (acceleration model). None gives
        the measured default of the model: 2e6 px²/s³ or 2e8 px²/s⁵
        (``benchmarks/bench_tracking.py``).
    measurement_sigma_px : float
        Standard deviation of a detected position, px.
    manual_sigma_px : float
        Standard deviation of a manual position (a hard measurement), px.
    initial_speed_px_s : float
        Standard deviation of a new track's unknown speed, px/s.
    gate_probability : float
        Probability mass of the chi-square (2 dof) gate on the innovation.
    min_gate_px : float
        The gate is never smaller than this radius, px (a well-settled track
        must still accept a detection a fraction of a pixel off).
    merge_distance_px : float
        Two tracks whose predictions are closer than this may be imaged as one
        blob; a detection one takes while the other gets none, lying in the
        other's gate or pulled towards it, is then withheld from both, px.
    merge_pull_sigma : float
        A detection displaced from its track's prediction towards such a
        neighbour by more than this many standard deviations of the
        innovation (along the line to the neighbour) is the two merged.
    merge_brightness : float
        A detection whose ``peak × diameter²`` exceeds this many times the
        brightest of the track's recent detections is two images merged
        (used only when the frames give ``peak`` and ``diameter``; > 1).
    brightness_sigma : float
        Spread (a factor, > 1) of one marker's brightness from frame to frame
        that the assignment cost allows for: a detection ``brightness_sigma``
        × brighter or dimmer than a track's reference costs as much as one
        standard deviation of position (used only with blob sizes).
    confirm_hits : int
        Consecutive hits that make a tentative track a target.
    max_coast_s : float
        A confirmed track unseen for longer than this ends, s.
    manual_match_px : float
        A manual point names the nearest program-named track within this, px.
    max_return_px : float
        A manually named (seeded) track that coasted (missed a frame or
        more) takes a detection only this close to its prediction, however
        wide its gate has grown: a spot near the hidden marker's path that
        the gate would reach is not taken for the marker a person named
        (the track ends instead; the marker's return is a new track, which
        naming gives back its name through the other cameras), px.
    drop_static : bool
        Drop tracks that never move (see ``static_max_px``).
    static_max_px : float
        A track whose positions all stay within this of their mean is static, px.
    static_min_rows : int
        Only tracks with at least this many measured rows are judged static.
    static_fraction : float
        Share of a track's measured rows that must lie within
        ``static_max_px`` of their median for it to be static (a target
        passing over a reflection may lend it a detection or two).
    """

    model: Literal["velocity", "acceleration"] = "acceleration"
    process_noise: float | None = None
    measurement_sigma_px: float = 0.3
    manual_sigma_px: float = 0.05
    initial_speed_px_s: float = 1000.0
    gate_probability: float = 0.9999
    min_gate_px: float = 1.5
    merge_distance_px: float = 10.0
    merge_pull_sigma: float = 2.0
    merge_brightness: float = 1.4
    brightness_sigma: float = 1.25
    confirm_hits: int = 3
    max_coast_s: float = 0.1
    manual_match_px: float = 10.0
    max_return_px: float = 10.0
    drop_static: bool = True
    static_max_px: float = 0.5
    static_min_rows: int = 5
    static_fraction: float = 0.9

    def __post_init__(self) -> None:
        if self.model not in ("velocity", "acceleration"):
            raise ConfigError(f"TrackingParams.model is {self.model!r}; use 'velocity' or 'acceleration'.")
        if not isinstance(self.drop_static, bool):
            raise ConfigError(f"TrackingParams.drop_static is {self.drop_static!r}; give True or False.")
        if self.process_noise is None:
            default = 2.0e8 if self.model == "acceleration" else 2.0e6
            object.__setattr__(self, "process_noise", default)
        for f in fields(self):
            if f.name in ("model", "drop_static"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(f"TrackingParams.{f.name} is {value!r}; give a finite number.")
            if value <= 0:
                raise ConfigError(f"TrackingParams.{f.name} is {value}; it must be positive.")
        for name in ("confirm_hits", "static_min_rows"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ConfigError(f"TrackingParams.{name} is {getattr(self, name)}; give an integer.")
        if not 0 < self.static_fraction <= 1:
            raise ConfigError(
                f"TrackingParams.static_fraction is {self.static_fraction}; give a value in (0, 1]."
            )
        if self.brightness_sigma <= 1:
            raise ConfigError(
                f"TrackingParams.brightness_sigma is {self.brightness_sigma}; give a factor above 1 (default 1.25)."
            )
        if self.merge_brightness <= 1:
            raise ConfigError(
                f"TrackingParams.merge_brightness is {self.merge_brightness}; give a ratio above 1 (default 1.4)."
            )
        if not 0 < self.gate_probability < 1:
            raise ConfigError(
                f"TrackingParams.gate_probability is {self.gate_probability}; give a value in (0, 1)."
            )


@dataclass(frozen=True)
class Assignment:
    """One row yielded by :func:`link_iter`.

    Attributes
    ----------
    frame : int
    time : float
        s.
    track : int
        Track number, unique within one run.
    target : str
        Target name (provisional for program-named tracks, see :mod:`tracker.tracking.table`).
    u, v : float
        Position, px.
    source : str
        ``detected``, ``predicted`` or ``manual``.
    merged : bool
        True on a ``predicted`` row whose detection was withheld as a merged
        blob (:mod:`tracker.tracking.merged`); False otherwise.
    """

    frame: int
    time: float
    track: int
    target: str
    u: float
    v: float
    source: str
    merged: bool = False



def _normalise_manual(manual) -> dict[int, list[ManualPoint]]:
    """Manual points grouped by frame; InputError on anything that is not a ManualPoint."""
    if manual is None:
        return {}
    points = manual.values() if isinstance(manual, Mapping) else manual
    flat: list[ManualPoint] = []
    for p in points:
        if isinstance(p, ManualPoint):
            flat.append(p)
        elif isinstance(p, Iterable):
            flat.extend(p)
        else:
            raise InputError(f"manual correction {p!r} is not a ManualPoint; build ManualPoint(frame, target, uv).")
    by_frame: dict[int, list[ManualPoint]] = {}
    for p in flat:
        if not isinstance(p, ManualPoint):
            raise InputError(f"manual correction {p!r} is not a ManualPoint; build ManualPoint(frame, target, uv).")
        if p.uv is not None and np.asarray(p.uv, float).shape != (2,):
            raise InputError(
                f"manual point for {p.target} in frame {p.frame} has uv of shape "
                f"{np.asarray(p.uv).shape}; give (u, v) or None."
            )
        by_frame.setdefault(int(p.frame), []).append(p)
    for frame, pts in by_frame.items():
        names = [p.target for p in pts]
        if len(set(names)) != len(names):
            raise InputError(f"manual corrections name a target twice in frame {frame}; keep one row per target.")
    return by_frame


def _detections(fd: FrameDetections, frame: int) -> tuple[np.ndarray, list[float] | None]:
    """A frame's finite positions (N, 2) px and their brightnesses ``peak × diameter²`` (or None)."""
    dets = np.asarray(fd.uv, float)
    if dets.size == 0:
        dets = np.zeros((0, 2))
    elif dets.ndim != 2 or dets.shape[1] != 2:
        raise InputError(
            f"frame {frame}: detections have shape {dets.shape}; pass an (N, 2) array of (u, v) px."
        )
    brightness = None
    if fd.peak is not None and fd.diameter is not None:
        peak, diameter = np.asarray(fd.peak, float).ravel(), np.asarray(fd.diameter, float).ravel()
        if peak.shape != (len(dets),) or diameter.shape != (len(dets),):
            raise InputError(
                f"frame {frame}: {len(dets)} detections but {peak.size} peaks and {diameter.size} diameters; "
                "give one of each per detection (or None)."
            )
        brightness = peak * diameter**2
    finite = np.isfinite(dets).all(axis=1)
    if not finite.all():
        dets = dets[finite]
        brightness = None if brightness is None else brightness[finite]
    # A list: the tracker reads single values, which a list gives as Python floats, cheaply.
    return dets, None if brightness is None else brightness.tolist()

