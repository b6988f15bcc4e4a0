"""Kalman tracking of targets in one camera's image: ``link_iter`` and ``link``.

Shape (after trackpy's ``link_iter`` / ``link``): :func:`link_iter` is the
frame-by-frame core — a generator that takes one frame's detections at a time
and yields that frame's assignments; :func:`link` builds the
:class:`Tracks2D` table from it and never mutates its input.

Per track, a filterpy ``KalmanFilter`` holds a constant-velocity (state
``u, u', v, v'``) or constant-acceleration (``u, u', u'', v, v', v''``) model.
The time step is the difference of the frames' times in seconds (never of
their indices, so dropped frames are handled), the process noise is the
discretised continuous white-noise model (``Q_continuous_white_noise``) of the
highest derivative with spectral density ``process_noise``.

Each frame:

1. Manual corrections of the frame (``ManualPoint``) are applied first: a
   placed point re-seeds the track of that name (or names the nearest
   program-named track, or starts a new one) as a hard measurement and is
   emitted with source ``manual``; the detection it replaces is consumed.
2. Confirmed tracks are predicted to the frame's time and assigned to
   detections by the Hungarian method (``scipy.optimize.linear_sum_assignment``)
   on the cost ``d² + ln det S`` (``d`` the Mahalanobis distance of the
   innovation, ``S`` its covariance), pairs outside the chi-square gate
   excluded.
3. Merged blobs: two targets whose images overlap give one blob, its
   centroid between them. A confirmed track's detection is withheld (the
   track coasts; its row is ``predicted`` with ``merged`` set) when a
   confirmed neighbour that got no detection is predicted within
   ``merge_distance_px`` and has the detection in its gate, or pulls it:
   the innovation towards that neighbour exceeds ``merge_pull_sigma``
   standard deviations. The neighbour coasts too and is flagged. With blob
   sizes (``FrameDetections.peak`` and ``.diameter``) a detection is also
   withheld when its brightness ``peak × diameter²`` exceeds
   ``merge_brightness`` × the track's reference (its brightest recent
   detection): the second image may be a target with no track (ended, or
   never born); unassigned neighbours within ``merge_distance_px`` are
   flagged with it. A withheld detection is consumed (it starts no track).
4. Tentative tracks are assigned to what is left in the same way; a track is
   confirmed after ``confirm_hits`` consecutive hits, a tentative track that
   misses is dropped, remaining detections start tentative tracks. With blob
   sizes, a new track takes one target's brightness from the nearest
   confirmed track within ``merge_distance_px`` (alive, or ended within
   ``max_coast_s``); until it has a reference of its own, a detection
   brighter than ``merge_brightness`` × that is two targets: the track
   follows it (the filter is updated) but its row is ``predicted`` with
   ``merged`` set, and the close confirmed tracks that got nothing are
   flagged. (A track whose first detection was not that bright stops
   checking ``max_coast_s`` after its birth, so a target truly brighter
   than its neighbour loses no more.) :func:`link` drops a track left with
   no measured row.
5. A manual "not visible" point removes its target's assignment (the
   detection is consumed, the track coasts).
6. Confirmed tracks without a detection coast: they emit their prediction
   with source ``predicted``; a track unseen for more than ``max_coast_s``
   ends.

Decisions where the specification is silent:

- Tentative tracks are not reported as such; when a track is confirmed, the
  rows of its tentative hits are yielded with the confirming frame (they carry
  their own frame numbers and times), so no data is lost.
- Static spots (reflections, beads, lamps): a track with at least
  ``static_min_rows`` detected rows of which ``static_fraction`` (90 %) stay
  within ``static_max_px`` of their median is not a target; :func:`link` drops it and
  lists it in :attr:`Tracks2D.static_spots`. Manually named tracks are never
  dropped. The decision needs a track's whole life, so it is made by the table
  builder, not by the online core.
- Program-chosen names are ``T1``, ``T2``, … in order of first appearance in
  the final table (ties: by ``u``, then ``v``; renumbered after static spots
  are dropped, skipping names used by manual points); names yielded by
  :func:`link_iter` are provisional for program-named tracks. A
  program-named track given a name by a manual point carries that name for
  its whole life.
- A manual point with no track of its name takes the nearest
  program-named track within ``manual_match_px`` of it; otherwise it starts a
  new confirmed track.
- Brightness, not size, tells a merged blob: ``peak × diameter²`` is
  proportional to the blob's total light for a given profile, and motion
  blur spreads the light without changing it (a streak 4× as long as the
  target: diameter × 1.9–2.4, ``peak × diameter²`` × 0.85–1.12 in
  ``detect_blobs`` on ``draw_spots`` streaks), while two equal targets
  merged give 1.5–2.3× a single one. The reference is the brightest of the
  track's last ``_BRIGHTNESS_HISTORY`` accepted detections, used only once
  those are steady (the faintest ≥ ``_STEADY_BRIGHTNESS`` of the
  brightest), so a target coming out from behind something, brighter each
  frame, is not withheld and then stuck against an old, dim reference.
  Measured over 54 views of the small standard render (a third camera at
  110 frames/s all round the volume): 9502 single-target detections at
  ≤ 1.28× that reference (99.9 % ≤ 1.23), merged ones 1.32–2.2× (median
  1.89; saturated peaks keep the low end low): hence 1.4.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import lapack
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from tracker.artefacts import Tracks2D
from tracker.errors import ConfigError, InputError

__all__ = [
    "FrameDetections",
    "ManualPoint",
    "TrackingParams",
    "Assignment",
    "link_iter",
    "link",
]

log = logging.getLogger(__name__)


_INFEASIBLE = 1e12

# Brightness reference of a track: its last accepted detections, used once
# they are steady (see the module notes).
_BRIGHTNESS_HISTORY = 5
_STEADY_BRIGHTNESS = 0.6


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
        Target name (provisional for program-named tracks, see module notes).
    u, v : float
        Position, px.
    source : str
        ``detected``, ``predicted`` or ``manual``.
    merged : bool
        True on a ``predicted`` row whose detection was withheld as a merged
        blob (see the module notes); False otherwise.
    """

    frame: int
    time: float
    track: int
    target: str
    u: float
    v: float
    source: str
    merged: bool = False


_IDENTITY_2 = np.eye(2)


def _inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a (2, 2) innovation covariance, for filterpy's ``KalmanFilter.inv``.

    LAPACK's gesv solve of ``S X = I``, the one ``np.linalg.inv`` runs, called
    through scipy's direct wrapper: ``np.linalg.inv``'s checks around it cost
    ~10 µs, paid by every track's update in every frame. With the same LAPACK
    (OpenBLAS in both the numpy and scipy wheels) the result is the same to
    the bit; it is returned in C order, as ``np.linalg.inv`` returns it, so
    filterpy's products with it are the same too.
    """
    _, _, inverse, info = lapack.dgesv(S, _IDENTITY_2)
    if info != 0:
        raise np.linalg.LinAlgError(f"innovation covariance {S.tolist()} is singular")
    return np.ascontiguousarray(inverse)


def _order(params: TrackingParams) -> int:
    """Entries per axis in the state: 3 (``u, u', u''``) or 2 (``u, u'``)."""
    return 3 if params.model == "acceleration" else 2


def _transition(dt: float, params: TrackingParams, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """Transition F and process noise Q of a step of ``dt`` s; ``cache`` holds them by step.

    One ``cache`` serves a whole run: building F and Q costs more than the
    predictions of a frame's tracks.
    """
    # Frame times come from a fitted line, so consecutive steps differ in
    # the last bits; rounding to 1 ns lets one (F, Q) serve a whole segment.
    dt = round(dt, 9)
    if dt not in cache:
        n = _order(params)
        f1 = np.eye(n)
        for k in range(1, n):
            f1 += np.diag(np.full(n - k, dt**k / np.prod(np.arange(1, k + 1))), k)
        cache[dt] = (
            np.kron(np.eye(2), f1),
            Q_continuous_white_noise(dim=n, dt=dt, spectral_density=params.process_noise, block_size=2),
        )
    return cache[dt]


class _Track:
    """A Kalman filter with a name, a life and its rows."""

    def __init__(self, number: int, name: str, manual: bool, uv: np.ndarray, time: float,
                 params: TrackingParams, sigma_px: float) -> None:
        self.number = number
        self.name = name
        self.manual = manual
        self.confirmed = manual
        self.hits = 1
        self.last_seen = time
        self.order = _order(params)
        self.kf = KalmanFilter(dim_x=2 * self.order, dim_z=2)
        self.kf.H = np.zeros((2, 2 * self.order))
        self.kf.H[0, 0] = self.kf.H[1, self.order] = 1.0
        self.kf.R = np.eye(2) * params.measurement_sigma_px**2
        self.kf.inv = _inverse
        self.backlog: list[Assignment] = []
        self.brightness: deque[float] = deque(maxlen=_BRIGHTNESS_HISTORY)
        # One target's brightness, from the neighbour a track was born beside.
        self.inherited: float | None = None
        self.born = time
        self.born_merged = False
        self.seed(uv, sigma_px, params, keep_motion=False)

    def seed(self, uv: np.ndarray, sigma_px: float, params: TrackingParams, keep_motion: bool) -> None:
        """Put the track at ``uv`` (hard measurement); keep or reset its motion."""
        n = self.order
        if not keep_motion:
            self.kf.x = np.zeros((2 * n, 1))
            var = [sigma_px**2, params.initial_speed_px_s**2, (10 * params.initial_speed_px_s) ** 2][:n]
            self.kf.P = np.diag(var + var)
        self.kf.update(np.asarray(uv, float).reshape(2, 1), R=np.eye(2) * sigma_px**2)
        self.kf.x[0, 0], self.kf.x[n, 0] = float(uv[0]), float(uv[1])

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        """Move the filter one step on, with transition ``F`` and process noise ``Q``."""
        # Set as the filter's own F and Q: a Q passed to predict() is checked
        # for being a scalar on every call.
        self.kf.F, self.kf.Q = F, Q
        self.kf.predict()

    def reference_brightness(self) -> float | None:
        """The brightest of the last detections (``peak × diameter²``), or None while they are unsteady."""
        if len(self.brightness) < _BRIGHTNESS_HISTORY:
            return None
        brightest = max(self.brightness)
        return brightest if min(self.brightness) >= _STEADY_BRIGHTNESS * brightest else None

    @property
    def uv(self) -> np.ndarray:
        """Current position estimate (2,), px."""
        return np.array([self.kf.x[0, 0], self.kf.x[self.order, 0]])

    def prediction(self) -> tuple[float, float, float, float, float, float]:
        """Position ``u, v`` (px) and innovation covariance ``S = H P Hᵀ + R`` (px²).

        Returns ``u, v, S_uu, S_uv, S_vu, S_vv``. H only picks ``u`` and ``v``
        out of the state, so H P Hᵀ is P's (u, v) block: read here rather than
        multiplied out per track each frame.
        """
        x, P, R, n = self.kf.x, self.kf.P, self.kf.R, self.order
        # item() gives Python floats, which numpy turns into an array faster.
        return (x.item(0), x.item(n),
                P.item(0, 0) + R.item(0, 0), P.item(0, n) + R.item(0, 1),
                P.item(n, 0) + R.item(1, 0), P.item(n, n) + R.item(1, 1))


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


def _assign(tracks: Sequence[_Track], dets: np.ndarray, gate: float, min_gate_px: float,
            max_px: np.ndarray | None = None, penalty: np.ndarray | None = None
            ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Gated Hungarian assignment of ``tracks`` to detections ``dets`` (N, 2).

    ``max_px`` (T,), optional: per track, the farthest a detection may lie
    from its prediction (px; inf for no limit). ``penalty`` (T, N),
    optional: added to the cost of each pair (the brightness term).

    Returns
    -------
    pairs : list of (track index, detection index)
    in_gate : ndarray of shape (T, N), bool
    """
    if not tracks or dets.shape[0] == 0:
        return [], np.zeros((len(tracks), dets.shape[0]), bool)
    u, v, s_uu, s_uv, s_vu, s_vv = np.array([t.prediction() for t in tracks]).T[:, :, None]  # each (T, 1)
    yu, yv = dets[:, 0] - u, dets[:, 1] - v  # innovations, (T, N)
    # yᵀ S⁻¹ y and det S with the 2 × 2 inverse written out: for a handful of
    # tracks, np.linalg.inv and det cost more than all the arithmetic.
    det = s_uu * s_vv - s_uv * s_vu
    d2 = (s_vv * yu * yu - (s_uv + s_vu) * yu * yv + s_uu * yv * yv) / det
    in_gate = (d2 <= gate) | (np.hypot(yu, yv) <= min_gate_px)
    if max_px is not None:
        in_gate &= np.hypot(yu, yv) <= max_px[:, None]
    cost = np.where(in_gate, d2 + np.log(det) + (0.0 if penalty is None else penalty), _INFEASIBLE)
    rows, cols = linear_sum_assignment(cost)
    pairs = [(r, c) for r, c in zip(rows.tolist(), cols.tolist()) if in_gate[r, c]]
    return pairs, in_gate


def _brightness_penalty(tracks: Sequence[_Track], brightness: list[float], free: list[int],
                        params: TrackingParams) -> np.ndarray | None:
    """(T, len(free)) cost of each detection's brightness against each track's steady reference.

    ``(ln(b / reference) / brightness_sigma)²``, like a squared Mahalanobis
    term, for tracks with a steady reference (0 for the others); None when no
    track has one. A track that passes a spot of the room keeps its own
    marker's blob rather than the spot nearer its prediction, unless the
    spot is as bright.
    """
    refs = np.array([tr.reference_brightness() or np.nan for tr in tracks])
    if not np.isfinite(refs).any() or not free:
        return None
    b = np.maximum(np.asarray(brightness, float)[free], 1e-9)
    ratio = np.log(b[None, :] / refs[:, None]) / math.log(params.brightness_sigma)
    return np.nan_to_num(ratio * ratio, nan=0.0)


def _untaken(free: list[int], pairs: list[tuple[int, int]]) -> list[int]:
    """The detections of ``free`` left after ``pairs`` (track, position in ``free``)."""
    taken = {b for _, b in pairs}
    return [j for b, j in enumerate(free) if b not in taken]


def link_iter(
    frames: Iterable[FrameDetections],
    params: TrackingParams = TrackingParams(),
    manual: Mapping | Sequence[ManualPoint] | None = None,
) -> Iterator[list[Assignment]]:
    """Track targets frame by frame; yield each frame's assignments.

    Parameters
    ----------
    frames : iterable of FrameDetections
        One camera's frames in increasing time (frames may be missing).
    params : TrackingParams
        Tracking options.
    manual : sequence of ManualPoint, or mapping whose values are ManualPoints
        or sequences of them, optional
        Corrections; they always win over the automation.

    Yields
    ------
    list of Assignment
        This frame's rows: one per confirmed track (``detected``,
        ``predicted`` or ``manual``; ``merged`` on the ``predicted`` rows of
        a merged blob), plus the earlier rows of a track confirmed in this
        frame.

    Raises
    ------
    InputError
        If frame times do not increase or detections are not (N, 2).
    """
    by_frame = _normalise_manual(manual)
    reserved = {p.target for pts in by_frame.values() for p in pts}
    program_names = (f"T{k}" for k in itertools.count(1) if f"T{k}" not in reserved)
    numbers = itertools.count()
    gate = float(chi2.ppf(params.gate_probability, df=2))
    tracks: list[_Track] = []
    steps: dict = {}
    last_time = -np.inf
    seen_frames: set[int] = set()
    ended: list[tuple[float, float, float, float]] = []  # (time, u, v, brightness reference) of ended tracks

    for fd in frames:
        t, frame = float(fd.time), int(fd.frame)
        if not math.isfinite(t) or t <= last_time:
            raise InputError(
                f"frame {frame} has time {t} s, not after the previous frame's {last_time} s; "
                "pass frames in increasing time."
            )
        last_frame_time = last_time
        step, last_time = t - last_time, t
        seen_frames.add(frame)
        dets, brightness = _detections(fd, frame)
        free = list(range(dets.shape[0]))  # detections no track has taken, in order
        rows: list[Assignment] = []
        if tracks:
            # Every track was moved to, or started at, the previous frame's
            # time, so all take the same step.
            F, Q = _transition(step, params, steps)
            for tr in tracks:
                tr.predict(F, Q)

        # 1. Manual points of this frame.
        fixed: set[int] = set()
        hidden: set[str] = set()
        for p in by_frame.get(frame, []):
            if not p.visible:
                hidden.add(p.target)
                continue
            uv = np.asarray(p.uv, float)
            tr = _track_for_manual(tracks, p.target, uv, params)
            if tr is None:
                tr = _Track(next(numbers), p.target, True, uv, t, params, params.manual_sigma_px)
                tracks.append(tr)
            else:
                tr.name, tr.manual, tr.confirmed = p.target, True, True
                tr.backlog = []
                tr.seed(uv, params.manual_sigma_px, params, keep_motion=True)
            tr.last_seen = t
            fixed.add(tr.number)
            if free:
                d = np.hypot(*(dets[free] - uv).T)
                if d.min() <= params.manual_match_px:
                    del free[int(np.argmin(d))]
            rows.append(Assignment(frame, t, tr.number, tr.name, float(uv[0]), float(uv[1]), "manual"))

        # 2-3. Confirmed tracks, with the merged-blob check.
        confirmed = [tr for tr in tracks if tr.confirmed and tr.number not in fixed]
        # A seeded track that missed the last frame returns only close to its prediction.
        returning = np.array([params.max_return_px if tr.manual and tr.last_seen < last_frame_time else np.inf
                              for tr in confirmed])
        penalty = None if brightness is None else _brightness_penalty(confirmed, brightness, free, params)
        pairs, in_gate = _assign(confirmed, dets[free], gate, params.min_gate_px, returning, penalty)
        withheld, partners = _merged(confirmed, dict(pairs), in_gate, dets, free, brightness, params)
        hit_tracks: dict[int, int] = {confirmed[a].number: free[b] for a, b in pairs if a not in withheld}
        merged = {confirmed[a].number for a in withheld | partners}  # tracks that coast for a merged blob
        free = _untaken(free, pairs)

        # 4. Tentative tracks, then births.
        tentative = [tr for tr in tracks if not tr.confirmed]
        if tentative:
            pairs, _ = _assign(tentative, dets[free], gate, params.min_gate_px)
            hit_tracks.update((tentative[a].number, free[b]) for a, b in pairs)
            free = _untaken(free, pairs)

        # 5. Manual "not visible": no detection for that target here.
        for tr in tracks:
            if tr.name in hidden and tr.number in hit_tracks:
                del hit_tracks[tr.number]

        # Births (4.) on merged blobs: one target's brightness from a track
        # close by (alive or ended lately) tells two targets' images.
        singles: dict[int, float] = {}
        born_merged: set[int] = set()
        if brightness is not None and free:
            if ended:
                ended = [e for e in ended if t - e[0] <= params.max_coast_s]
            for j in free:
                single, near = _single_brightness(dets[j], tracks, ended, params.merge_distance_px)
                if single is not None:
                    singles[j] = single
                    if brightness[j] > params.merge_brightness * single:
                        born_merged.add(j)
                        merged.update(n for n in near if n not in hit_tracks)
        if merged:
            log.debug("frame %d: tracks %s coast for a merged blob", frame, sorted(merged))

        survivors: list[_Track] = []
        for tr in tracks:
            if tr.number in fixed:
                survivors.append(tr)
                continue
            if tr.number in hit_tracks:
                uv = dets[hit_tracks[tr.number]]
                # With H given, filterpy takes z as the column it is and skips reshaping it.
                tr.kf.update(uv.reshape(2, 1), H=tr.kf.H)
                tr.last_seen = t
                tr.hits += 1
                if brightness is not None and _still_merged(tr, brightness[hit_tracks[tr.number]], t, params):
                    # Born on a merged blob and still as bright: followed, not trusted.
                    uv = tr.uv
                    row = Assignment(frame, t, tr.number, tr.name, float(uv[0]), float(uv[1]), "predicted", True)
                else:
                    if brightness is not None:
                        tr.brightness.append(brightness[hit_tracks[tr.number]])
                    row = Assignment(frame, t, tr.number, tr.name, float(uv[0]), float(uv[1]), "detected")
                if tr.confirmed:
                    rows.append(row)
                else:
                    tr.backlog.append(row)
                    if tr.hits >= params.confirm_hits:
                        tr.confirmed = True
                        tr.name = next(program_names)
                        rows.extend(
                            Assignment(r.frame, r.time, r.track, tr.name, r.u, r.v, r.source, r.merged)
                            for r in tr.backlog
                        )
                        tr.backlog = []
                survivors.append(tr)
            elif tr.confirmed:
                if t - tr.last_seen > params.max_coast_s:
                    log.debug("track %s ends at frame %d (unseen %.3f s)", tr.name, frame, t - tr.last_seen)
                    reference = tr.reference_brightness()
                    if reference is not None:
                        ended.append((t, *tr.uv.tolist(), reference))
                    continue
                uv = tr.uv
                rows.append(Assignment(frame, t, tr.number, tr.name, float(uv[0]), float(uv[1]), "predicted",
                                       tr.number in merged and tr.name not in hidden))
                survivors.append(tr)
            # an unconfirmed track that misses is dropped
        for j in free:
            tr = _Track(next(numbers), "", False, dets[j], t, params, params.measurement_sigma_px)
            tr.inherited, tr.born_merged = singles.get(j), j in born_merged
            if brightness is not None and not tr.born_merged:
                tr.brightness.append(brightness[j])
            source = "predicted" if j in born_merged else "detected"
            row = Assignment(frame, t, tr.number, "", float(dets[j, 0]), float(dets[j, 1]), source, j in born_merged)
            tr.backlog.append(row)
            if params.confirm_hits <= 1:
                tr.confirmed = True
                tr.name = next(program_names)
                rows.append(Assignment(frame, t, tr.number, tr.name, row.u, row.v, row.source, row.merged))
                tr.backlog = []
            survivors.append(tr)
        tracks = survivors
        yield rows
    unused = sorted(set(by_frame) - seen_frames)
    if unused:
        log.warning("manual points for frames %s were not applied: those frames have no detections", unused)


def _track_for_manual(tracks: list[_Track], name: str, uv: np.ndarray, params: TrackingParams) -> _Track | None:
    """The track a manual point re-seeds: its namesake, else the nearest program track."""
    for tr in tracks:
        if tr.name == name:
            return tr
    best, best_d = None, params.manual_match_px
    for tr in tracks:
        if tr.manual:
            continue
        d = float(np.hypot(*(tr.uv - uv)))
        if d <= best_d:
            best, best_d = tr, d
    return best


def _merged(confirmed: list[_Track], taken: dict[int, int], in_gate: np.ndarray, dets: np.ndarray,
            free: list[int], brightness: list[float] | None, params: TrackingParams
            ) -> tuple[set[int], set[int]]:
    """Indices (into ``confirmed``) of the tracks whose detection is a merged blob, and of their partners.

    Parameters
    ----------
    confirmed : list of _Track
        Predicted to this frame.
    taken : dict
        {track index: position in ``free``} of the assignment.
    in_gate : ndarray of shape (T, len(free)), bool
        Gates of the assignment.
    dets : ndarray of shape (M, 2)
        The frame's detections, px.
    free : list of int
        The rows of ``dets`` the assignment was given.
    brightness : list of float, or None
        ``peak × diameter²`` per row of ``dets``.
    params : TrackingParams

    Returns
    -------
    withheld : set of int
        Tracks whose assigned detection is withheld.
    partners : set of int
        The unassigned neighbours found merged into those detections (for
        the brightness test: those predicted within ``merge_distance_px``).

    Notes
    -----
    A detection is merged when its brightness is ``merge_brightness`` × the
    track's reference (:meth:`_Track.reference_brightness`), or when a
    confirmed neighbour with no detection, predicted within
    ``merge_distance_px``, has it in its gate or pulls it: its innovation
    ``y`` along the unit vector ``e`` to the neighbour exceeds
    ``merge_pull_sigma`` · √(eᵀ S e), S the innovation covariance.
    """
    withheld: set[int] = set()
    partners: set[int] = set()
    unassigned = [b for b in range(len(confirmed)) if b not in taken]
    for a, column in taken.items():
        track, det = confirmed[a], free[column]
        if unassigned:
            partner = _partner(track, [confirmed[b] for b in unassigned], in_gate[unassigned, column], dets[det],
                               params)
            if partner is not None:
                withheld.add(a)
                partners.add(unassigned[partner])
                continue
        if brightness is not None:
            reference = track.reference_brightness()
            if reference is not None and brightness[det] > params.merge_brightness * reference:
                withheld.add(a)
                z = dets[det]
                partners.update(b for b in unassigned if math.hypot(
                    confirmed[b].kf.x.item(0) - z[0], confirmed[b].kf.x.item(confirmed[b].order) - z[1]
                ) < params.merge_distance_px)
    return withheld, partners


def _still_merged(track: _Track, brightness: float, time: float, params: TrackingParams) -> bool:
    """True if ``brightness`` is two targets' by the scale a young track took from a neighbour at birth.

    The scale holds until the track has a reference of its own. For a track
    born on a detection that was not itself merged, at most ``max_coast_s``
    after its birth: a target truly brighter than the neighbour it was born
    beside loses no more than that. A track born merged keeps it (the blob
    of a long merge stays as bright until the targets part).
    """
    if track.inherited is None or track.reference_brightness() is not None:
        return False
    young = track.born_merged or time - track.born <= params.max_coast_s
    return young and brightness > params.merge_brightness * track.inherited


def _single_brightness(z: np.ndarray, tracks: list[_Track], ended: list[tuple[float, float, float, float]],
                       merge_px: float) -> tuple[float | None, list[int]]:
    """One target's brightness near ``z``, and the numbers of the confirmed tracks within ``merge_px``.

    The brightness is the reference of the nearest confirmed track within
    ``merge_px`` of ``z`` (predicted position), alive or ended lately
    (``ended``: time, u, v, reference); None if there is none.
    """
    best, best_d, near = None, merge_px, []
    for tr in tracks:
        if tr.confirmed:
            d = math.hypot(tr.kf.x.item(0) - z[0], tr.kf.x.item(tr.order) - z[1])
            if d < merge_px:
                near.append(tr.number)
                reference = tr.reference_brightness()
                if reference is not None and d < best_d:
                    best, best_d = reference, d
    for _, u, v, reference in ended:
        d = math.hypot(u - z[0], v - z[1])
        if d < best_d:
            best, best_d = reference, d
    return best, near


def _partner(track: _Track, others: list[_Track], in_their_gates: np.ndarray, z: np.ndarray,
             params: TrackingParams) -> int | None:
    """Index into ``others`` (unassigned tracks) of one whose image merged into ``track``'s detection ``z``, or None."""
    u, v, s_uu, s_uv, s_vu, s_vv = track.prediction()
    for k, (other, in_gate) in enumerate(zip(others, in_their_gates.tolist())):
        eu, ev = other.kf.x.item(0) - u, other.kf.x.item(other.order) - v
        separation = math.hypot(eu, ev)
        if separation >= params.merge_distance_px:
            continue
        if in_gate or separation == 0.0:
            return k
        eu, ev = eu / separation, ev / separation
        pull = (z[0] - u) * eu + (z[1] - v) * ev
        variance = s_uu * eu * eu + (s_uv + s_vu) * eu * ev + s_vv * ev * ev
        if pull > params.merge_pull_sigma * math.sqrt(variance):
            return k
    return None


def link(
    frames: Iterable[FrameDetections],
    params: TrackingParams = TrackingParams(),
    manual: Mapping | Sequence[ManualPoint] | None = None,
) -> Tracks2D:
    """Track one camera's targets and build the table (the input is not changed).

    Parameters
    ----------
    frames : iterable of FrameDetections
        One camera's frames in increasing time.
    params : TrackingParams
        Tracking options.
    manual : sequence of ManualPoint, or mapping of them, optional
        Corrections (see :func:`link_iter`).

    Returns
    -------
    Tracks2D
        Rows sorted by frame then target; static spots dropped (when
        ``params.drop_static``) and listed in ``static_spots``; ``merged``
        marks the rows withheld as merged blobs (logged at INFO, per target).
    """
    rows = [r for frame_rows in link_iter(frames, params, manual) for r in frame_rows]
    if not rows:
        empty = np.zeros(0)
        return Tracks2D(empty.astype(int), empty, empty.astype(str), empty, empty, empty.astype(str))
    track = np.array([r.track for r in rows])
    frame = np.array([r.frame for r in rows], dtype=np.int64)
    time = np.array([r.time for r in rows])
    u = np.array([r.u for r in rows])
    v = np.array([r.v for r in rows])
    source = np.array([r.source for r in rows])
    merged = np.array([r.merged for r in rows], dtype=bool)
    names = np.array([r.target for r in rows], dtype=object)

    # A track's final name holds for its whole life (a manual point may have
    # named a program track part-way).
    numbers, inverse = np.unique(track, return_inverse=True)
    last = np.zeros(numbers.size, dtype=np.int64)
    np.maximum.at(last, inverse, np.arange(track.size))
    track_name = names[last].astype(str)
    manual_named = np.zeros(numbers.size, bool)
    manual_named[inverse[source == "manual"]] = True
    reserved = {str(p.target) for pts in _normalise_manual(manual).values() for p in pts}

    measured = source != "predicted"
    keep_track = np.ones(numbers.size, bool)
    static = []
    if params.drop_static:
        for k in range(numbers.size):
            if manual_named[k]:
                continue
            sel = (inverse == k) & measured
            if sel.sum() < params.static_min_rows:
                continue
            pts = np.stack([u[sel], v[sel]], axis=1)
            centre = np.median(pts, axis=0)
            if np.mean(np.hypot(*(pts - centre).T) <= params.static_max_px) >= params.static_fraction:
                keep_track[k] = False
                static.append(centre)
    if static:
        log.debug("link: %d static spot(s) dropped at %s", len(static), np.round(static, 1).tolist())
    # A track born on a merged blob that never split has no measured row: it
    # tells nothing of any one target.
    unmeasured = np.bincount(inverse[measured], minlength=numbers.size) == 0
    if unmeasured.any():
        log.debug("link: %d track(s) of merged blobs only dropped (frames %s)", int(unmeasured.sum()),
                 "; ".join(_frame_runs(np.sort(frame[inverse == k])) for k in np.flatnonzero(unmeasured)))
        keep_track &= ~unmeasured
    keep = keep_track[inverse]

    # Program names: T1, T2, ... by first appearance, skipping manual names.
    first = np.full(numbers.size, np.iinfo(np.int64).max)
    np.minimum.at(first, inverse, np.arange(track.size))
    program = [k for k in np.argsort(first, kind="stable") if keep_track[k] and not manual_named[k]]
    fresh = (f"T{n}" for n in itertools.count(1) if f"T{n}" not in reserved)
    # Ties (tracks born in the same frame) go by position, so the names do not
    # depend on the order of the detections within a frame.
    rename = {k: next(fresh) for k in sorted(program, key=lambda k: (frame[first[k]], u[first[k]], v[first[k]]))}
    target_of = np.array([rename.get(k, track_name[k]) for k in range(numbers.size)], dtype=object)
    target = target_of[inverse]

    order = np.lexsort((target[keep].astype(str), frame[keep]))
    sel = np.flatnonzero(keep)[order]
    tracks = Tracks2D(
        frame=frame[sel],
        time=time[sel],
        target=target[sel].astype(str),
        u=u[sel],
        v=v[sel],
        source=source[sel],
        static_spots=np.array(static).reshape(-1, 2),
        merged=merged[sel],
    )
    withheld = tracks.merged_frames()
    if withheld:
        log.debug("link: merged blobs withheld (the targets coast, rows 'predicted'): %s",
                 "; ".join(f"{name} frames {_frame_runs(f)}" for name, f in withheld.items()))
    return tracks


def _frame_runs(frames: np.ndarray) -> str:
    """Sorted frame numbers as runs: ``"26-36, 40"``."""
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    runs = np.split(frames, breaks)
    return ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)
