"""Find the timing-light panel in a frame, read its lamps, decode the frame's time.

The panel (SPEC.md §1, layout in :mod:`tracker.render.panel`) is found once
per video by :func:`find_panel`; every frame is then read by
:func:`read_frame_time`, which averages the inner disc of each lamp through
precomputed pixel indices (tens of microseconds) and decodes the levels with
:func:`decode_levels`. Over a whole video, :func:`learn_lamp_calibration`
learns the camera's unlit level per lamp, its full level and its exposure
duration, and :func:`redecode` decodes every frame again with them; the
timeline (:mod:`tracker.timeline`) does that before it fits.

Decoding a frame
----------------
Each lamp's excess over its unlit level, divided by the column's total excess
(every column's lit fractions sum to 1) — or, once the camera's lamps are
learned, by the lamp's own full level — is the fraction of the exposure it was
lit. If a column holds a saturated lamp, that lamp's fraction is 1 minus the
others' (which needs the full level: from the calibration, or from this
frame's unsaturated columns). The thousandths column shows a consecutive run
of lamps ``k0 … kn`` (mod 10): with exposure ``E`` ms, ``x0 = k0 + 1 - f0 E``
and ``x1 = kn + fn E`` are the exposure's ends in ms, so mid-exposure is
``(k0 + 1 + kn) / 2 + E (fn - f0) / 2`` ms past the 10 ms boundary; interior
lamps have fraction ``1 / E``, which estimates ``E``. The coarser columns then
place that phase: each column's fraction-weighted centroid is within half a
digit (less half the exposure) of the true mid time, so the carry-consistent
digit is the one whose time lies nearest it. Finally the decoded time's exact
fractions (:func:`tracker.render.panel.lamp_fractions`) are compared with the
observed ones; the worst misfit sets the confidence.

Compressed video
----------------
H.264 (and, less, JPEG) leaves two artefacts on the lamps. A lamp that has just
lit may read a few grey levels short of white (244-250): lamps from
``NEAR_SATURATION_LEVEL`` up are read by complement where a full level is
known. An unlit lamp may keep a few grey levels of a neighbouring frame's
light (up to ~1.5 % of full): in the thousandths column a lamp fainter than
``_FAINT_FRACTION`` counts only where it continues the run
(:func:`_thousandths_run`), and the camera's lamp calibration learns how high
its unlit lamps read at most (:attr:`LampCalibration.floor`), below which a
lamp reads as off. Both still enter the misfit, so a real reflection or
shadow still lowers the confidence.

Orientation
-----------
The panel's long axis holds the digits. Row 0 is taken as the end of the long
axis nearer the top of the image, and the board as seen from its front (not in
a mirror); a panel mounted upside down needs the corners override
(:meth:`PanelLocation.from_corners`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from solver.robust import MAD_TO_SIGMA
from tracker.errors import InputError, TimingError
from tracker.lights.layout import (
    BOARD_HEIGHT,
    BOARD_WIDTH,
    LAMP_PITCH,
    LAMP_RADIUS,
    N_COLUMNS,
    N_ROWS,
    board_corners,
    board_to_image,
    lamp_centres_board,
    lamp_fractions,
)

__all__ = [
    "PanelLocation",
    "LightReader",
    "LightReading",
    "LampCalibration",
    "find_panel",
    "panel_mask",
    "read_frame_time",
    "sample_lamp_levels",
    "decode_levels",
    "decode_level_stack",
    "learn_lamp_calibration",
    "redecode",
]

logger = logging.getLogger(__name__)

COLUMN_NAMES = ("seconds", "tenths", "hundredths", "thousandths")
SATURATION_LEVEL = 250.0
"""A lamp whose mean level reaches this is clipped (8-bit video)."""
NEAR_SATURATION_LEVEL = 235.0
"""A lamp whose mean level reaches this may be clipped, and is read by complement
where a full level is known. In compressed video a lamp that has just lit is
coded as a large residual over its unlit image in the previous frame, and the
quantised residual may fall short of white: the whole disc reads 244-250, not
255 (x264 CRF 18, yuv420p; 248 for lamps of 10 px radius). Read by its level,
such a lamp would seem lit ~65 % of the exposure. An unclipped lamp read by
complement gets its own fraction (a column's fractions sum to 1), so nothing
is lost but that one lamp's check."""
_FAINT_FRACTION = 0.03
"""A thousandths lamp lit for less of the exposure than this is believed only
where it continues the run (:func:`_thousandths_run`): compression residue
(an unlit lamp a few grey levels high) reaches ~1.5 % of full brightness."""
_FULL_END_MS = 0.05
"""An end lamp of the bright thousandths run read within this of 1 ms is taken
as lit the whole millisecond, so a faint lamp beyond it may be light."""
_SAMPLE_RADIUS = 0.6
"""Fraction of the lamp radius sampled: the inner disc, clear of the anti-aliased rim."""
_MAX_SAMPLES = 48
"""Most pixels averaged per lamp and frame (noise falls as 1/√n; cost as n)."""
_PYRAMID_LEVELS = 4
_TOPHAT_SIZE = 15


@dataclass(frozen=True)
class PanelLocation:
    """Where the panel is in a camera's image.

    Attributes
    ----------
    centres : ndarray of shape (10, 4, 2)
        Lamp centres ``(u, v)`` in pixels, ``[digit, column]``, columns
        seconds, tenths, hundredths, thousandths.
    radius : float
        Mean lamp radius in pixels.
    corners : ndarray of shape (4, 2)
        The board's top-left, top-right, bottom-right, bottom-left corners, px.
    homography : ndarray of shape (3, 3)
        Board units (mm, :mod:`tracker.render.panel`) to pixels.
    residual_px : float
        RMS distance of the detected lamp centroids from the fitted lattice, px
        (0 for a panel given by its corners).
    """

    centres: np.ndarray
    radius: float
    corners: np.ndarray
    homography: np.ndarray
    residual_px: float = 0.0
    _samplers: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_homography(cls, homography: np.ndarray, residual_px: float = 0.0) -> "PanelLocation":
        """The panel seen through a homography from board units to pixels.

        Parameters
        ----------
        homography : ndarray of shape (3, 3)
            Board units to pixels.
        residual_px : float
            Fit residual to record, pixels.

        Returns
        -------
        PanelLocation
        """
        homography = np.asarray(homography, dtype=float)
        centres_board = lamp_centres_board()
        centres = _apply_homography(homography, centres_board)
        # Local scale (px per board unit) at each lamp from the Jacobian.
        step = 1e-3 * LAMP_PITCH
        du = _apply_homography(homography, centres_board + [step, 0.0]) - centres
        dv = _apply_homography(homography, centres_board + [0.0, step]) - centres
        area = np.abs(du[..., 0] * dv[..., 1] - du[..., 1] * dv[..., 0]) / step**2
        radius = float(LAMP_RADIUS * np.sqrt(area).mean())
        corners = _apply_homography(homography, board_corners())
        return cls(centres, radius, corners, homography, float(residual_px))

    @classmethod
    def from_corners(cls, corners) -> "PanelLocation":
        """The documented override: the panel given by its four image corners.

        Parameters
        ----------
        corners : array_like of shape (4, 2)
            The board's top-left, top-right, bottom-right and bottom-left
            corners in the image, pixels (top = the digit-0 end, left = the
            seconds column).

        Returns
        -------
        PanelLocation

        Raises
        ------
        InputError
            If the corners are not a finite (4, 2) array or are degenerate.
        """
        return cls.from_homography(board_to_image(corners))

    def sampler(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel indices that sample each lamp's inner disc, for an image shape.

        Parameters
        ----------
        shape : tuple (H, W)
            Image shape.

        Returns
        -------
        flat_index : ndarray of shape (M,) int
            Row-major pixel indices into an ``(H, W)`` image.
        lamp : ndarray of shape (M,) int
            Lamp ``digit * 4 + column`` each index samples.
        count : ndarray of shape (40,)
            Pixels per lamp (at least 1).

        Raises
        ------
        TimingError
            If a lamp lies outside the image.
        """
        key = tuple(int(s) for s in shape[:2])
        if key not in self._samplers:
            self._samplers[key] = _build_sampler(self, key)
        return self._samplers[key]


@dataclass(frozen=True)
class LightReading:
    """What one frame's panel says.

    Attributes
    ----------
    time : float
        Mid-exposure clock time modulo 10 s, seconds; NaN if unreadable.
    confidence : float
        0 (no trust) to 1: how well one clock time explains all lamp levels.
    reason : str
        Why the confidence is low ('' when it is not).
    levels : ndarray of shape (10, 4)
        Mean grey level of each lamp's inner disc.
    fractions : ndarray of shape (10, 4)
        Observed lit fraction of the exposure per lamp.
    exposure_s : float
        Exposure duration used (given or estimated from this frame), seconds;
        NaN if unknown.
    exposure_estimate_s : float
        This frame's own estimate from the interior thousandths lamps, seconds;
        NaN if fewer than three thousandths lamps were lit.
    misfit : float
        Largest difference between observed and decoded lamp fractions.
    uncertainty_s : float
        Half-width of the interval the mid-exposure may lie in beyond noise, s:
        ``(1 ms - E) / 2`` when a single thousandths lamp was lit (the whole
        exposure inside one millisecond), else 0.
    """

    time: float
    confidence: float
    reason: str
    levels: np.ndarray
    fractions: np.ndarray
    exposure_s: float = float("nan")
    exposure_estimate_s: float = float("nan")
    misfit: float = float("nan")
    uncertainty_s: float = 0.0


@dataclass(frozen=True)
class LampCalibration:
    """A camera's lamp brightness and exposure, learned over many frames.

    Attributes
    ----------
    unlit : ndarray of shape (10, 4)
        Grey level of each lamp while unlit.
    full : ndarray of shape (10, 4)
        Per lamp, the excess over unlit of the lamp lit for a whole exposure,
        grey levels (as if unclipped); NaN if it could not be learned.
    exposure_s : float
        Exposure duration, seconds; NaN if it could not be learned.
    floor : ndarray of shape (4,)
        Per column, how far above its unlit level an unlit lamp reads at most
        in this video (1.25 x the 99th percentile over frames of the
        largest), grey levels: lamps no brighter than this read as off. Zero for noise alone (the per-frame threshold
        covers it); larger in compressed video, where unlit lamps keep part
        of a neighbouring frame's light.
    """

    unlit: np.ndarray
    full: np.ndarray
    exposure_s: float
    floor: np.ndarray = field(default_factory=lambda: np.zeros(N_COLUMNS))


def _apply_homography(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points (..., 2) through a homography (3, 3)."""
    points = np.asarray(points, dtype=float)
    h = points @ homography[:, :2].T + homography[:, 2]
    return h[..., :2] / h[..., 2:3]


def _build_sampler(panel: PanelLocation, shape: tuple[int, int]):
    """Pixel indices inside each lamp's inner disc (see :meth:`PanelLocation.sampler`)."""
    height, width = shape
    centres = panel.centres.reshape(-1, 2)
    if (
        centres[:, 0].min() < 0
        or centres[:, 1].min() < 0
        or centres[:, 0].max() > width - 1
        or centres[:, 1].max() > height - 1
    ):
        raise TimingError(
            f"timing-light panel at corners {np.round(panel.corners, 1).tolist()} lies outside "
            f"the {width}x{height} image; give the panel corners of this camera's view"
        )
    reach = int(np.ceil(panel.radius * 1.5)) + 1
    offsets = np.arange(-reach, reach + 1)
    du, dv = np.meshgrid(offsets, offsets)
    base = np.rint(centres).astype(int)  # (40, 2)
    u = np.clip(base[:, 0, None] + du.ravel()[None, :], 0, width - 1)  # (40, P)
    v = np.clip(base[:, 1, None] + dv.ravel()[None, :], 0, height - 1)
    inverse = np.linalg.inv(panel.homography)
    board = _apply_homography(inverse, np.stack([u, v], axis=-1).astype(float))  # (40, P, 2)
    own = lamp_centres_board().reshape(-1, 2)
    dist2 = ((board - own[:, None, :]) ** 2).sum(axis=-1)
    inside = dist2 < (_SAMPLE_RADIUS * LAMP_RADIUS) ** 2
    # A lamp too small to hold a pixel centre in its inner disc: its nearest pixel.
    nearest = np.argmin(dist2, axis=1)
    inside[np.arange(len(own)), nearest] = True
    # A large lamp: an even subset of at most _MAX_SAMPLES of its pixels.
    step = np.ceil(inside.sum(axis=1) / _MAX_SAMPLES).astype(int)[:, None]
    rank = np.cumsum(inside, axis=1) - 1
    inside &= rank % step == 0
    lamp = np.nonzero(inside)[0]
    flat_index = (v * width + u)[inside]
    count = np.bincount(lamp, minlength=len(own)).astype(float)
    return flat_index, lamp, count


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
        The panel in this camera (:func:`find_panel`, once per video).
    exposure_s : float, optional
        The camera's exposure duration, seconds (estimate it over many frames
        with :func:`learn_lamp_calibration` and pass it back in). Needed when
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
    Sampling the lamps costs ~20 µs; decoding a single frame ~0.5–1 ms of
    numpy call overhead. Over a video, :class:`LightReader` samples each frame
    and decodes all of them at once (~15–30 µs per frame), and
    :func:`tracker.timeline.build_timeline` decodes them again with the
    camera's learned calibration anyway.
    """
    if grey.ndim != 2:
        raise InputError(
            f"read_frame_time needs a grey (H, W) frame, got shape {grey.shape}; convert to grey first"
        )
    levels = sample_lamp_levels(grey, panel)
    return decode_levels(levels, exposure_s=exposure_s, calibration=calibration)


class LightReader:
    """Streaming reader of one video's timing lights: sample every frame, decode once.

    Sampling a frame's 40 lamps costs tens of microseconds; decoding is
    vectorised over all frames at the end (a few microseconds per frame), which
    is where the per-frame cost of :func:`read_frame_time` (a few hundred
    microseconds of numpy call overhead for one frame) goes away.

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

    def add(self, grey: np.ndarray) -> np.ndarray:
        """Sample one frame's lamps; returns its levels (10, 4)."""
        levels = sample_lamp_levels(grey, self.panel)
        self._levels.append(levels)
        return levels

    def __len__(self) -> int:
        return len(self._levels)

    def readings(
        self, *, exposure_s: float | None = None, calibration: LampCalibration | None = None
    ) -> list[LightReading]:
        """Decode every frame added so far (see :func:`decode_level_stack`)."""
        if not self._levels:
            return []
        return decode_level_stack(
            np.stack(self._levels), exposure_s=exposure_s, calibration=calibration
        )


def _row_median(x: np.ndarray) -> np.ndarray:
    """Median of each row of a small (F, n) array (faster than np.median there)."""
    ordered = np.sort(x, axis=1)
    n = x.shape[1]
    return 0.5 * (ordered[:, (n - 1) // 2] + ordered[:, n // 2])


def _finite_or_zero(x: np.ndarray) -> np.ndarray:
    """x with NaN and infinities replaced by 0."""
    return np.where(np.isfinite(x), x, 0.0)


def _thousandths_run(thou: np.ndarray, given_ms: np.ndarray) -> np.ndarray:
    """The thousandths lamps (F, 10) that make each frame's run, compression residue left out.

    A lamp lit for ``_FAINT_FRACTION`` of the exposure or more is light:
    compression residue is a few grey levels (an H.264 decoder leaves an
    unlit lamp up to ~1.5 % of full brightness high where a neighbouring
    frame lit it). A fainter lamp is light only where light may be: just
    beyond an end of the bright run that was lit the whole millisecond
    (``1 / E`` within ``_FULL_END_MS``); elsewhere — apart from the run, or
    beyond an end lit part of its millisecond, where the exposure began or
    ended — it is residue. Where this cannot be told (a bright run of one
    lamp, or of two with the exposure unknown; bright lamps that are not one
    run: a reflection, another time's panel) every lit lamp counts.

    Parameters
    ----------
    thou : ndarray of shape (F, 10)
        Thousandths lamps' lit fractions (0 below the detection threshold).
    given_ms : ndarray of shape (F,)
        Exposure, ms; NaN where unknown (then the bright run's interior
        lamps, if any, tell it).

    Returns
    -------
    ndarray of shape (F, 10), bool
    """
    rows = np.arange(len(thou))
    lit = thou > 0
    bright = thou >= _FAINT_FRACTION
    starts = bright & ~np.roll(bright, 1, axis=1)
    n_bright = bright.sum(axis=1)
    k0 = np.argmax(starts, axis=1)
    kn = (k0 + n_bright - 1) % N_ROWS
    f0, fn = thou[rows, k0], thou[rows, kn]
    with np.errstate(all="ignore"):
        own_ms = (n_bright - 2) / (np.where(bright, thou, 0.0).sum(axis=1) - f0 - fn)
    e_ms = np.where(np.isfinite(given_ms), given_ms, np.where(n_bright >= 3, own_ms, np.nan))
    run = bright.copy()
    before, after = (k0 - 1) % N_ROWS, (kn + 1) % N_ROWS
    run[rows, before] |= lit[rows, before] & (np.abs(f0 * e_ms - 1.0) < _FULL_END_MS)
    run[rows, after] |= lit[rows, after] & (np.abs(fn * e_ms - 1.0) < _FULL_END_MS)
    decidable = (starts.sum(axis=1) == 1) & (n_bright >= 2) & (n_bright <= N_ROWS - 2) & np.isfinite(e_ms)
    return np.where(decidable[:, None], run, lit)


def _decode_stack(levels: np.ndarray, exposure_s, calibration: LampCalibration | None) -> dict:
    """Decode many frames' lamp levels (F, 10, 4) at once; see the module docstring.

    Returns a dict of per-frame arrays: ``time`` (F,) s mod 10 (NaN if
    unreadable), ``confidence`` (F,), ``fractions`` (F, 10, 4), ``exposure``
    (F,) s used, ``estimate`` (F,) s from this frame, ``misfit`` (F,),
    ``reason`` list of F str.
    """
    n_frames = levels.shape[0]
    frames = np.arange(n_frames)
    if calibration is not None:
        unlit = np.broadcast_to(calibration.unlit, levels.shape)
        if exposure_s is None and np.isfinite(calibration.exposure_s):
            exposure_s = calibration.exposure_s
    else:
        unlit = np.broadcast_to(
            _row_median(levels[:, :, :3].reshape(n_frames, -1))[:, None, None], levels.shape
        )
    excess = levels - unlit
    calibrated = calibration is not None and bool(np.all(np.isfinite(calibration.full)))
    # Lamps near the top are read by complement wherever a full level is
    # known: the camera's, or that of a frame column free of them. A frame
    # with no such column (no calibration) reads only the surely clipped ones
    # so, and the lamps between NEAR_SATURATION_LEVEL and SATURATION_LEVEL by
    # their level.
    saturated = levels >= NEAR_SATURATION_LEVEL
    if not calibrated:
        no_clean = saturated.any(axis=1).all(axis=1)
        saturated = np.where(no_clean[:, None, None], levels >= SATURATION_LEVEL, saturated)
    coarse = excess[:, :, :3].reshape(n_frames, -1)
    noise = MAD_TO_SIGMA * _row_median(np.abs(coarse - _row_median(coarse)[:, None]))
    sums = excess.sum(axis=1)  # (F, 4)
    clean = ~saturated.any(axis=1) & (sums > 0)
    if calibrated:
        full_lamp = np.broadcast_to(np.asarray(calibration.full, dtype=float), levels.shape)
        full = np.full(n_frames, float(np.mean(calibration.full)))
    else:
        # Median of the unsaturated columns' sums (NaN where every column saturates).
        n_clean = clean.sum(axis=1)
        ordered = np.sort(np.where(clean, sums, np.inf), axis=1)
        lo = ordered[frames, np.maximum(n_clean - 1, 0) // 2]
        hi = ordered[frames, np.minimum(n_clean // 2, N_COLUMNS - 1)]
        full = np.where(n_clean > 0, 0.5 * (lo + hi), np.nan)
        full_lamp = np.broadcast_to(full[:, None, None], levels.shape)
    threshold = np.maximum(np.maximum(5.0 * noise, 0.01 * _finite_or_zero(full)), 1.0)[:, None, None]
    if calibration is not None:
        threshold = np.maximum(threshold, np.asarray(calibration.floor, dtype=float))
    excess = np.where(excess > threshold, excess, 0.0)
    # Column fractions: by the column's sum, or, with a saturated lamp, by the
    # full level with the saturated lamp taking the complement. With each
    # lamp's own full level learned (lamps differ), every fraction is by it:
    # absolute, and unaffected by a faint lamp lost below the threshold.
    n_sat = saturated.sum(axis=1)  # (F, 4)
    with np.errstate(all="ignore"):
        by_full = excess / full_lamp
        by_sum = excess / excess.sum(axis=1)[:, None, :]
        rest = np.where(saturated, 0.0, by_full).sum(axis=1)
        complement = np.clip(1.0 - rest, 0.0, 1.0) / np.maximum(n_sat, 1)
    if calibrated:
        by_sum = by_full
    with_sat = np.where(saturated, complement[:, None, :], by_full)
    fractions = np.where((n_sat > 0)[:, None, :], with_sat, by_sum)
    fractions = _finite_or_zero(fractions)

    # Thousandths: the run of lit lamps k0 .. k0 + n - 1 (mod 10). Faint
    # residue left out of it still counts in the misfit (``fractions``).
    if exposure_s is None:
        given_ms = np.full(n_frames, np.nan)
    else:
        given_ms = np.broadcast_to(1000.0 * np.asarray(exposure_s, dtype=float), (n_frames,))
    lit = _thousandths_run(fractions[:, :, 3], given_ms)
    thou = np.where(lit, fractions[:, :, 3], 0.0)
    n_lit = lit.sum(axis=1)
    starts = lit & ~np.roll(lit, 1, axis=1)
    n_starts = starts.sum(axis=1)
    k0 = np.argmax(starts, axis=1)
    # All ten lit (exposure 9-10 ms): the run ends in the lamp before the one it
    # starts in, and those two are the adjacent pair lit least.
    all_lit = n_lit == 10
    pair_start = (np.argmin(thou + np.roll(thou, -1, axis=1), axis=1) + 1) % 10
    k0 = np.where(all_lit, pair_start, k0)
    n_starts = np.where(all_lit, 1, n_starts)
    f0 = thou[frames, k0]
    fn = thou[frames, (k0 + n_lit - 1) % 10]
    with np.errstate(all="ignore"):
        estimate_ms = np.where(n_lit >= 3, (n_lit - 2) / (thou.sum(axis=1) - f0 - fn), np.nan)
    # Two lamps and no exposure known: take the bound 1 / max(f) (exact when the
    # larger lamp was lit a whole millisecond).
    with np.errstate(all="ignore"):
        bound_ms = np.minimum(1.0 / np.maximum(f0, fn), 2.0)
    guessed = ~np.isfinite(given_ms) & (n_lit == 2)
    used_ms = np.where(np.isfinite(given_ms), given_ms, np.where(n_lit >= 3, estimate_ms, bound_ms))
    used_ms = np.where(n_lit == 1, _finite_or_zero(given_ms), used_ms)
    e_ms = _finite_or_zero(used_ms)
    # With the exposure known, interior lamps must read 1 / E: rescale the ends
    # by that (independent of the full level and of a lost faint end lamp).
    interior = thou.sum(axis=1) - f0 - fn
    with np.errstate(all="ignore"):
        scale = np.where(
            np.isfinite(given_ms) & (n_lit >= 3) & (interior > 0), (n_lit - 2) / (e_ms * interior), 1.0
        )
    f0s, fns = f0 * scale, fn * scale
    # Mid-exposure from the start lamp and from the end lamp. An end lamp that
    # reads like an interior one (lit 1 ms, within 0.03 ms) may have lost a
    # faint neighbour below the threshold: then only the other end is used.
    from_start = k0 + 1.0 - f0s * e_ms + e_ms / 2.0
    from_end = k0 + n_lit - 1.0 + fns * e_ms - e_ms / 2.0
    full_start = np.abs(f0s * e_ms - 1.0) < 0.03
    full_end = np.abs(fns * e_ms - 1.0) < 0.03
    both = full_start == full_end
    phase_ms = np.where(both, 0.5 * (from_start + from_end), np.where(full_start, from_end, from_start))
    phase_ms = np.where(n_lit == 1, k0 + 0.5, phase_ms) % 10.0
    readable = (n_lit >= 1) & (n_starts == 1)

    # Coarse columns: centroid around the brightest lamp places the finer phase.
    k = np.argmax(fractions[:, :, :3], axis=1)  # (F, 3)
    cols = np.arange(3)[None, :]
    f_minus = fractions[frames[:, None], (k - 1) % 10, cols]
    f_mid = fractions[frames[:, None], k, cols]
    f_plus = fractions[frames[:, None], (k + 1) % 10, cols]
    total = f_minus + f_mid + f_plus
    readable &= np.all(total > 0, axis=1)
    with np.errstate(all="ignore"):
        centroid = (k + 0.5 + (f_plus - f_minus) / total) % 10.0  # (F, 3) digits
    t = phase_ms / 1000.0
    for column, period in ((2, 0.01), (1, 0.1), (0, 1.0)):
        n = np.round((centroid[:, column] * period - t) / period)
        t = (t + n * period) % (10.0 * period)
    time = np.where(readable, t, np.nan)
    uncertainty = np.where(
        n_lit == 1, np.maximum(1.0 - _finite_or_zero(used_ms), 0.0) / 2000.0, 0.0
    )

    half = _finite_or_zero(used_ms) / 2000.0
    safe_time = _finite_or_zero(time)
    model = lamp_fractions(safe_time - half, safe_time + half)  # (F, 10, 4)
    column_misfit = np.abs(fractions - model).max(axis=1)  # (F, 4)
    misfit = column_misfit.max(axis=1)
    confidence = np.exp(-((misfit / 0.1) ** 2))
    confidence = np.where(readable, confidence, 0.0)
    confidence = np.where(guessed, np.minimum(confidence, 0.5), confidence)
    worst = np.argmax(column_misfit, axis=1)
    reasons = []
    for i in range(n_frames):
        if not readable[i]:
            if n_lit[i] == 0:
                reasons.append("thousandths column dark")
            elif n_starts[i] != 1:
                reasons.append("thousandths lamps lit are not consecutive")
            else:
                reasons.append("a coarse column is dark")
        elif guessed[i]:
            reasons.append("exposure unknown: pass exposure_s (see learn_lamp_calibration)")
        elif confidence[i] < 0.5:
            reasons.append(
                f"{COLUMN_NAMES[worst[i]]} lamps do not match one clock time "
                f"(misfit {column_misfit[i, worst[i]]:.2f} of full brightness)"
            )
        else:
            reasons.append("")
    return {
        "time": time,
        "confidence": confidence,
        "fractions": fractions,
        "exposure": np.where(readable, used_ms / 1000.0, np.nan),
        "estimate": estimate_ms / 1000.0,
        "misfit": np.where(readable, misfit, np.nan),
        "reason": reasons,
        "uncertainty": uncertainty,
    }


def decode_level_stack(
    levels: np.ndarray,
    *,
    exposure_s: float | None = None,
    calibration: LampCalibration | None = None,
) -> list[LightReading]:
    """Decode many frames' lamp levels at once (a few µs per frame).

    Parameters
    ----------
    levels : ndarray of shape (F, 10, 4)
        Mean grey level per lamp and frame (:func:`sample_lamp_levels`).
    exposure_s : float, optional
        Exposure duration, seconds; overrides the calibration's.
    calibration : LampCalibration, optional
        Unlit level per lamp, full level and exposure learned for the camera.
        Without it the unlit level is the frame's median over the three coarse
        columns (at most six of their 30 lamps are lit) and the full level
        comes from the frame's unsaturated columns.

    Returns
    -------
    list of F LightReading
    """
    levels = np.asarray(levels, dtype=float)
    if levels.ndim != 3 or levels.shape[1:] != (N_ROWS, N_COLUMNS):
        raise InputError(f"lamp levels must have shape (F, 10, 4), got {levels.shape}")
    if levels.shape[0] == 0:
        return []
    out = _decode_stack(levels, exposure_s, calibration)
    return [
        LightReading(
            float(out["time"][i]),
            float(out["confidence"][i]),
            out["reason"][i],
            levels[i],
            out["fractions"][i],
            float(out["exposure"][i]),
            float(out["estimate"][i]),
            float(out["misfit"][i]),
            float(out["uncertainty"][i]),
        )
        for i in range(levels.shape[0])
    ]


def decode_levels(
    levels: np.ndarray,
    *,
    exposure_s: float | None = None,
    calibration: LampCalibration | None = None,
) -> LightReading:
    """Decode one frame's mid-exposure time from its lamp levels.

    Parameters
    ----------
    levels : ndarray of shape (10, 4)
        Mean grey level per lamp (:func:`sample_lamp_levels`).
    exposure_s, calibration
        As for :func:`decode_level_stack`.

    Returns
    -------
    LightReading
    """
    levels = np.asarray(levels, dtype=float)
    if levels.shape != (N_ROWS, N_COLUMNS):
        raise InputError(f"lamp levels must have shape (10, 4), got {levels.shape}")
    return decode_level_stack(levels[None], exposure_s=exposure_s, calibration=calibration)[0]


def learn_lamp_calibration(readings, *, min_confidence: float = 0.5) -> LampCalibration:
    """Learn a camera's unlit lamp levels, full levels and exposure from many frames.

    Lamps differ (each its own brightness), and at a steady 100 frames/s the
    same thousandths lamps are the run's ends in every frame, so nothing here
    assumes lamps alike. From the good frames' decoded times:

    1. ``unlit`` per lamp: the median level over the frames whose decoded
       exposure, widened by 0.5 ms either side, leaves the lamp off.
    2. Relative brightness of each thousandths lamp: its median excess over
       unlit in the frames where it is interior (lit exactly 1 ms, whatever
       the small error of the first decoding).
    3. ``exposure_s``: per frame, the thousandths excesses divided by those
       relative brightnesses and normalised to sum 1 are the true fractions;
       interior lamps have ``1 ms / E``. Median over frames.
    4. ``full`` per lamp: interior excess x E / 1 ms. Lamps that never were
       interior (and lamps never unlit) take the level proportional to their
       other level with the ratio the measured lamps show — exact for lamps
       whose unlit glow and lit light scale alike.
    5. ``floor`` per column: how far above ``unlit`` the lamps of step 1 read
       at most (compression residue; :func:`_unlit_floor`).

    Parameters
    ----------
    readings : sequence of LightReading
        One camera's readings (each with its ``levels``).
    min_confidence : float
        Readings below this are not used.

    Returns
    -------
    LampCalibration

    Raises
    ------
    TimingError
        If no reading is good enough to learn from.
    """
    good = [r for r in readings if np.isfinite(r.time) and r.confidence >= min_confidence]
    if not good:
        raise TimingError(
            f"no timing-light reading among {len(readings)} frames is readable; check the panel "
            "location (PanelLocation.from_corners overrides it) and that the lamps are in view"
        )
    levels = np.stack([r.levels for r in good])  # (G, 10, 4)
    times = np.array([r.time for r in good])
    estimates = np.array([r.exposure_estimate_s for r in good])
    estimates = estimates[np.isfinite(estimates)]
    exposure = float(np.median(estimates)) if estimates.size else float("nan")
    if np.isfinite(exposure):
        half = np.full(len(good), exposure / 2.0)
    else:
        half = np.nan_to_num(np.array([r.exposure_s for r in good])) / 2.0
    model = lamp_fractions(times - half, times + half)  # (G, 10, 4)
    off = lamp_fractions(times - half - 0.5e-3, times + half + 0.5e-3) <= 0.0
    unlit = _learn_unlit(levels, off)
    floor = _unlit_floor(levels, unlit, off)
    never_off = off.sum(axis=0) < 3
    unsaturated = levels < SATURATION_LEVEL
    full = np.full(unlit.shape, np.nan)
    if np.isfinite(exposure) and exposure > 0:
        interior = np.isclose(model, 1e-3 / exposure, rtol=1e-6) & unsaturated
        interior[..., :3] = False
        counts = interior.sum(axis=0)
        samples = np.where(interior, levels, np.nan)
        interior_level = np.nanmedian(np.where(counts[None] > 0, samples, 0.0), axis=0)
        interior_level = np.where(counts >= 3, interior_level, np.nan)
        interior_excess = interior_level - unlit
        # A lamp lit all video long has no unlit frames: split its interior
        # level in the unlit : excess ratio of the lamps that show both.
        both = np.isfinite(interior_excess) & ~never_off
        if both.any():
            a = float(np.median(unlit[both] / interior_excess[both]))
            guess = never_off & np.isfinite(interior_level)
            unlit = np.where(guess, interior_level * a / (1.0 + a), unlit)
            interior_excess = interior_level - unlit
        brightness = _fill_proportional(interior_excess, unlit)
        near = lamp_fractions(times - half - 0.3e-3, times + half + 0.3e-3) > 0.0
        exposure = _exposure_from_brightness(levels, unlit, brightness, model, near, exposure)
        full = interior_excess * (1000.0 * exposure)
    else:
        lit = (model > 0.2) & unsaturated
        if lit.any():
            ratio = np.median(((levels - unlit[None]) / np.where(lit, model, 1.0))[lit])
            full = np.full(unlit.shape, float(ratio))
    full = _fill_proportional(full, unlit)
    if not np.isfinite(exposure) and np.all(np.isfinite(full)):
        # Short exposures saturate the interior thousandths lamps; with the
        # full levels known they read by complement and give the exposure.
        every = np.stack([r.levels for r in readings])
        again = decode_level_stack(every, calibration=LampCalibration(unlit, full, float("nan"), floor))
        estimates = np.array([r.exposure_estimate_s for r in again if r.confidence >= min_confidence])
        estimates = estimates[np.isfinite(estimates)]
        exposure = float(np.median(estimates)) if estimates.size else float("nan")
    logger.debug(
        "lamp calibration from %d frames: exposure %.4f ms, mean full level %.1f",
        len(good),
        1000 * exposure,
        float(np.mean(full)),
    )
    return LampCalibration(unlit=unlit, full=full, exposure_s=exposure, floor=floor)


def _unlit_floor(levels: np.ndarray, unlit: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Per column (4,), how high unlit lamps read over their unlit level, grey levels.

    Per frame of ``levels`` (G, 10, 4), the largest excess over ``unlit``
    (10, 4) of the column's lamps surely unlit (``off`` (G, 10, 4)); the
    floor is 1.25 x the 99th percentile of that over the frames, the margin
    cutting the top of the tail too. Frames, not lamps, are the samples: a
    frame gone wrong as a whole (a panel from elsewhere read with confidence)
    is then one outlier, not forty. Columns with fewer than 100 such frames
    get 0.
    """
    excess = np.where(off, levels - unlit[None], -np.inf).max(axis=1)  # (G, 4)
    floor = np.zeros(N_COLUMNS)
    for column in range(N_COLUMNS):
        samples = excess[:, column][np.isfinite(excess[:, column])]
        if samples.size >= 100:
            floor[column] = max(1.25 * float(np.percentile(samples, 99.0)), 0.0)
    return floor


def _learn_unlit(levels: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Per-lamp unlit level (10, 4): median of levels (G, 10, 4) where ``off`` (G, 10, 4).

    A lamp off in fewer than three frames (lit all video long) gets the
    unlit level of the lamps of its column scaled by nothing better: the
    column's median unlit level.
    """
    counts = off.sum(axis=0)
    unlit = np.nanmedian(np.where(off | (counts < 3)[None], levels, np.nan), axis=0)
    column = np.array(
        [np.median(unlit[counts[:, c] >= 3, c]) if (counts[:, c] >= 3).any() else np.median(levels[..., c])
         for c in range(N_COLUMNS)]
    )
    return np.where(counts >= 3, unlit, column[None, :])


def _fill_proportional(values: np.ndarray, unlit: np.ndarray) -> np.ndarray:
    """Fill NaN entries of per-lamp ``values`` (10, 4) as ``ratio * unlit``, ratio from the rest."""
    known = np.isfinite(values) & (unlit > 0)
    if not known.any():
        return values
    ratio = float(np.median(values[known] / unlit[known]))
    return np.where(np.isfinite(values), values, ratio * unlit)


def _exposure_from_brightness(levels, unlit, brightness, model, near, exposure_guess) -> float:
    """Exposure (s) from thousandths fractions corrected for each lamp's brightness.

    Per good frame, the lamps lit by the first decoding's exposure widened by
    0.3 ms either side (``near`` (G, 10, 4)) are the run — so a faint end lamp
    below the detection threshold still counts, with its raw (zero-mean noise)
    excess; their excesses divided by ``brightness`` and normalised to sum 1
    are the fractions, and the lamps lit exactly 1 ms (``model`` (G, 10, 4))
    give ``E = n_interior / sum of their fractions``. Median over frames.
    """
    excess = levels[..., 3] - unlit[None, :, 3]  # (G, 10)
    relative = np.where(near[..., 3], excess / brightness[None, :, 3], 0.0)
    total = relative.sum(axis=1)
    interior = np.isclose(model[..., 3], 1e-3 / exposure_guess, rtol=1e-6)
    n_interior = interior.sum(axis=1)
    with np.errstate(all="ignore"):
        per_frame = n_interior * total / np.where(interior, relative, 0.0).sum(axis=1)
    per_frame = per_frame[(n_interior > 0) & np.isfinite(per_frame) & (total > 0)]
    if per_frame.size == 0:
        return exposure_guess
    return float(np.median(per_frame)) / 1000.0


def redecode(readings, calibration: LampCalibration) -> list[LightReading]:
    """Decode every reading again with a camera's learned calibration.

    Parameters
    ----------
    readings : sequence of LightReading
    calibration : LampCalibration

    Returns
    -------
    list of LightReading
    """
    if len(readings) == 0:
        return []
    return decode_level_stack(np.stack([r.levels for r in readings]), calibration=calibration)


# --------------------------------------------------------------------------- finding


def _disc_candidates(grey: np.ndarray, level: int, min_contrast: float) -> np.ndarray:
    """Centres of bright compact spots at one pyramid level.

    Local maxima of the white top-hat (15 px structuring element) of the
    smoothed pyramid image that stand ``min_contrast`` above their
    surroundings; a plateau counts once; the centre is the top-hat-weighted
    centroid of the 3 x 3 neighbourhood. Maxima keep touching lamps apart
    (a panel a few pixels across has lamps 2 px apart); lamps too large for a
    level give clusters of maxima there and single ones a level or two up.

    Returns
    -------
    ndarray of shape (N, 2)
        Spot centres ``(u, v)``, full-resolution pixels.
    """
    image = grey
    for _ in range(level):
        image = cv2.pyrDown(image)
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_TOPHAT_SIZE, _TOPHAT_SIZE))
    tophat = cv2.morphologyEx(image, cv2.MORPH_TOPHAT, kernel)
    peaks = (tophat >= cv2.dilate(tophat, np.ones((3, 3), np.uint8))) & (tophat > min_contrast)
    n, _, _, centroids = cv2.connectedComponentsWithStats(peaks.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros((0, 2))
    centre = np.rint(centroids[1:]).astype(int)  # (N, 2) u, v of each plateau
    height, width = tophat.shape
    vv, uu = np.indices((height, width), dtype=np.float32)
    box = (3, 3)
    total = cv2.boxFilter(tophat, -1, box, normalize=False)
    sum_u = cv2.boxFilter(tophat * uu, -1, box, normalize=False)
    sum_v = cv2.boxFilter(tophat * vv, -1, box, normalize=False)
    u_c = np.clip(centre[:, 0], 0, width - 1)
    v_c = np.clip(centre[:, 1], 0, height - 1)
    weight = total[v_c, u_c]
    uv = np.stack([sum_u[v_c, u_c] / weight, sum_v[v_c, u_c] / weight], axis=1).astype(float)
    return uv * 2.0**level


def _fit_lattice(coords: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Map from lattice indices (K, 2) to pixels (K, 2): homography, or affine when few."""
    if len(coords) >= 6 and np.ptp(coords[:, 0]) >= 2 and np.ptp(coords[:, 1]) >= 2:
        homography, _ = cv2.findHomography(coords.astype(np.float64), uv.astype(np.float64), 0)
        if homography is not None and np.all(np.isfinite(homography)):
            return homography
    design = np.c_[coords, np.ones(len(coords))]
    affine, *_ = np.linalg.lstsq(design, uv, rcond=None)  # (3, 2)
    return np.vstack([affine.T, [0.0, 0.0, 1.0]])


def _grow_lattice(seed: int, uv: np.ndarray, tree: cKDTree) -> dict | None:
    """Grow a lattice of candidates from a seed; lattice index -> candidate index."""
    k = min(12, len(uv))
    dist, idx = tree.query(uv[seed], k=k)
    if k < 3 or dist[1] <= 0:
        return None
    step = dist[1]
    a = uv[idx[1]] - uv[seed]
    b_index = None
    for d, j in zip(dist[2:], idx[2:]):
        vec = uv[j] - uv[seed]
        sin = abs(a[0] * vec[1] - a[1] * vec[0]) / (np.linalg.norm(a) * np.linalg.norm(vec))
        if d < 3.0 * step and sin > 0.7:
            b_index = int(j)
            break
    if b_index is None:
        return None
    # Quick rejection: in a full grid the parallelogram closes (seed + a + b
    # is a lamp too); random spots rarely do, so most seeds stop here.
    # Along each axis the grid holds at least three lamps, so seed - a or
    # seed + 2a is one too (and likewise for b).
    b_vec = uv[b_index] - uv[seed]
    tolerance = 0.3 * min(np.linalg.norm(a), np.linalg.norm(b_vec))
    probes = uv[seed] + np.array([a + b_vec, -a, 2 * a, -b_vec, 2 * b_vec])
    d_probe, i_probe = tree.query(probes)
    hit = d_probe < tolerance
    if not (hit[0] and (hit[1] or hit[2]) and (hit[3] or hit[4])):
        return None
    close = i_probe[0]
    members = {(0, 0): seed, (1, 0): int(idx[1]), (0, 1): b_index, (1, 1): int(close)}
    tried = set(members)
    for _ in range(40):
        coords = np.array(list(members.keys()), dtype=float)
        model = _fit_lattice(coords, uv[list(members.values())])
        frontier = {
            (i + di, j + dj)
            for i, j in members
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
        } - tried
        if not frontier:
            break
        tried |= frontier
        front = np.array(sorted(frontier), dtype=float)
        predicted = _apply_homography(model, front)
        pitch_i = np.linalg.norm(_apply_homography(model, front + [1.0, 0.0]) - predicted, axis=1)
        pitch_j = np.linalg.norm(_apply_homography(model, front + [0.0, 1.0]) - predicted, axis=1)
        tolerance = 0.3 * np.minimum(pitch_i, pitch_j)
        d, j = tree.query(predicted)
        used = set(members.values())
        added = False
        for (fi, fj), dd, jj, tol in zip(front.astype(int), d, j, tolerance):
            if dd < tol and int(jj) not in used:
                members[(int(fi), int(fj))] = int(jj)
                used.add(int(jj))
                added = True
        if not added:
            break
        span = np.ptp(np.array(list(members.keys())), axis=0)
        if span.max() > 14 or span.min() > 8:
            break
    return members


def _full_grid(members: dict) -> np.ndarray | None:
    """The one fully filled 4 x 10 (or 10 x 4) window of a grown lattice, as (10, 4) candidate indices."""
    coords = np.array(list(members.keys()))
    lo = coords.min(axis=0)
    hi = coords.max(axis=0)
    found = []
    for rows_axis in (0, 1):
        shape = [N_COLUMNS, N_COLUMNS]
        shape[rows_axis] = N_ROWS
        for i0 in range(lo[0], hi[0] - shape[0] + 2):
            for j0 in range(lo[1], hi[1] - shape[1] + 2):
                window = [
                    (i0 + di, j0 + dj) for di in range(shape[0]) for dj in range(shape[1])
                ]
                if all(w in members for w in window):
                    grid = np.array([members[w] for w in window]).reshape(shape)
                    found.append(grid if rows_axis == 0 else grid.T)
    if len(found) != 1:
        return None
    return found[0]


def _orient(grid: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Flip a (10, 4) grid of candidate indices to row 0 on top and columns left to right."""
    centres = uv[grid]  # (10, 4, 2)
    if centres[0, :, 1].mean() > centres[-1, :, 1].mean():
        grid = grid[::-1]
        centres = centres[::-1]
    down = centres[-1].mean(axis=0) - centres[0].mean(axis=0)
    right = centres[:, -1].mean(axis=0) - centres[:, 0].mean(axis=0)
    if right[0] * down[1] - right[1] * down[0] < 0:
        grid = grid[:, ::-1]
    return grid


def find_panel(grey: np.ndarray, *, min_contrast: float = 15.0) -> PanelLocation:
    """Find the timing-light panel: the 4 x 10 lattice of discs, in perspective.

    Disc candidates are compact connected regions of the white top-hat of a
    smoothed image pyramid (so lamps of any size from a few pixels across are
    seen, dim unlit ones included, and large bright areas are not). From each
    candidate a lattice is grown: its nearest neighbour and the nearest one in
    another direction give a first basis (kept only if the parallelogram
    closes and each axis has a third lamp — most stray spots stop there),
    and lattice points are added one
    ring at a time where a candidate lies within 0.3 pitch of the position
    predicted by the homography fitted so far. A lattice that contains exactly
    one fully filled 4 x 10 window is the panel; the board-to-image homography
    is then fitted to its 40 centroids. Other bright spots (beads, targets,
    reflections) do not fall on the lattice and are ignored.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
        Grey frame, 0–255 scale (the first frame of a video will do).
    min_contrast : float
        Least grey-level excess of an unlit lamp over the board around it.

    Returns
    -------
    PanelLocation

    Raises
    ------
    TimingError
        If no full 4 x 10 grid is found (the message says what was found), or
        two panels are.
    """
    if grey.ndim != 2:
        raise InputError(f"find_panel needs a grey (H, W) frame, got shape {grey.shape}")
    image = grey.astype(np.float32)
    best_partial = 0
    n_spots = 0
    # Coarse levels first: they hold few candidates, so a panel of lamps a few
    # pixels across or more is found fast; the fine levels only when needed.
    for level in reversed(range(_PYRAMID_LEVELS)):
        if min(image.shape) >> level < 2 * _TOPHAT_SIZE:
            continue
        uv = _disc_candidates(image, level, min_contrast)
        n_spots = max(n_spots, len(uv))
        if len(uv) < N_ROWS * N_COLUMNS:
            continue
        tree = cKDTree(uv)
        used: set[int] = set()
        panels = []
        for seed in range(len(uv)):
            if seed in used:
                continue
            members = _grow_lattice(seed, uv, tree)
            if members is None:
                continue
            best_partial = max(best_partial, len(members))
            grid = _full_grid(members)
            if grid is None:
                continue
            if used & set(grid.ravel().tolist()):
                continue  # the same panel again, grown from another seed
            grid = _orient(grid, uv)
            used |= set(members.values())
            panels.append(_fit_panel(grid, uv, image))
        if len(panels) > 1:
            raise TimingError(
                f"found {len(panels)} timing-light panels at "
                f"{[np.round(p.centres[0, 0], 1).tolist() for p in panels]} (top-left lamp, px); "
                "give this camera's panel corners to choose one"
            )
        if panels:
            panel = panels[0]
            logger.debug(
                "timing-light panel found: lamp radius %.1f px, lattice residual %.2f px",
                panel.radius,
                panel.residual_px,
            )
            return panel
    raise TimingError(
        f"no 4 x 10 timing-light lamp grid in the frame ({n_spots} disc-like spots, largest "
        f"lattice {best_partial} lamps); check the panel is in view, or give its corners "
        "(PanelLocation.from_corners)"
    )


def _refine_centres(grey: np.ndarray, centres: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Lamp centres (N, 2) refined to the centroid of each lamp's light.

    Within a disc of 0.45 pitch around each estimate (clear of the
    neighbours, which are one pitch away and one third of a pitch in radius),
    the weight of a pixel is its excess over the window's 20th percentile
    (the board); the centre becomes the weighted centroid.
    """
    height, width = grey.shape
    reach = int(np.ceil(0.45 * pitch.max())) + 1
    offsets = np.arange(-reach, reach + 1)
    du, dv = [o.ravel() for o in np.meshgrid(offsets, offsets)]
    base = np.rint(centres).astype(int)
    u = base[:, 0, None] + du[None, :]
    v = base[:, 1, None] + dv[None, :]
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    values = grey[np.clip(v, 0, height - 1), np.clip(u, 0, width - 1)].astype(float)
    dist2 = (u - centres[:, 0, None]) ** 2 + (v - centres[:, 1, None]) ** 2
    window = inside & (dist2 <= (0.45 * pitch[:, None]) ** 2)
    masked = np.where(window, values, np.nan)
    board = np.nanpercentile(masked, 20, axis=1)
    weight = np.where(window, np.maximum(values - board[:, None], 0.0), 0.0)
    total = weight.sum(axis=1)
    ok = total > 0
    refined = centres.copy()
    refined[ok, 0] = (weight * u).sum(axis=1)[ok] / total[ok]
    refined[ok, 1] = (weight * v).sum(axis=1)[ok] / total[ok]
    return refined


def _fit_panel(grid: np.ndarray, uv: np.ndarray, grey: np.ndarray) -> PanelLocation:
    """Fit the board-to-image homography to a (10, 4) grid of candidates, refining centres."""
    src = lamp_centres_board().reshape(-1, 2)
    dst = uv[grid].reshape(-1, 2)
    homography = None
    for _ in range(3):
        homography, _ = cv2.findHomography(src, dst, 0)
        if homography is None:
            break
        predicted = _apply_homography(homography, src)
        step = _apply_homography(homography, src + [LAMP_PITCH, 0.0]) - predicted
        step2 = _apply_homography(homography, src + [0.0, LAMP_PITCH]) - predicted
        pitch = np.minimum(np.linalg.norm(step, axis=1), np.linalg.norm(step2, axis=1))
        dst = _refine_centres(grey, predicted, pitch)
    if homography is None:
        raise TimingError("timing-light lattice found but its homography is degenerate; give the panel corners")
    homography, _ = cv2.findHomography(src, dst, 0)
    residual = float(np.sqrt(((_apply_homography(homography, src) - dst) ** 2).sum(axis=1).mean()))
    return PanelLocation.from_homography(homography, residual)


def panel_mask(shape: tuple[int, int], panel: PanelLocation, *, margin: float = 0.5) -> np.ndarray:
    """Pixels on the panel, with a margin: blob detection ignores them.

    Parameters
    ----------
    shape : tuple (H, W)
        Image shape.
    panel : PanelLocation
    margin : float
        Margin around the board, in lamp pitches (board units / ``LAMP_PITCH``);
        a further 2 pixels are added.

    Returns
    -------
    ndarray of shape (H, W), bool
        True on the board and its margin.
    """
    pad = margin * LAMP_PITCH
    outline = np.array(
        [[-pad, -pad], [BOARD_WIDTH + pad, -pad], [BOARD_WIDTH + pad, BOARD_HEIGHT + pad], [-pad, BOARD_HEIGHT + pad]]
    )
    polygon = _apply_homography(panel.homography, outline)
    mask = np.zeros(shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, np.rint(polygon).astype(np.int32), 1)
    mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    return mask.astype(bool)
