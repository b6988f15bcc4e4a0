"""Damaged frames and the 3D samples built from them, for the report's WARNING lines.

A frame that did not decode, or had another size than its video, is a
missing frame (timeline flag ``damaged``, :func:`tracker.scan.scan_video`):
it has no blobs, so nothing from it reaches 3D. A frame that decodes but
whose pixels were damaged (a bit flip inside a JPEG decodes to wrong
pixels without an error) shows it where cine3d can check the image against
a model: the timing lights, whose reading then disagrees with the camera's
frame grid (flag ``misread``). Detections in such frames are suspect, and
every 3D sample that used one is named in a WARNING.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["SUSPECT_FLAGS", "damaged_warnings", "untimed_warnings", "suspect_samples", "suspect_3d_warnings"]

SUSPECT_FLAGS = ("damaged", "misread")
"""Timeline flags of frames whose image is not to be trusted."""


def damaged_warnings(scans) -> list[str]:
    """One line per video with frames that did not decode or had another size."""
    out = []
    for scan in scans:
        frames = np.flatnonzero(scan.timeline.flag == "damaged")
        if len(frames):
            shown = ", ".join(str(f) for f in frames[:8]) + (" …" if len(frames) > 8 else "")
            out.append(f"{scan.camera}: {len(frames)} frame(s) of {scan.path} cannot be decoded or have another "
                       f"size (frames {shown}); they count as missing frames, with no 2D or 3D data")
    return out


def untimed_warnings(scans) -> list[str]:
    """One line per video with frames left without a time (unread lights at a clock jump)."""
    out = []
    for scan in scans:
        frames = np.flatnonzero(~np.isfinite(scan.timeline.time))
        if len(frames):
            shown = ", ".join(str(f) for f in frames[:8]) + (" …" if len(frames) > 8 else "")
            out.append(f"{scan.camera}: {len(frames)} frame(s) of {scan.path} have no time (frames {shown}): "
                       "their lights were not read and the camera's clock jumped there, so they could "
                       "belong to either side; no 3D from them")
    return out


def suspect_samples(points, tracks, timeline, interval: float) -> np.ndarray:
    """(T, P) True where a 3D sample used one camera's detection in a suspect frame.

    A sample at time t is interpolated from the camera's samples within two
    frame intervals of t (cubic time matching uses two on each side), so a
    detection at t_f touches the samples with |t - t_f| < 2 intervals.

    Parameters
    ----------
    points : Points3D
    tracks : Tracks2D
        The camera's tracks with the final target names.
    timeline : Timeline
        The camera's motion timeline.
    interval : float
        The camera's frame interval, s.
    """
    out = np.zeros(points.points.shape[:2], bool)
    suspect_frames = np.flatnonzero(np.isin(timeline.flag, SUSPECT_FLAGS))
    if not len(suspect_frames) or not len(points.times) or not np.isfinite(interval):
        return out
    used = np.isin(tracks.frame, suspect_frames) & (tracks.source != "predicted") & np.isfinite(tracks.time)
    has = np.isfinite(points.points[..., 0])
    for p, name in enumerate(points.names):
        times = tracks.time[used & (tracks.target == name)]
        if len(times):
            near = np.abs(points.times[:, None] - times[None, :]).min(axis=1) < 2 * interval
            out[:, p] = near & has[:, p]
    return out


def suspect_3d_warnings(points, results: Sequence, named_tracks: Sequence) -> list[str]:
    """One line per camera whose suspect frames reached 3D samples, naming the targets and times."""
    out = []
    for r, tracks in zip(results, named_tracks):
        timeline = r.motion.timeline
        t = timeline.time[np.isfinite(timeline.time)]
        interval = float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
        suspect = suspect_samples(points, tracks, timeline, interval)
        if suspect.any():
            rows = np.flatnonzero(suspect.any(axis=1))
            names = [n for p, n in enumerate(points.names) if suspect[:, p].any()]
            frames = np.flatnonzero(np.isin(timeline.flag, SUSPECT_FLAGS))
            shown = ", ".join(str(f) for f in frames[:8]) + (" …" if len(frames) > 8 else "")
            out.append(
                f"{r.camera}: {int(suspect.sum())} 3D sample(s) of {', '.join(names)} at "
                f"{points.times[rows[0]]:.3f}–{points.times[rows[-1]]:.3f} s use detections in frames whose "
                f"image is damaged or whose timing lights were misread (frames {shown}); check them"
            )
    return out
