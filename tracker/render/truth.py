"""Ground truth of a rendered trial, and its files ``truth.npz`` + ``truth.json``.

``truth.json`` is small and readable (cameras, timing, target names and
bodies, JCA parameters); ``truth.npz`` holds the arrays. The bodies'
trajectory keyframes are stored exactly, so
:meth:`TrialTruth.target_positions` after :func:`load_truth` gives the same
numbers as during rendering.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver.dlt import DLTCamera
from solver.jca import JCAParams
from solver.structure import Structure
from tracker.errors import InputError
from tracker.formats.atomic import atomic_open, atomic_write_text
from tracker.render.motion import RigidBody, Target, Trajectory, body_poses, target_positions

__all__ = ["CameraTruth", "TrialTruth", "load_truth", "TRUTH_JSON", "TRUTH_NPZ"]

log = logging.getLogger(__name__)

TRUTH_JSON = "truth.json"
TRUTH_NPZ = "truth.npz"
_FORMAT = "cine3d-render-truth"
_VERSION = 1
_ARRAYS = ("coefficients", "control_points_uv", "frame_times", "calibration", "nominal_index", "target_uv", "visible", "panel_corners", "distractors")


@dataclass(frozen=True, eq=False)
class CameraTruth:
    """The truth of one video file of one camera.

    Attributes
    ----------
    name : str
        Camera name (``"cam1"``).
    video : str
        File name of the video, in the trial folder (``"cam1.mkv"``).
    width, height : int
        Image size, px.
    rate_hz : float
        Frame rate, frames/s.
    exposure_s : float
        Exposure time of every frame, s.
    coefficients : ndarray of shape (11,)
        True DLT coefficients A..L (exact for a distortion-free pinhole; for a
        distorted camera those of its undistorted pinhole).
    control_points_uv : ndarray of shape (M, 2)
        True image positions of the structure's points (distortion included),
        px; they hold in the frames where ``calibration`` is True.
    frame_times : ndarray of shape (F,)
        Mid-exposure clock time of every frame of the file, s (unwrapped);
        for a rolling shutter, that of the frame's middle image row
        ``(height - 1) / 2`` (SPEC §2).
    calibration : ndarray of shape (F,), bool
        True for the calibration frames (structure present, targets absent).
    nominal_index : ndarray of shape (F,), int
        Nominal frame number (differs from the file index after drops/duplicates).
    target_uv : ndarray of shape (F, n, 2)
        Exposure-averaged image centroid of every target, px (the mean of the
        motion-blur samples); kept while occluded, NaN in calibration frames
        and behind the camera.
    visible : ndarray of shape (F, n), bool
        False when occluded, on the panel, not fully inside the image, or in a
        calibration frame.
    panel_corners : ndarray of shape (4, 2)
        Timing-light board corners TL, TR, BR, BL, px.
    distractors : ndarray of shape (K, 4)
        Static spots that are not targets: ``u, v`` px, diameter px, peak.
    target_times : ndarray of shape (F, n), or None
        The time at which each ``target_uv`` holds, s: the frame's time for
        a global shutter; for a rolling one, the mid-exposure of the image
        row of the target's spot centre (so a detection at row ``v`` is
        right when timed ``frame_times + (v - (height - 1) / 2) * readout_s
        / height``). None (read from a truth without it): ``frame_times``.
    readout_s : float
        Rolling-shutter readout, s (row ``r`` starts ``r * readout_s /
        height`` after row 0); 0 for a global shutter.
    """

    name: str
    video: str
    width: int
    height: int
    rate_hz: float
    exposure_s: float
    coefficients: np.ndarray
    control_points_uv: np.ndarray
    frame_times: np.ndarray
    calibration: np.ndarray
    nominal_index: np.ndarray
    target_uv: np.ndarray
    visible: np.ndarray
    panel_corners: np.ndarray
    distractors: np.ndarray
    target_times: np.ndarray | None = None
    readout_s: float = 0.0

    def __post_init__(self) -> None:
        if self.target_times is None:
            times = np.repeat(np.asarray(self.frame_times, dtype=float)[:, None], self.target_uv.shape[1], axis=1)
            object.__setattr__(self, "target_times", times)

    @property
    def n_frames(self) -> int:
        """Number of frames in the file."""
        return len(self.frame_times)

    def dlt(self) -> DLTCamera:
        """The true camera as a :class:`solver.dlt.DLTCamera`."""
        return DLTCamera.from_coefficients(self.coefficients)

    def _meta(self) -> dict:
        return {"name": self.name, "video": self.video, "width": self.width, "height": self.height, "rate_hz": self.rate_hz, "exposure_s": self.exposure_s,
                "readout_s": self.readout_s}


@dataclass(frozen=True, eq=False)
class TrialTruth:
    """Everything known about a rendered trial.

    Attributes
    ----------
    cameras : tuple of CameraTruth
        One per camera: its main video (calibration sequence first, unless
        the calibration went to separate files).
    calibration_cameras : tuple of CameraTruth
        With ``calibration_videos``: the ``<camera>_cal`` videos; else empty.
    target_names : tuple of str
    targets : tuple of Target
    bodies : tuple of RigidBody
    structure : Structure
    jca : JCAParams or None
        The JCA parameters of the standard trial's subject.
    seed : int
    codec : str
    folder : Path or None
        Where the videos are (set by rendering and loading).
    """

    cameras: tuple
    calibration_cameras: tuple
    target_names: tuple
    targets: tuple
    bodies: tuple
    structure: Structure
    jca: JCAParams | None = None
    seed: int = 0
    codec: str = "FFV1"
    folder: Path | None = field(default=None)

    @property
    def video_paths(self) -> list[Path]:
        """Paths of the main videos, in camera order."""
        return [self._path(c.video) for c in self.cameras]

    @property
    def calibration_video_paths(self) -> list[Path]:
        """Paths of the separate calibration videos (empty unless rendered so)."""
        return [self._path(c.video) for c in self.calibration_cameras]

    def _path(self, name: str) -> Path:
        return Path(name) if self.folder is None else Path(self.folder) / name

    def camera(self, name: str) -> CameraTruth:
        """The main-video truth of the camera called ``name`` (or its 1-based number as text)."""
        for index, cam in enumerate(self.cameras):
            if name in (cam.name, str(index + 1), Path(cam.video).stem):
                return cam
        raise InputError(f"truth: no camera {name!r}; cameras are {', '.join(c.name for c in self.cameras)}")

    def target_positions(self, times) -> np.ndarray:
        """True 3D target positions, ndarray (T, n, 3) cm, at clock times (T,) s."""
        return target_positions(self.bodies, self.targets, times)

    def body_poses(self, times) -> dict:
        """``{body: (rotations (T,3,3) body->object, translations (T,3) cm)}`` at times (T,) s."""
        return body_poses(self.bodies, times)

    def save(self, folder) -> None:
        """Write ``truth.json`` and ``truth.npz`` into ``folder`` (each whole or not at all)."""
        folder = Path(folder)
        arrays = {}
        for group, cams in (("camera", self.cameras), ("calibration", self.calibration_cameras)):
            for index, cam in enumerate(cams):
                for key in (*_ARRAYS, "target_times"):
                    arrays[f"{group}{index}.{key}"] = getattr(cam, key)
        for index, body in enumerate(self.bodies):
            arrays[f"body{index}.times"] = body.trajectory.times
            arrays[f"body{index}.translations"] = body.trajectory.translations
            arrays[f"body{index}.rotvecs"] = body.trajectory.rotvecs
        arrays["structure.points"] = self.structure.points
        meta = {
            "format": _FORMAT,
            "version": _VERSION,
            "seed": self.seed,
            "codec": self.codec,
            "cameras": [c._meta() for c in self.cameras],
            "calibration_cameras": [c._meta() for c in self.calibration_cameras],
            "target_names": list(self.target_names),
            "targets": [{"name": t.name, "body": t.body, "local": [float(x) for x in t.local], "diameter_cm": t.diameter_cm, "peak": t.peak} for t in self.targets],
            "bodies": [b.name for b in self.bodies],
            "structure": {"names": list(self.structure.names), "unit": self.structure.unit},
            "jca": None if self.jca is None else {"foot_width": self.jca.foot_width, "shank_width": self.jca.shank_width, "foot_offset": self.jca.foot_offset, "shank_offset": self.jca.shank_offset, "side": self.jca.side},
        }
        with atomic_open(folder / TRUTH_NPZ, "wb", encoding=None) as handle:
            np.savez_compressed(handle, **arrays)
        atomic_write_text(folder / TRUTH_JSON, json.dumps(meta, indent=1) + "\n")


def load_truth(folder) -> TrialTruth:
    """Read the truth of a rendered trial from ``folder/truth.json`` and ``truth.npz``.

    Raises
    ------
    InputError
        If either file is missing or not a render truth.
    """
    folder = Path(folder)
    json_path, npz_path = folder / TRUTH_JSON, folder / TRUTH_NPZ
    if not json_path.is_file() or not npz_path.is_file():
        raise InputError(f"{folder}: no {TRUTH_JSON} + {TRUTH_NPZ} here; render a trial into this folder first")
    meta = json.loads(json_path.read_text(encoding="utf-8"))
    if meta.get("format") != _FORMAT or meta.get("version") != _VERSION:
        raise InputError(f"{json_path}: not a version-{_VERSION} {_FORMAT} file; re-render the trial")
    with np.load(npz_path) as data:
        arrays = {key: data[key] for key in data.files}

    def cameras(group: str) -> tuple:
        out = []
        for index, info in enumerate(meta[group + "_cameras" if group == "calibration" else "cameras"]):
            values = {key: arrays[f"{group}{index}.{key}"] for key in _ARRAYS}
            values["target_times"] = arrays.get(f"{group}{index}.target_times")  # absent: the frame times
            out.append(CameraTruth(**info, **values))
        return tuple(out)

    bodies = tuple(
        RigidBody(name, Trajectory(arrays[f"body{i}.times"], arrays[f"body{i}.translations"], arrays[f"body{i}.rotvecs"]))
        for i, name in enumerate(meta["bodies"])
    )
    targets = tuple(Target(t["name"], t["body"], tuple(t["local"]), t["diameter_cm"], t["peak"]) for t in meta["targets"])
    structure = Structure(tuple(meta["structure"]["names"]), arrays["structure.points"], meta["structure"]["unit"])
    jca = None if meta["jca"] is None else JCAParams(**meta["jca"])
    return TrialTruth(
        cameras=cameras("camera"),
        calibration_cameras=cameras("calibration"),
        target_names=tuple(meta["target_names"]),
        targets=targets,
        bodies=bodies,
        structure=structure,
        jca=jca,
        seed=meta["seed"],
        codec=meta["codec"],
        folder=folder,
    )
