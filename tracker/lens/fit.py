"""One camera's lens from a board video: pick views, find the board, fit OpenCV's model.

:func:`calibrate_lens` streams the video once (:class:`tracker.video.VideoReader`)
and looks for the board in every k-th frame, k chosen so that about
``LensOptions.looked_at`` frames are looked at over the whole video. A view
is kept when the board moved since the last kept one (mean corner shift ≥
2 % of the image diagonal: a board held still adds nothing), and at most
``LensOptions.max_views`` views, evenly spread over the video, are fitted.

The fit is ``cv2.calibrateCamera`` (``pinhole``: ``k1, k2, p1, p2, k3``) or
``cv2.fisheye.calibrate`` (``fisheye``: ``k1 … k4``, for lenses wider than
about 120°, where the pinhole polynomial cannot follow the edge). Views whose
RMS is more than 3 × the median (and over 0.5 px) — a corner caught on the
wrong edge — are dropped and the fit repeated once. A fit is refused
(:class:`~tracker.errors.CalibrationError`, one line) when it has fewer
than ``min_views`` views, its numbers are not finite, its principal point
is outside the image, its RMS exceeds ``max_rms_px``, or its model folds
back inside the image (the undistortion of the image's border does not
settle: the polynomial has left the range the views covered).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from solver.board_lens import BoardLens
from tracker.errors import CalibrationError, ConfigError
from tracker.lens.board import Board
from tracker.video import VideoReader

__all__ = ["LensOptions", "LensCalibration", "calibrate_lens", "fit_views"]

log = logging.getLogger(__name__)

_MOVED_FRACTION = 0.02
_OUTLIER_FACTOR = 3.0
_OUTLIER_FLOOR_PX = 0.5
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)


@dataclass(frozen=True)
class LensOptions:
    """How ``cine3d lens`` fits.

    Attributes
    ----------
    board : Board
    model : {"pinhole", "fisheye"}
    looked_at : int
        About how many frames, evenly spread, to look for the board in.
    max_views : int
        Most views fitted.
    min_views : int
        Fewest views a fit needs.
    max_rms_px : float
        Largest reprojection RMS a fit may have, px.
    """

    board: Board
    model: str = "pinhole"
    looked_at: int = 120
    max_views: int = 40
    min_views: int = 8
    max_rms_px: float = 2.0

    def __post_init__(self) -> None:
        if self.model not in ("pinhole", "fisheye"):
            raise ConfigError(f"--model {self.model}: give pinhole or fisheye")
        if not (self.looked_at >= 1 and self.max_views >= self.min_views >= 4):
            raise ConfigError("LensOptions: looked_at ≥ 1 and max_views ≥ min_views ≥ 4")


@dataclass(frozen=True)
class LensCalibration:
    """What :func:`calibrate_lens` found.

    Attributes
    ----------
    video : Path
    board : Board
    lens : BoardLens
    rms_px : float
        Reprojection RMS over the views fitted, px.
    frames_used : tuple of int
        The frames fitted.
    frames_searched : int
        The frames looked at.
    frames_found : int
        Those in which the board was found.
    """

    video: Path
    board: Board
    lens: BoardLens
    rms_px: float
    frames_used: tuple[int, ...]
    frames_searched: int
    frames_found: int


def _stride(reader: VideoReader, looked_at: int) -> int:
    count = reader.info.frame_count_hint
    return max(1, math.ceil(count / looked_at)) if count > 0 else 1


def find_views(video: Path, options: LensOptions):
    """The board's views in ``video``: (views, frames looked at, frames found, (width, height), stride).

    ``views`` is a list of ``(frame, object_points, image_points)``, moved
    views only (module notes).
    """
    views, searched, found, last = [], 0, 0, None
    with VideoReader(video) as reader:
        stride = _stride(reader, options.looked_at)
        size = (reader.info.width, reader.info.height)
        diagonal = math.hypot(*size)
        for index, grey in reader.frames(missing_ok=True):
            if index % stride or grey is None:
                continue
            searched += 1
            seen = options.board.detect(grey)
            if seen is None:
                continue
            found += 1
            if last is not None and len(seen[1]) == len(last) and \
                    np.linalg.norm(seen[1] - last, axis=1).mean() < _MOVED_FRACTION * diagonal:
                continue
            last = seen[1]
            views.append((index, *seen))
    return views, searched, found, size, stride


def _spread(views: list, most: int) -> list:
    if len(views) <= most:
        return views
    keep = np.unique(np.round(np.linspace(0, len(views) - 1, most)).astype(int))
    return [views[i] for i in keep]


def _calibrate(model: str, objects, images, size):
    """One OpenCV fit: (rms, K, D, per-view RMS px)."""
    if model == "fisheye":
        objects = [o.reshape(-1, 1, 3).astype(np.float64) for o in objects]
        images = [i.reshape(-1, 1, 2).astype(np.float64) for i in images]
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        rms, k, d, rvecs, tvecs = cv2.fisheye.calibrate(objects, images, size, None, None, flags=flags,
                                                         criteria=_CRITERIA)
        projected = [cv2.fisheye.projectPoints(o, r, t, k, d)[0] for o, r, t in zip(objects, rvecs, tvecs)]
    else:
        rms, k, d, rvecs, tvecs = cv2.calibrateCamera(objects, images, size, None, None, criteria=_CRITERIA)
        projected = [cv2.projectPoints(o, r, t, k, d)[0] for o, r, t in zip(objects, rvecs, tvecs)]
    per_view = [float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - i.reshape(-1, 2)) ** 2, axis=1))))
                for p, i in zip(projected, images)]
    return float(rms), k, d.reshape(-1), np.array(per_view)


def fit_views(views: list, size: tuple[int, int], model: str, where: str = "the lens video",
              max_rms_px: float = 2.0):
    """Fit the lens to ``views`` (module notes): (BoardLens, RMS px, the frames kept).

    Raises
    ------
    CalibrationError
        OpenCV could not fit (its reason given), or the fit diverged.
    """
    kept = list(views)
    for attempt in range(2):
        try:
            rms, k, d, per_view = _calibrate(model, [v[1] for v in kept], [v[2] for v in kept], size)
        except cv2.error as error:
            reason = str(error).strip().splitlines()[-1]
            raise CalibrationError(f"{where}: the {model} fit of {len(kept)} views failed in OpenCV ({reason}); "
                                   "film the board over more of the field and at more tilts") from None
        limit = max(_OUTLIER_FACTOR * float(np.median(per_view)), _OUTLIER_FLOOR_PX)
        if attempt or not (per_view > limit).any() or (per_view <= limit).sum() < 4:
            break
        log.info("%s: %d views off by more than %.2f px set aside", where, int((per_view > limit).sum()), limit)
        kept = [v for v, e in zip(kept, per_view) if e <= limit]
    lens = BoardLens.from_opencv(model, size, k, d) if np.isfinite(k).all() and np.isfinite(d).all() else None
    _check_fit(lens, rms, size, where, model, max_rms_px)
    return lens, rms, tuple(int(v[0]) for v in kept)


def _border(size: tuple[int, int]) -> np.ndarray:
    """Pixels along the image's border, (4 × 33, 2)."""
    w, h = size[0] - 1.0, size[1] - 1.0
    s = np.linspace(0.0, 1.0, 33)
    return np.concatenate([np.column_stack([s * w, 0 * s]), np.column_stack([s * w, 0 * s + h]),
                           np.column_stack([0 * s, s * h]), np.column_stack([0 * s + w, s * h])])


def _check_fit(lens: BoardLens | None, rms: float, size, where: str, model: str, max_rms_px: float) -> None:
    fix = "film the board over the whole field (into the corners) and at more tilts"
    if lens is None or not np.isfinite(rms) or not (0 <= lens.cx < size[0] and 0 <= lens.cy < size[1]):
        raise CalibrationError(f"{where}: the {model} fit diverged (principal point outside the image or "
                               f"numbers not finite); {fix}")
    if not np.isfinite(lens.undistort(_border(size))).all():
        raise CalibrationError(f"{where}: the {model} fit diverged (its distortion folds back inside the image, "
                               f"RMS {rms:.2f} px); {fix}, or try --model fisheye for a very wide lens")
    if rms > max_rms_px:
        raise CalibrationError(f"{where}: the {model} fit misses the board by {rms:.2f} px RMS (more than "
                               f"{max_rms_px:g} px); check --board, or {fix}")


def calibrate_lens(video, options: LensOptions) -> LensCalibration:
    """One camera's lens from a board video (module notes).

    Parameters
    ----------
    video : str or Path
    options : LensOptions

    Returns
    -------
    LensCalibration

    Raises
    ------
    VideoError
        The video cannot be read.
    CalibrationError
        The board is found in no frame or too few, or the fit fails or diverges.
    """
    video = Path(video)
    views, searched, found, size, stride = find_views(video, options)
    every = f"every {stride}th frame" if stride > 1 else "every frame"
    if not found:
        raise CalibrationError(
            f"{video}: board {options.board.spec} not found in any of the {searched} frames looked at ({every}); "
            "check --board (squares counted, not inner corners) and that the whole board is in view")
    if len(views) < options.min_views:
        raise CalibrationError(
            f"{video}: board {options.board.spec} found in {found} of the {searched} frames looked at ({every}), "
            f"{len(views)} distinct views; a fit needs {options.min_views}: film the board in more places and tilts")
    chosen = _spread(views, options.max_views)
    lens, rms, used = fit_views(chosen, size, options.model, where=str(video), max_rms_px=options.max_rms_px)
    return LensCalibration(video=video, board=options.board, lens=lens, rms_px=rms, frames_used=used,
                           frames_searched=searched, frames_found=found)
