"""What a synthetic trial contains: cameras and their timing, the structure, bodies and targets.

Times are seconds on the timing-light clock. Every camera films its own
video: first ``calibration_frames`` frames of the structure standing still
(targets absent), then — the camera stopped, the clock jumped — the motion
(structure absent). Frame ``k`` of the calibration sequence is exposed over
``calibration_start_s + k / rate_hz ± exposure / 2`` and frame ``k`` of the
motion over ``motion_start_s + k / rate_hz ± exposure / 2``, with
``exposure = shutter_fraction / rate_hz``. These are *nominal* frames; a
dropped nominal frame is missing from the file, a duplicated one is written
twice (the way real recorders fail), so the file's frame index is not the
nominal index (SPEC: identity comes from the time read, not the index).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from solver.jca import JCAParams
from solver.structure import THESIS_STRUCTURE, Structure
from tracker.errors import InputError
from tracker.render.cameras import CoefficientCamera, PinholeCamera
from tracker.render.motion import RigidBody, Target

__all__ = ["Occlusion", "Decoy", "CameraSetup", "Scene", "VIDEO_CODECS"]

log = logging.getLogger(__name__)

#: Codec name -> file extension used by the renderer.
VIDEO_CODECS = {"FFV1": ".mkv", "FFVHUFF": ".mkv", "MJPG": ".mkv", "XVID": ".avi", "mp4v": ".mp4", "H264": ".mkv"}


@dataclass(frozen=True)
class Occlusion:
    """A target hidden from one camera while its frame's mid-exposure time is in ``[start_s, end_s]``."""

    target: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Decoy:
    """A wrong blob in one camera: ``target``'s spot drawn ``offset_px`` (u, v) away from where it is.

    While a frame's mid-exposure time is in ``[start_s, end_s]`` the camera
    shows no spot at the target, and one at the wrong place (a reflection or
    a neighbour taken for the target); the truth has the target not visible
    to this camera there.
    """

    target: str
    start_s: float
    end_s: float
    offset_px: tuple[float, float]


@dataclass(frozen=True, eq=False)
class CameraSetup:
    """One camera: model, image, timing, panel, and what else it sees.

    Parameters
    ----------
    name : str
        Camera name and video stem (``"cam1"`` → ``cam1.mkv``).
    model : PinholeCamera or CoefficientCamera
        Projection of object points (structure frame, cm) to pixels.
    width, height : int
        Image size, px.
    rate_hz : float
        Frame rate, frames/s.
    calibration_start_s : float
        Mid-exposure clock time of the first calibration frame, s.
    motion_start_s : float
        Mid-exposure clock time of the first motion frame, s (after the
        calibration sequence: the clock jumps forward).
    motion_frames : int
        Number of nominal motion frames.
    panel_corners : array_like of shape (4, 2)
        Image corners TL, TR, BR, BL of the timing-light board, px.
    calibration_frames : int, optional
        Number of calibration frames (>= 5, default 8).
    shutter_fraction : float, optional
        Exposure as a fraction of the frame interval (default 0.25).
    noise_sigma : float, optional
        Standard deviation of the per-frame Gaussian noise, grey levels (default 2).
    background_level, background_texture : float, optional
        Mean level and standard deviation of the static smooth texture, grey levels.
    texture_scale_px : float, optional
        Correlation length of the texture, px.
    background_ramp : float, optional
        Half the left-to-right brightness ramp of the background, grey levels (default 4).
    distractors : array_like of shape (K, 4), optional
        Static bright spots that are not targets: ``u, v`` px, diameter px, peak.
    occlusions : tuple of Occlusion, optional
    decoys : tuple of Decoy, optional
    dropped_frames, duplicated_frames : tuple of int, optional
        Nominal frame indices (counting the calibration frames first) that
        are missing from, or written twice into, the video.
    readout_s : float, optional
        Rolling-shutter readout, s: image row ``r`` (0 = top) starts its
        exposure ``r * readout_s / height`` after row 0, each row exposed
        for ``exposure_s``. 0 (the default) is a global shutter. In
        ``[0, 1 / rate_hz)``. A frame's nominal time is then that of its
        middle row, ``(height - 1) / 2`` (SPEC §2).
    """

    name: str
    model: PinholeCamera | CoefficientCamera
    width: int
    height: int
    rate_hz: float
    calibration_start_s: float
    motion_start_s: float
    motion_frames: int
    panel_corners: np.ndarray
    calibration_frames: int = 8
    shutter_fraction: float = 0.25
    noise_sigma: float = 2.0
    background_level: float = 38.0
    background_texture: float = 8.0
    texture_scale_px: float = 6.0
    background_ramp: float = 4.0
    distractors: np.ndarray = field(default_factory=lambda: np.empty((0, 4)))
    occlusions: tuple[Occlusion, ...] = ()
    decoys: tuple[Decoy, ...] = ()
    dropped_frames: tuple[int, ...] = ()
    duplicated_frames: tuple[int, ...] = ()
    readout_s: float = 0.0

    def __post_init__(self) -> None:
        corners = np.asarray(self.panel_corners, dtype=float)
        if corners.shape != (4, 2):
            raise InputError(f"camera {self.name}: panel_corners must be (4, 2) px [TL, TR, BR, BL], got {corners.shape}")
        distractors = np.asarray(self.distractors, dtype=float).reshape(-1, 4)
        object.__setattr__(self, "panel_corners", corners)
        object.__setattr__(self, "distractors", distractors)
        if self.calibration_frames < 5:
            raise InputError(f"camera {self.name}: calibration_frames={self.calibration_frames}; SPEC §1 needs at least 5")
        if not (self.rate_hz > 0 and 0 < self.shutter_fraction <= 1):
            raise InputError(f"camera {self.name}: rate_hz must be > 0 and shutter_fraction in (0, 1]")
        cal_end = self.calibration_start_s + (self.calibration_frames - 1) / self.rate_hz
        if self.motion_start_s <= cal_end + self.exposure_s:
            raise InputError(f"camera {self.name}: motion_start_s={self.motion_start_s} must come after the calibration sequence (ends {cal_end:.4f} s)")
        if not 0.0 <= self.readout_s < 1.0 / self.rate_hz:
            raise InputError(f"camera {self.name}: readout_s={self.readout_s} must be in [0, {1.0 / self.rate_hz:.6g}) s "
                             "(0 = global shutter, under one frame interval)")
        if self.width < 16 or self.height < 16 or self.motion_frames < 1:
            raise InputError(f"camera {self.name}: image must be at least 16x16 px and motion_frames >= 1")
        total = self.nominal_frames
        for index in (*self.dropped_frames, *self.duplicated_frames):
            if not 0 <= index < total:
                raise InputError(f"camera {self.name}: dropped/duplicated frame {index} is outside the {total} nominal frames")

    @property
    def exposure_s(self) -> float:
        """Exposure time, s."""
        return self.shutter_fraction / self.rate_hz

    @property
    def row_delay_s(self) -> float:
        """Delay between the exposures of neighbouring image rows, s (0 for a global shutter)."""
        return self.readout_s / self.height

    @property
    def nominal_frames(self) -> int:
        """Calibration plus motion frames, before drops and duplicates."""
        return self.calibration_frames + self.motion_frames

    def nominal_times(self) -> np.ndarray:
        """ndarray of shape (calibration_frames + motion_frames,): mid-exposure clock times, s."""
        cal = self.calibration_start_s + np.arange(self.calibration_frames) / self.rate_hz
        motion = self.motion_start_s + np.arange(self.motion_frames) / self.rate_hz
        return np.concatenate([cal, motion])

    def file_order(self) -> np.ndarray:
        """ndarray of int: nominal index of every frame in the order they are written."""
        order = []
        dropped = set(self.dropped_frames)
        duplicated = set(self.duplicated_frames)
        for index in range(self.nominal_frames):
            if index in dropped:
                continue
            order.append(index)
            if index in duplicated:
                order.append(index)
        return np.asarray(order, dtype=int)


@dataclass(frozen=True, eq=False)
class Scene:
    """A whole synthetic trial.

    Parameters
    ----------
    cameras : tuple of CameraSetup
    bodies : tuple of RigidBody
    targets : tuple of Target
    structure : Structure, optional
        Calibration structure (default the thesis's, Table 3, cm).
    bead_diameter_cm : float, optional
        Control-point bead diameter (default 0.95: 3/8 inch beads).
    bead_peak : float, optional
        Grey level a bead adds above the background (default 150).
    jca : JCAParams or None, optional
        The measured JCA parameters of the subject, if the targets are the
        six of section V (A, B, C on the foot; D, E, F on the shank).
    seed : int, optional
        Seed of every random draw (texture, noise, lamp gains).
    codec : str, optional
        Video codec (see :data:`VIDEO_CODECS`), default lossless "FFV1".
    calibration_videos : bool, optional
        Write the calibration sequence to ``<camera>_cal`` files instead of
        the head of each camera's video (SPEC ``--calibration-videos``).
    """

    cameras: tuple[CameraSetup, ...]
    bodies: tuple[RigidBody, ...]
    targets: tuple[Target, ...]
    structure: Structure = THESIS_STRUCTURE
    bead_diameter_cm: float = 0.95
    bead_peak: float = 150.0
    jca: JCAParams | None = None
    seed: int = 0
    codec: str = "FFV1"
    calibration_videos: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "bodies", tuple(self.bodies))
        object.__setattr__(self, "targets", tuple(self.targets))
        names = [c.name for c in self.cameras]
        if not names or len(set(names)) != len(names):
            raise InputError(f"Scene: camera names {names} must be present and unique")
        bodies = {b.name for b in self.bodies}
        for target in self.targets:
            if target.body not in bodies:
                raise InputError(f"Scene: target {target.name!r} sits on unknown body {target.body!r}; add the body")
        target_names = [t.name for t in self.targets]
        if len(set(target_names)) != len(target_names):
            raise InputError(f"Scene: target names {target_names} must be unique")
        for camera in self.cameras:
            for occlusion in (*camera.occlusions, *camera.decoys):
                if occlusion.target not in target_names:
                    raise InputError(f"Scene: camera {camera.name} occludes unknown target {occlusion.target!r}")
        if self.codec not in VIDEO_CODECS:
            raise InputError(f"Scene: codec {self.codec!r} is not one of {sorted(VIDEO_CODECS)}")

    @property
    def target_names(self) -> tuple:
        """Target names in scene order."""
        return tuple(t.name for t in self.targets)

    def with_options(self, **changes) -> "Scene":
        """A copy with some fields replaced (e.g. ``codec="MJPG"``)."""
        return replace(self, **changes)
