"""Time-match, intersect and filter: 2D tracks of every camera → 3D trajectories.

The thesis's TMAT01 → COPY3D.01 steps. Each camera's observed samples of a
target (``detected`` and ``manual``, never the tracker's ``predicted``
estimates) are resampled onto one common time base, the rays of all cameras
are intersected by equation (5), and each coordinate is low-pass filtered per
contiguous run.

Decisions (see ``docs/decisions.md``):

- A rolling-shutter camera's samples are each at its own image row's time
  (:func:`tracker.stages.shutter.row_timed`), not at the frame's: time
  matching takes them at those times, so the rows' readout does not move
  the 3D points. A global-shutter camera's samples are at its frames' times.
- The common time base starts at the first instant at least two cameras are
  filming the motion and ends at the last; its default step is the frame
  interval of the slowest camera, so no camera is upsampled past its own rate.
- A gap in a camera's samples longer than ``max_gap_frames`` frame intervals
  of that camera (default 2.5: one missing frame is bridged, two are not) is
  never bridged; a sample no two cameras saw stays NaN.
- Filtering is zero-lag Butterworth; with no ``cutoff_hz`` the cutoff of each
  target is chosen by Winter's residual analysis (median over its x, y, z).
- Every camera's pixel noise is what its calibration leaves in its
  projection (:func:`solver.rays.calibration_noise`) combined with the
  detections' own noise: the rays' measured miss
  (:func:`solver.rays.detection_noise`) less the calibrations' mean share,
  which the miss already holds. With three or more cameras a ray
  that disagrees with the others beyond that noise is dropped for that
  sample (:func:`solver.intersection.outlier_rays`); two cameras are intersected as
  they are. Each sample's standard error is that noise propagated through
  the intersection of the rays used (:func:`solver.uncertainty.propagate_pixel_noise`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from solver.dlt import DLTCamera
from solver.filtering import butterworth_filter, residual_analysis
from solver.intersection import intersect
from solver.rays import calibration_noise, detection_noise
from solver.timematch import common_time_base, time_match
from solver.uncertainty import propagate_pixel_noise
from tracker.artefacts import Points3D, Tracks2D
from tracker.stages.shutter import GLOBAL, Shutter, row_timed

log = logging.getLogger(__name__)

__all__ = ["ReconstructParams", "Points3D", "default_time_base", "intersect_with_uncertainty", "reconstruct"]


@dataclass(frozen=True)
class ReconstructParams:
    """Options of time matching, intersection and filtering.

    Attributes
    ----------
    time_step_s : float or None
        Step of the common time base (s); None: the slowest camera's interval.
    cutoff_hz : float or None
        Low-pass cutoff (Hz); None: Winter's residual analysis per target;
        0: no filtering.
    method : str
        Time-matching interpolation, ``"cubic"`` (default) or ``"linear"`` (the thesis's).
    max_gap_frames : float
        Longest gap bridged, in frame intervals of the camera.
    """

    time_step_s: float | None = None
    cutoff_hz: float | None = None
    method: str = "cubic"
    max_gap_frames: float = 2.5

    def __post_init__(self):
        if self.time_step_s is not None and not self.time_step_s > 0:
            raise ValueError("--time-step must be a positive number of seconds")
        if self.cutoff_hz is not None and self.cutoff_hz < 0:
            raise ValueError("--cutoff must be positive (Hz), or 0 for no filtering")
        if self.method not in ("cubic", "linear"):
            raise ValueError("time-matching method must be 'cubic' or 'linear'")


def _frame_interval(tracks: Tracks2D) -> float:
    """Median frame interval (s) of a camera, from its tracked frames' times."""
    frames, first = np.unique(tracks.frame, return_index=True)
    times = tracks.time[first]
    if len(times) < 2:
        return float("nan")
    steps = np.diff(times) / np.maximum(np.diff(frames), 1)
    return float(np.median(steps))


def default_time_base(
    spans: Sequence[tuple[float, float]], intervals: Sequence[float], step: float | None
) -> np.ndarray:
    """The common time base where at least two cameras film.

    Parameters
    ----------
    spans : sequence of (start, stop)
        Each camera's motion time span, seconds.
    intervals : sequence of float
        Each camera's frame interval, seconds.
    step : float or None
        Base step; None: the longest interval (slowest camera), rounded to 0.1 ms.

    Returns
    -------
    ndarray of shape (T,)
        Empty when no two cameras share any time.
    """
    if step is None:
        step = round(max(intervals), 4)
    starts = np.sort([s for s, _ in spans])
    stops = np.sort([e for _, e in spans])
    start, stop = starts[1], stops[-2]  # second-earliest start, second-latest stop
    if stop <= start:
        return np.empty(0)
    first = np.ceil(start / step - 1e-9) * step
    return common_time_base(first, stop + 1e-9, step)


def _camera_samples(tracks: Tracks2D, names: Sequence[str], base: np.ndarray, params, interval):
    """One camera's (P, T, 2) image positions on the base; NaN where unseen.

    ``tracks.time`` is each sample's own time (:func:`row_timed`), s.
    """
    out = np.full((len(names), len(base), 2), np.nan)
    observed = tracks.source != "predicted"
    for p, name in enumerate(names):
        keep = observed & (tracks.target == name)
        if keep.sum() < 2:
            continue
        uv = np.column_stack([tracks.u[keep], tracks.v[keep]])
        out[p] = time_match(
            tracks.time[keep], uv, base, method=params.method, max_gap=params.max_gap_frames * interval
        )
    return out


def _filter(points: np.ndarray, rate_hz: float, cutoff_hz: float | None):
    """Low-pass every target's x, y, z; returns filtered (T, P, 3) and cutoffs (P,)."""
    filtered = points.copy()
    cutoffs = np.full(points.shape[1], np.nan)
    if cutoff_hz == 0 or len(points) < 4:
        return filtered, cutoffs
    samples = np.isfinite(points[:, :, 0]).sum(axis=0)  # (P,)
    if cutoff_hz is None:
        cutoffs = _winter_cutoffs(points, rate_hz, samples >= _MIN_WINTER_SAMPLES)
    else:
        cutoffs[samples >= 4] = cutoff_hz
    for p in np.flatnonzero(np.isfinite(cutoffs)):
        filtered[:, p] = butterworth_filter(points[:, p], rate_hz, cutoffs[p])
    return filtered, cutoffs


#: Fewest samples of a target Winter's residual analysis is run on
#: (:func:`solver.filtering.residual_analysis`); a shorter one is left unfiltered.
_MIN_WINTER_SAMPLES = 30


def _winter_cutoffs(points: np.ndarray, rate_hz: float, analysed: np.ndarray) -> np.ndarray:
    """Per target, the median over x, y, z of Winter's cutoff, Hz (P,); NaN where not ``analysed``.

    One residual analysis over the coordinates of all the analysed targets
    at once: each column is analysed on its own, but the trial filters run
    once for all of them.
    """
    cutoffs = np.full(points.shape[1], np.nan)
    if not analysed.any():
        return cutoffs
    trial = np.linspace(0.02, 0.9, 45) * rate_hz / 2  # trial cutoffs, Hz
    columns = points[:, analysed].reshape(points.shape[0], -1)  # (T, 3 × analysed targets)
    chosen = residual_analysis(columns, rate_hz, cutoffs=trial).cutoff
    cutoffs[analysed] = np.median(np.reshape(chosen, (-1, 3)), axis=1)
    return cutoffs


def reconstruct(
    cameras: Sequence[DLTCamera],
    tracks: Sequence[Tracks2D],
    params: ReconstructParams = ReconstructParams(),
    *,
    camera_names: Sequence[str] | None = None,
    shutters: Sequence[Shutter] | None = None,
) -> Points3D:
    """3D trajectories of every commonly named target.

    Parameters
    ----------
    cameras : sequence of DLTCamera
        Calibrated cameras, C ≥ 2.
    tracks : sequence of Tracks2D
        Each camera's motion tracks, already named across cameras, ``time``
        their frames' times (a rolling shutter's reference row), s.
    params : ReconstructParams
    camera_names : sequence of str, optional
        The cameras' names (``Points3D.cameras``, which ``points3d.csv``'s
        ``dropped`` column needs).
    shutters : sequence of Shutter, optional
        Each camera's shutter (:mod:`tracker.stages.shutter`); None: all
        global. A rolling camera's samples are matched at their rows' times.

    Returns
    -------
    Points3D
    """
    names = tuple(sorted({str(n) for t in tracks for n in np.unique(t.target)}))
    intervals = [_frame_interval(t) for t in tracks]  # the frames' own times
    tracks = [row_timed(t, s) for t, s in zip(tracks, shutters or [GLOBAL] * len(tracks))]
    spans = [(float(t.time.min()), float(t.time.max())) for t in tracks if len(t.time)]
    if len(spans) < 2:
        base = np.empty(0)
    else:
        base = default_time_base(spans, intervals, params.time_step_s)
    image_points = np.stack(
        [_camera_samples(t, names, base, params, dt) for t, dt in zip(tracks, intervals)]
    )  # (C, P, T, 2)
    n_cams, n_targets, n_times = image_points.shape[:3]
    flat = image_points.transpose(0, 2, 1, 3).reshape(n_cams, n_times * n_targets, 2)
    result, noise, sigma = intersect_with_uncertainty(list(cameras), flat)
    shape = (n_times, n_targets)
    points = result.points.reshape(*shape, 3)
    residual = result.residual.reshape(shape)
    n_seen = result.n_cameras.reshape(shape)
    dropped = result.dropped.T.reshape(*shape, n_cams)
    rate = 1.0 / np.median(np.diff(base)) if n_times > 1 else float("nan")
    filtered, cutoffs = _filter(points, rate, params.cutoff_hz)
    return Points3D(base, names, points, residual, n_seen, filtered, cutoffs, dropped,
                    sigma.reshape(*shape, 3), noise, None if camera_names is None else tuple(camera_names))


def _camera_noise(miss_px: float, calibration_px: np.ndarray) -> np.ndarray:
    """Each camera's pixel noise (C,) from the rays' pooled miss and the calibrations' shares.

    The rays miss their points by the detections' noise and by what each
    calibration leaves in its projection, so the pooled miss already holds
    the cameras' mean calibration share: the detections' own noise is the
    rest (never below 0), and each camera adds its own calibration share
    back. Cameras then differ by their calibrations, and their mean is the
    measured miss.
    """
    detection_sq = max(miss_px**2 - float(np.mean(calibration_px**2)), 0.0)
    return np.sqrt(detection_sq + calibration_px**2)


def intersect_with_uncertainty(cameras: Sequence[DLTCamera], image_points: np.ndarray):
    """Intersect, dropping outlier rays with three or more cameras, and each point's standard error.

    Parameters
    ----------
    cameras : list of C DLTCamera
    image_points : ndarray of shape (C, N, 2)
        Time-matched pixels, NaN where unseen.

    Returns
    -------
    result : solver.intersection.Intersection
    noise : ndarray of shape (C,)
        Pixel noise per camera, px (NaN when nothing was intersected).
    sigma : ndarray of shape (N, 3)
        Standard error per axis, structure unit.
    """
    result = intersect(cameras, image_points)
    calibration = np.array([calibration_noise(camera) for camera in cameras])
    noise = _camera_noise(detection_noise(cameras, image_points, result.points), calibration)
    if not (np.isfinite(noise) & (noise > 0)).all():
        return result, noise, np.full((image_points.shape[1], 3), np.nan)
    if len(cameras) >= 3:
        result = intersect(cameras, image_points, noise_px=noise)
        used = np.where(result.dropped[..., None], np.nan, image_points)
        # The noise again from the rays kept (the dropped ones were not noise).
        noise = _camera_noise(detection_noise(cameras, used, result.points), calibration)
    else:
        used = image_points
    covariance = propagate_pixel_noise(cameras, used, result.points, noise)
    sigma = np.sqrt(np.diagonal(covariance, axis1=1, axis2=2))
    sigma[~np.isfinite(result.points).all(axis=1)] = np.nan
    return result, noise, sigma
