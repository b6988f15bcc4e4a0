"""A processed trial as the review page sees it: tracks, times, warnings, geometry.

:class:`ReviewTrial` reads the output folder once (and again after each
re-run) and answers the page's questions in plain JSON-able values: the
whole trial (:meth:`ReviewTrial.summary`), one camera frame's overlay
(blobs, 3D reprojections: :meth:`ReviewTrial.overlay`) and the epipolar
lines of a pixel (:meth:`ReviewTrial.epipolar`). Missing values are None
(JSON null), never a number standing for "missing".
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from solver.dlt import project
from solver.epipolar import epipolar_line
from tracker.review.record import RunRecord
from tracker.stages.validate import MAX_RESIDUAL_PX
from tracker.trial import TrialFolder

__all__ = ["ReviewTrial", "ReportWarning", "parse_warning"]


@dataclass(frozen=True)
class ReportWarning:
    """A WARNING line of ``report.txt`` and where it points.

    Attributes
    ----------
    text : str
        The line without its ``WARNING`` prefix.
    camera, target : str or None
        The camera and target it names, if any.
    frames : list of int
        Frames of ``camera`` it names (``frames 33-43, 57``).
    times : tuple (start, stop) of float or None
        The time span it names (``4.220–4.270 s``), s.
    """

    text: str
    camera: str | None
    target: str | None
    frames: list[int]
    times: tuple[float, float] | None

    def as_dict(self) -> dict:
        return {"text": self.text, "camera": self.camera, "target": self.target,
                "frames": self.frames, "times": list(self.times) if self.times else None}


_RUN = re.compile(r"(\d+)(?:-(\d+))?")


def parse_warning(line: str, cameras) -> ReportWarning:
    """Where one WARNING line points (camera, target, frames, times); see :class:`ReportWarning`."""
    text = line.split("WARNING", 1)[-1].strip()
    stage_free = re.sub(r"^\w+:\s*", "", text) if not any(text.startswith(f"{c}:") for c in cameras) else text
    camera = next((c for c in cameras if stage_free.startswith(f"{c}:")), None)
    target = re.search(r"\btarget (\S+?)[:,\s]", stage_free + " ")
    frames: list[int] = []
    found = re.search(r"\((?:[^()]*?;\s*)?frames? ([\d,\s\-…]+)", stage_free) or re.search(r"\(([\d,\s\-…]+)\)", stage_free)
    if found:
        for a, b in _RUN.findall(found.group(1)):
            frames.extend(range(int(a), int(b or a) + 1))
    span = re.search(r"(\d+\.\d+)[–-](\d+\.\d+) s\b", stage_free)
    times = (float(span.group(1)), float(span.group(2))) if span else None
    return ReportWarning(text, camera, target.group(1) if target else None, frames, times)


def _nulls(values: np.ndarray, digits: int) -> list:
    """A float array as a JSON list, NaN as None."""
    rounded = np.round(np.asarray(values, dtype=float), digits)
    return [None if not np.isfinite(x) else float(x) for x in rounded]


class ReviewTrial:
    """The outputs of one run, read for the page.

    Parameters
    ----------
    record : RunRecord
    scans : dict of str -> Scan
        Each camera's scan cache (its blobs per frame).
    frame_counts : sequence of int
        Frames of each camera's video (from its :class:`FrameSource`).
    """

    def __init__(self, record: RunRecord, scans: dict, frame_counts) -> None:
        self.record = record
        self.names = record.names
        self.frame_counts = dict(zip(self.names, frame_counts))
        self.scans = scans
        self.reload()

    def reload(self) -> None:
        """Read the folder's outputs again (after a re-run)."""
        trial = TrialFolder(self.record.folder)
        self.timestamps = trial.load_timestamps()
        self.tracks = trial.load_tracks2d()
        self.calibration = trial.load_calibration()
        self.points = trial.load_points3d(self.names) if trial.exists("points3d") else None
        self.report = trial.load_report()
        self.dlt = dict(zip(self.calibration.names, self.calibration.dlt))
        self.warnings = [parse_warning(line, self.names) for line in self.report.splitlines()
                         if line.startswith("WARNING")]

    # --- the whole trial -------------------------------------------------
    def _times(self, camera: str) -> list:
        times = np.full(self.frame_counts[camera], np.nan)
        if camera in self.timestamps:
            known = self.timestamps[camera].time[:len(times)]
            times[:len(known)] = known
        return _nulls(times, 6)

    def _tracks(self, camera: str) -> dict:
        out = {}
        if camera not in self.tracks:
            return out
        tracks = self.tracks[camera]
        for target in tracks.targets:
            mine = tracks.target == target
            out[target] = {
                "frame": tracks.frame[mine].tolist(),
                "u": _nulls(tracks.u[mine], 3),
                "v": _nulls(tracks.v[mine], 3),
                "source": tracks.source[mine].tolist(),
            }
        return out

    def _control_points(self, camera: str) -> dict:
        section = self.calibration.camera(camera)
        structure = self.calibration.structure
        reprojected = project(section.camera, structure.points)
        out = {}
        for i, name in enumerate(structure.names):
            residual = section.camera.residuals[i] if i < len(section.camera.residuals) else np.nan
            out[name] = {"u": _nulls(section.image_points[i], 3), "reprojected": _nulls(reprojected[i], 3),
                         "residual_px": _nulls([residual], 3)[0]}
        return out

    def _points(self) -> dict | None:
        if self.points is None:
            return None
        p = self.points
        return {"time": _nulls(p.times, 6), "targets": {
            name: {"residual": _nulls(p.residual[:, i], 4), "n_cameras": p.n_cameras[:, i].tolist()}
            for i, name in enumerate(p.names)}}

    def summary(self) -> dict:
        """Everything the page draws that does not change from frame to frame."""
        cameras = []
        separate = {c.name: c.calibration_video for c in self.record.cameras}
        for name in self.names:
            scan = self.scans[name]
            cameras.append({"name": name, "width": int(scan.shape[1]), "height": int(scan.shape[0]),
                            "n_frames": self.frame_counts[name], "times": self._times(name),
                            "tracks": self._tracks(name), "control_points": self._control_points(name),
                            "calibration_in_video": separate[name] is None})
        control = set(self.calibration.structure.names)
        targets = sorted({t for tracks in self.tracks.values() for t in tracks.target.tolist() if t not in control})
        return {"folder": str(self.record.folder), "cameras": cameras, "targets": targets,
                "control_point_names": list(self.calibration.structure.names),
                "points3d": self._points(), "warnings": [w.as_dict() for w in self.warnings],
                "max_residual_px": MAX_RESIDUAL_PX}

    # --- one frame -------------------------------------------------------
    def frame_time(self, camera: str, frame: int) -> float:
        timeline = self.timestamps.get(camera)
        if timeline is None or not 0 <= frame < len(timeline.time):
            return float("nan")
        return float(timeline.time[frame])

    def blobs(self, camera: str, frame: int) -> np.ndarray:
        """Detected blob centroids (B, 2) px of one frame (the scan cache)."""
        scan = self.scans[camera]
        if not 0 <= frame < scan.n_frames:
            return np.empty((0, 2))
        return scan.uv[scan.offsets[frame]:scan.offsets[frame + 1]]

    def reprojections(self, camera: str, time: float) -> dict:
        """Each target's 3D point at ``time`` (linear between samples) projected into ``camera``."""
        if self.points is None or not np.isfinite(time) or camera not in self.dlt or len(self.points.times) < 2:
            return {}
        t = self.points.times
        if not t[0] <= time <= t[-1]:
            return {}
        i = int(np.clip(np.searchsorted(t, time) - 1, 0, len(t) - 2))
        w = (time - t[i]) / (t[i + 1] - t[i])
        xyz = (1 - w) * self.points.points[i] + w * self.points.points[i + 1]
        uv = project(self.dlt[camera], xyz)
        residual = (1 - w) * self.points.residual[i] + w * self.points.residual[i + 1]
        return {name: {"u": _nulls([uv[p, 0]], 3)[0], "v": _nulls([uv[p, 1]], 3)[0],
                       "residual": _nulls([residual[p]], 4)[0]}
                for p, name in enumerate(self.points.names) if np.isfinite(uv[p]).all()}

    def overlay(self, camera: str, frame: int) -> dict:
        """Blobs and 3D reprojections of one camera frame."""
        scan = self.scans[camera]
        blobs = self.blobs(camera, frame)
        diameters = scan.diameter[scan.offsets[frame]:scan.offsets[frame + 1]] if 0 <= frame < scan.n_frames else []
        time = self.frame_time(camera, frame)
        return {"camera": camera, "frame": frame, "time": _nulls([time], 6)[0],
                "blobs": [[round(float(u), 3), round(float(v), 3), round(float(d), 2)]
                          for (u, v), d in zip(blobs, diameters)],
                "reprojected": self.reprojections(camera, time)}

    def epipolar(self, camera: str, u: float, v: float) -> dict:
        """The line ``[a, b, c]`` (a u + b v + c = 0) in every other camera for pixel (u, v) of ``camera``."""
        out = {}
        for other in self.names:
            if other != camera:
                line = epipolar_line(self.dlt[camera], [u, v], self.dlt[other])
                out[other] = _nulls(line, 9)
        return out
