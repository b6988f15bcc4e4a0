"""Bright-blob detection with subpixel centroids: targets and calibration beads.

:func:`detect_blobs` runs on every frame of every camera, so it is built from
whole-image OpenCV operations (a coarse median background, a threshold)
followed by numpy work on small windows around the few candidate maxima,
batched over all candidates at once. :func:`detect_blobs_batch` does the same
for several frames of one camera in one call, each frame's result the same as
alone, at about half the cost per frame (see Speed).

Pixel convention (SPEC §2): ``u`` to the right, ``v`` down, the centre of the
top-left pixel at ``(0, 0)``; a pixel ``(row, col)`` has its centre at
``(u, v) = (col, row)``.

Pipeline
--------
Detection runs on the frame halved in each direction (2 × 2 pixel means,
``cv2.resize`` ``INTER_AREA``): a quarter of the pixels for the whole-image
operations, and a 2 × 2 mean is a matched filter for blobs a few pixels
across. Measurement runs on the full-resolution frame.

1. Background: the half frame is averaged over cells of
   ``background_cell_px`` full pixels, median-filtered over
   ``background_cells`` × ``background_cells`` cells (a blob, smaller than
   the cell block, does not raise it) and interpolated back.
2. Noise: robust standard deviation (:data:`solver.robust.MAD_TO_SIGMA` × median absolute deviation) of
   frame minus background on a sparse pixel grid, unmasked pixels only — of
   the full frame (σ, used for every test) and of the half frame (for the
   threshold).
3. Foreground: half-frame pixels more than ``threshold_sigma`` half-frame σ
   above background.
4. Seeds: foreground local maxima; a maximum joined to a brighter one within
   ``max_diameter_px / 2`` by a path that never dips appreciably (noise on a
   flat or saturated top) is dropped, so close but separate blobs stay two.
5. Per seed, in a full-resolution window: a plane fitted to a ring outside
   the aperture (other foreground pixels excluded) is the local background;
   the aperture radius is the extent of the seed's own foreground pixels
   (those nearer to it than to any other seed) plus a margin; the
   background-subtracted, intensity-weighted centroid inside a soft-edged
   circular aperture centred on the current estimate is iterated to its fixed
   point. Because the aperture is centred on the estimate with subpixel
   precision, a residual uniform background does not bias the fixed point.
   Optionally a circular Gaussian is then fitted (batched Gauss–Newton) — see
   ``docs/blobs-and-tracking.md`` for which is better.
6. Seeds that converged onto the same blob are merged; size, shape and
   contrast tests reject the rest.

Busy seeds — next to something larger than a blob that is brighter than
the blob's surroundings (bare skin by a marker on a dark shoe, a poster's
edge): their own pixels run to the edge of the search disc, or a close
seed's do, or their ring is partly foreground with no other blob near —
take their aperture from the half frame's local top-hat and are measured
against their window's largest line-segment opening instead of a ring
plane (:mod:`tracker.blobs_busy`).

Speed
-----
The function runs on every frame, so its cost is kept near that of decoding
the frame. The whole-image work is a handful of OpenCV calls on the half
frame (fewer fresh images mean fewer page faults, which cost as much as the
arithmetic here); seeds are found among the few foreground pixels only. All
blobs are then measured in one batch of equal square windows, an (N, K, K)
float32 array: distances are formed from per-window row and column offsets,
every sum over a window (the background ring's normal equations, the
centroid, the second moments) is one matrix product with a fixed table of
monomials, and clipping uses ``cv2.threshold``, several times faster than
numpy's. No Python loop runs per pixel, and per blob only in the rare
fallback of a background ring crowded out by other blobs or the mask.

What is left is the fixed cost of about 150 numpy calls on small arrays, and
it does not grow with the number of blobs: hence the batch. Every step after
the resizes runs once for all frames of a batch, on (B, h, w) stacks of
half-frame images, each candidate carrying its frame index (an offset in
the flat index). Whatever compares blobs with each other — pixel ownership,
close pairs, merging, shoulder paths — keeps to one frame; the centroid
iteration stops per frame; and the window sums are float64 products, whose
result for a window (unlike float32's) does not depend on the other windows
or the window size. So a frame's blobs are the same, to the bit on the
frames measured, whichever batch it is in.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, fields
from itertools import pairwise
from typing import Literal

import cv2
import numpy as np
from scipy.spatial import cKDTree

from solver.robust import MAD_TO_SIGMA
from tracker.blobs.busy import open_windows
from tracker.errors import ConfigError, InputError

__all__ = ["BlobParams", "Blobs", "detect_blobs", "detect_blobs_batch"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BlobParams:
    """Options of :func:`detect_blobs`, checked on construction.

    Attributes
    ----------
    min_diameter_px, max_diameter_px : float
        Accepted range of the blob's diameter at half maximum, pixels.
    threshold_sigma : float
        A half-frame pixel (2 × 2 mean) is foreground when it is this many of
        its own noise σ above background.
    min_contrast_sigma : float
        A blob is kept when its brightest 2 × 2 mean is this many full-frame
        noise σ above its local background.
    max_elongation : float
        Largest accepted ratio of the blob's major to minor axis (from the
        intensity second moments). Motion-blurred targets are elongated, so the
        default is generous.
    background_cell_px : int
        Side of the square cells the background is averaged over, pixels.
    background_cells : int
        Odd side, in cells, of the median filter over the cell image. The
        background window (``background_cell_px * background_cells`` pixels)
        must exceed twice ``max_diameter_px``.
    seed_separation_px : float
        Candidate maxima closer than this to a brighter one are dropped, pixels.
    merge_distance_px : float
        Centroids that converge closer than this are one blob, pixels.
    ring_width_px : float
        Width of the background ring outside the aperture, pixels.
    aperture_margin_px : float
        Margin added to a blob's foreground extent to make its aperture radius.
    refine : {"centroid", "gaussian"}
        Final position: the iterated aperture centroid, or a circular Gaussian
        fitted from there.
    max_iterations : int
        Iterations of the aperture centroid.
    centroid_floor_sigma : float
        The centroid weights are the background-subtracted signal less this
        many noise σ, clipped at zero (0 gives the plain weighted centroid).
    min_noise_sigma : float
        Floor of the noise estimate in grey levels (a noise-free render would
        otherwise give σ = 0).
    follow_steps : bool
        Measure blobs next to something larger than a blob against their
        window's line-segment opening (:mod:`tracker.blobs_busy`); False
        measures every blob against its ring plane.
    """

    min_diameter_px: float = 1.5
    max_diameter_px: float = 30.0
    threshold_sigma: float = 4.0
    min_contrast_sigma: float = 6.0
    max_elongation: float = 5.0
    background_cell_px: int = 16
    background_cells: int = 5
    seed_separation_px: float = 2.5
    merge_distance_px: float = 1.0
    ring_width_px: float = 2.5
    aperture_margin_px: float = 1.5
    refine: Literal["centroid", "gaussian"] = "centroid"
    max_iterations: int = 3
    centroid_floor_sigma: float = 3.0
    min_noise_sigma: float = 0.5
    follow_steps: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "follow_steps":
                if not isinstance(value, bool):
                    raise ConfigError(f"BlobParams.follow_steps is {value!r}; give True or False.")
                continue
            if f.name == "refine":
                if value not in ("centroid", "gaussian"):
                    raise ConfigError(
                        f"BlobParams.refine is {value!r}; use 'centroid' or 'gaussian'."
                    )
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(f"BlobParams.{f.name} is {value!r}; give a finite number.")
            if value < 0 or (value == 0 and f.name != "centroid_floor_sigma"):
                raise ConfigError(f"BlobParams.{f.name} is {value}; it must be positive.")
        for name in ("background_cell_px", "background_cells", "max_iterations"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ConfigError(f"BlobParams.{name} is {getattr(self, name)}; give an integer.")
        if self.background_cells % 2 == 0:
            raise ConfigError(
                f"BlobParams.background_cells is {self.background_cells}; it must be odd. Add one."
            )
        if self.min_diameter_px >= self.max_diameter_px:
            raise ConfigError(
                f"BlobParams.min_diameter_px ({self.min_diameter_px}) must be below "
                f"max_diameter_px ({self.max_diameter_px})."
            )
        if self.background_cell_px * self.background_cells < 2 * self.max_diameter_px:
            raise ConfigError(
                f"BlobParams background window {self.background_cell_px * self.background_cells} px "
                f"is under twice max_diameter_px ({self.max_diameter_px}); raise background_cells."
            )
        if self.max_elongation < 1:
            raise ConfigError(f"BlobParams.max_elongation is {self.max_elongation}; it must be >= 1.")


@dataclass(frozen=True)
class Blobs:
    """Blobs found in one frame, one row per blob, brightest first.

    Attributes
    ----------
    uv : ndarray of shape (N, 2)
        Subpixel centre ``(u, v)``, pixels (SPEC §2 convention).
    diameter : ndarray of shape (N,)
        Diameter of the disc whose area equals the area above half maximum, pixels.
    peak : ndarray of shape (N,)
        Brightest background-subtracted pixel, grey levels.
    elongation : ndarray of shape (N,)
        Major over minor axis of the intensity second moments, >= 1.
    flux : ndarray of shape (N,)
        Background-subtracted sum inside the aperture, grey levels × pixels.
    contrast : ndarray of shape (N,)
        Brightest 2 × 2 mean above the local background, in noise σ.
    noise_sigma : float
        Robust noise estimate of the frame, grey levels.
    """

    uv: np.ndarray
    diameter: np.ndarray
    peak: np.ndarray
    elongation: np.ndarray
    flux: np.ndarray
    contrast: np.ndarray
    noise_sigma: float

    def __len__(self) -> int:
        return int(self.uv.shape[0])


def detect_blobs(
    grey: np.ndarray, params: BlobParams = BlobParams(), mask: np.ndarray | None = None
) -> Blobs:
    """Find small bright blobs and their subpixel centres in a grey frame.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8
        The frame, at least 8 px each way.
    params : BlobParams
        Detection options.
    mask : ndarray of shape (H, W), bool, optional
        True where pixels are to be ignored (e.g. the timing-light panel).

    Returns
    -------
    Blobs
        Accepted blobs, brightest (by flux) first.

    Raises
    ------
    InputError
        If ``grey`` is not a 2-D uint8 array or ``mask`` does not match it.

    Notes
    -----
    Positions follow SPEC §2: the centre of the top-left pixel is ``(0, 0)``.
    The same as :func:`detect_blobs_batch` on a batch of one frame; a
    per-frame loop should batch its frames, which is cheaper per frame.
    """
    grey = _check_frame(grey, "detect_blobs")
    return _detect([grey], _check_mask(mask, grey.shape, "detect_blobs"), params)[0]


def detect_blobs_batch(
    frames: Sequence[np.ndarray] | np.ndarray,
    params: BlobParams = BlobParams(),
    mask: np.ndarray | None = None,
) -> list[Blobs]:
    """:func:`detect_blobs` on several frames of one camera at once, at a lower cost per frame.

    Only the resizes and thresholds run per frame; everything after them
    (noise σ, seeds, and the measurement of the candidates — windows,
    background rings, centroids, tests: most of a frame's cost, in calls
    rather than arithmetic) runs once for all frames. Each frame's result is
    what :func:`detect_blobs` gives for it alone: every step that compares
    blobs (shoulders, ownership of pixels, close pairs, merging) stays within
    a frame, and the centroid iteration stops per frame. Batches of 8–16
    frames cost about half as much per frame as single frames; the frames of
    a batch are held until it is done (two half-size images each).

    Parameters
    ----------
    frames : sequence of B ndarrays of shape (H, W), uint8, or ndarray of shape (B, H, W)
        The frames, all of one shape, at least 8 px each way.
    params : BlobParams
        Detection options.
    mask : ndarray of shape (H, W), bool, optional
        True where pixels are to be ignored, shared by all frames.

    Returns
    -------
    list of B Blobs
        Per frame, in the order given, the accepted blobs brightest (by flux) first.

    Raises
    ------
    InputError
        If a frame is not a 2-D uint8 array, the frames differ in shape, or
        ``mask`` does not match them.
    """
    frames = [_check_frame(f, f"detect_blobs_batch (frame {k})") for k, f in enumerate(frames)]
    if not frames:
        return []
    for k, f in enumerate(frames):
        if f.shape != frames[0].shape:
            raise InputError(
                f"detect_blobs_batch frame {k} has shape {f.shape} but frame 0 is {frames[0].shape}; "
                "batch the frames of one camera only."
            )
    return _detect(frames, _check_mask(mask, frames[0].shape, "detect_blobs_batch"), params)


def _detect(frames: list[np.ndarray], mask: np.ndarray | None, params: BlobParams) -> list[Blobs]:
    """Blobs of checked frames (B of them, one shape, C-contiguous uint8) sharing ``mask``.

    Only the resizes and thresholds run per frame; every later step runs once
    for the batch on (B, h, w) stacks of half-frame images, a candidate's
    frame being an offset in one flat index.
    """
    half, above, background = _halve_frames(frames, params)
    half_ignore = _halve_mask(mask)
    sigma, sigma_half = _noise_sigma(_noise_samples(frames, half, background, mask, half_ignore), params)
    level = np.ceil(params.threshold_sigma * sigma_half)
    _keep_foreground(above, half_ignore, level)
    frame, seeds, seed_value = _candidates(half, above, sigma, params)
    if seeds.shape[0] == 0:
        return [_empty(s) for s in sigma]
    halves = _HalfFrames(half, above, level, half_ignore)
    return _measure(frames, halves, mask, frame, seeds, seed_value, sigma, params)


def _halve_frames(
    frames: list[np.ndarray], params: BlobParams
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The per-frame whole-image steps: half frames, their background and the excess over it.

    Returns ``half`` and ``above`` (B, h, w) uint8 (the half frames, and
    their excess over background saturated at 0), and the background on the
    two grids the noise is sampled on (:func:`_noise_samples`), (B, r, c)
    uint8 each. Only these two stacks outlive a frame (the background is
    made and dropped per frame): memory that outlives a frame is fresh pages
    in the next batch unless malloc keeps it, and page faults cost as much as
    the arithmetic here.
    """
    h, w = frames[0].shape
    # One allocation for both: freed, it is one chunk that malloc keeps for
    # the next batch rather than returning it to the system (two would).
    half, above = np.empty((2, len(frames), h // 2, w // 2), np.uint8)
    steps = (_noise_step(half.shape[1:], scale=2) // 2, _noise_step(half.shape[1:], scale=1))  # half pixels
    sampled: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
    for k, grey in enumerate(frames):
        _halve(grey, out=half[k])
        background = _background(half[k], params)
        cv2.subtract(half[k], background, dst=above[k])
        for step, samples in zip(steps, sampled):
            samples.append(background[::step, ::step].copy())
    return half, above, [np.stack(s) for s in sampled]


def _noise_samples(
    frames: list[np.ndarray],
    half: np.ndarray,
    background: list[np.ndarray],
    mask: np.ndarray | None,
    half_ignore: np.ndarray | None,
) -> list[np.ndarray]:
    """Frames and half frames (B, h, w) minus background on the sparse noise grids.

    ``background`` holds the background on each grid (:func:`_halve_frames`);
    ``mask`` and ``half_ignore`` (:func:`_halve_mask`) leave out samples.
    Returns the two sets of differences (full, half), (B, M) int16 each.
    """
    hh, hw = half.shape[1:]
    full_step, half_step = _noise_step((hh, hw), scale=2), _noise_step((hh, hw), scale=1)
    full = np.stack([g[: 2 * hh : full_step, : 2 * hw : full_step] for g in frames])
    ignore_full = None if mask is None else mask[: 2 * hh : full_step, : 2 * hw : full_step]
    ignore_half = None if half_ignore is None else half_ignore[::half_step, ::half_step] > 0
    return [
        _differences(full, background[0], ignore_full),
        _differences(half[:, ::half_step, ::half_step], background[1], ignore_half),
    ]


def _keep_foreground(above: np.ndarray, half_ignore: np.ndarray | None, level: np.ndarray) -> None:
    """Zero, in place, the pixels of ``above`` (B, h, w) uint8 that are not foreground.

    Foreground: more than the frame's ``level`` (B,) grey levels above
    background and not in ``half_ignore`` (h, w) uint8 (255 where masked).
    Every level is at least 1, so after this a pixel is foreground exactly
    when it is not 0, and its value is still the weight it gets as a seed's
    own pixel.
    """
    for k in range(above.shape[0]):
        cv2.threshold(above[k], int(level[k]), 0, cv2.THRESH_TOZERO, dst=above[k])
        if half_ignore is not None:
            cv2.subtract(above[k], half_ignore, dst=above[k])


def _candidates(
    half: np.ndarray, above: np.ndarray, sigma: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeds of the half frames (B, h, w) that pass the cheap tests.

    ``above`` (B, h, w) uint8 is the half frames above their background at
    foreground pixels, 0 elsewhere (:func:`_keep_foreground`); ``sigma`` (B,)
    is each frame's noise, grey levels.

    Returns
    -------
    frame : ndarray of shape (S,), int
        Each seed's frame, ascending.
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)``, row-major within a frame.
    seed_value : ndarray of shape (S,)
        Half-frame grey levels at the seeds.
    """
    frame, seeds, seed_value = _seeds(half, above)
    # The coarse background at a seed: a seed is foreground, so not saturated.
    coarse = seed_value - above[frame, seeds[:, 0], seeds[:, 1]]
    seed_sigma = sigma[frame]
    # Cheap contrast pre-test against the coarse background: most texture and
    # noise maxima stop here, before any window is gathered.
    strong = (seed_value - coarse) >= 0.5 * params.min_contrast_sigma * seed_sigma
    frame, seeds, seed_value = frame[strong], seeds[strong], seed_value[strong]
    coarse, seed_sigma = coarse[strong], seed_sigma[strong]
    # A real saddle between two blobs dips by more than the noise of the
    # lowest of a path's samples and by a tenth of the dimmer one's contrast.
    min_dip = np.maximum(2.0 * seed_sigma, 0.1 * (seed_value - coarse))
    keep = _drop_shoulders(half, frame, seeds, seed_value, params.max_diameter_px / 4, min_dip)
    return frame[keep], seeds[keep], seed_value[keep]


def _check_frame(grey: np.ndarray, who: str) -> np.ndarray:
    """The frame as a C-contiguous uint8 (H, W) array; InputError naming ``who`` otherwise."""
    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8 or min(grey.shape) < 8:
        raise InputError(
            f"{who} needs a grey uint8 frame of shape (H, W), at least 8 px each way; "
            f"got {grey.dtype} {grey.shape}. Convert colour frames with cv2.cvtColor first."
        )
    return np.ascontiguousarray(grey)


def _check_mask(mask: np.ndarray | None, shape: tuple[int, int], who: str) -> np.ndarray | None:
    """The mask as a C-contiguous bool array of the frame's ``shape``; InputError otherwise."""
    if mask is None:
        return None
    mask = np.ascontiguousarray(mask, dtype=bool)
    if mask.shape != shape:
        raise InputError(
            f"{who} mask has shape {mask.shape} but the frame is {shape}; pass a mask of the frame's shape."
        )
    return mask


def _empty(sigma: float) -> Blobs:
    """No blobs."""
    z = np.zeros(0)
    return Blobs(np.zeros((0, 2)), z, z.copy(), z.copy(), z.copy(), z.copy(), float(sigma))


def _halve(grey: np.ndarray, out: np.ndarray) -> None:
    """2 × 2 means of the frame (H, W) into ``out`` (H // 2, W // 2) uint8.

    Half pixel ``(r, c)`` covers full pixels ``2r, 2r + 1`` × ``2c, 2c + 1``, so
    its centre is at full ``(u, v) = (2c + 0.5, 2r + 0.5)``.
    """
    h2, w2 = out.shape
    cv2.resize(grey[: 2 * h2, : 2 * w2], (w2, h2), dst=out, interpolation=cv2.INTER_AREA)


def _halve_mask(mask: np.ndarray | None) -> np.ndarray | None:
    """The half-frame mask, (H // 2, W // 2) uint8, 255 where masked (a cv2 operand), or None.

    A half pixel (see :func:`_halve`) is masked if any of its four is: the
    mask's rows read as 16-bit pairs of pixels, or-ed over pairs of rows (no
    full-size temporary: a fresh one costs its page faults).
    """
    if mask is None:
        return None
    h, w = mask.shape
    pairs = np.ascontiguousarray(mask[: h // 2 * 2, : w // 2 * 2]).view(np.uint16)  # (H', W // 2)
    return cv2.compare(cv2.bitwise_or(pairs[0::2], pairs[1::2]), 0, cv2.CMP_NE)


def _background(half: np.ndarray, params: BlobParams) -> np.ndarray:
    """Large-scale background of the half frame, uint8 of its shape.

    Cell means (``background_cell_px`` full pixels a side), a median over
    ``background_cells`` cells, bilinear interpolation back.
    """
    h, w = half.shape
    cell = params.background_cell_px / 2
    small = cv2.resize(
        half, (max(1, round(w / cell)), max(1, round(h / cell))), interpolation=cv2.INTER_AREA
    )
    k = params.background_cells
    if min(small.shape) >= k:
        small = cv2.medianBlur(small, k)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _noise_step(half_shape: tuple[int, int], scale: int) -> int:
    """Even step, pixels, of the sparse grid :func:`_noise_sigma` samples.

    ``scale`` is 2 for full frames, 1 for half frames (``half_shape`` (h, w));
    about 5000 samples. Even, so a full-frame grid maps onto the half grid:
    full pixel ``(r, c)`` reads background ``(r // 2, c // 2)``.
    """
    hb, wb = half_shape
    return 2 * max(1, int(np.sqrt(hb * wb * scale * scale / 5000) / 2))


def _differences(image: np.ndarray, background: np.ndarray, ignore: np.ndarray | None) -> np.ndarray:
    """Samples of B images minus their background, (B, M) int16 grey levels in -255 .. 255.

    ``image`` and ``background`` (B, r, c) uint8 are sampled on the grid of
    :func:`_noise_step`; ``ignore`` (r, c) bool marks samples to leave out.
    """
    g = np.subtract(image, background, dtype=np.int16).reshape(image.shape[0], -1)
    if ignore is None:
        return g
    return np.take(g, np.flatnonzero(~ignore.ravel()), axis=1)  # a boolean index is several times slower


def _noise_sigma(differences: list[np.ndarray], params: BlobParams) -> np.ndarray:
    """Robust σ (G, B), grey levels, of G sets of B images' differences from background.

    ``differences`` are G arrays (B, M_g) int16 (:func:`_differences`). The
    median absolute deviation comes from each row's histogram (511 bins)
    rather than from the samples themselves; all G·B histograms are one
    ``bincount``, bins offset by 511 per row. No samples (all masked) gives
    ``min_noise_sigma``.
    """
    g, b = len(differences), differences[0].shape[0]
    offset = 511 * np.arange(g * b).reshape(g, b, 1) + 255  # the difference 0 is bin 255 of its row
    flat = np.concatenate([(d + o).ravel() for d, o in zip(differences, offset)])
    counts = np.bincount(flat, minlength=511 * g * b).reshape(g * b, 511)
    centre = _histogram_median(counts)  # median of the differences, plus 255
    deviation = np.rint(np.abs(np.arange(511) - centre[:, None])).astype(np.intp)
    deviation += offset.reshape(-1, 1) - 255
    spread = np.bincount(deviation.ravel(), weights=counts.ravel(), minlength=counts.size).reshape(g * b, 511)
    sigma = np.maximum(MAD_TO_SIGMA * _histogram_median(spread), float(params.min_noise_sigma))
    sigma[np.repeat([d.shape[1] == 0 for d in differences], b)] = params.min_noise_sigma  # all masked
    return sigma.reshape(g, b)


def _histogram_median(counts: np.ndarray) -> np.ndarray:
    """Medians (B,) of small non-negative integers from their histograms ``counts`` (B, K).

    Returns each (interpolated) value, as an index offset: for a histogram
    of ``g + 255`` it is the median of ``g`` plus 255. Linear interpolation
    inside the median bin (values spread over ``[k - 0.5, k + 0.5)``) keeps
    it continuous, which matters when the noise spans only a few grey levels.
    """
    cum = np.cumsum(counts, axis=1)
    half = cum[:, -1:] / 2.0
    k = np.argmax(cum >= half, axis=1)  # the first bin that reaches half
    rows = np.arange(counts.shape[0])
    in_bin = counts[rows, k]
    below = cum[rows, k] - in_bin  # all of the bins before k (exact: sums of integers)
    return k - 0.5 + (half[:, 0] - below) / np.maximum(in_bin, 1)


_NEIGHBOURS = np.array([[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]])  # row-major
_PLUS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])  # the plus-shaped 5-pixel neighbourhood


def _seeds(half: np.ndarray, foreground: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local maxima of the half frames among their foreground pixels.

    A foreground pixel is a maximum when no foreground pixel among its eight
    neighbours is brighter (background neighbours count as lower) and, so
    that a plateau gives one seed, none of the four before it in row-major
    order is as bright: the first pixel of a plateau wins. Only the (few)
    foreground pixels and their neighbours are read: no whole-image pass
    beyond one ``cv2.findNonZero`` over the stack.

    Parameters
    ----------
    half : ndarray of shape (B, h, w), uint8
        The half frames, C-contiguous.
    foreground : ndarray of shape (B, h, w), uint8
        Not 0 at foreground pixels, 0 elsewhere, C-contiguous.

    Returns
    -------
    frame : ndarray of shape (S,), int
        Each seed's frame, ascending.
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)`` of each seed, in row-major order within a frame.
    value : ndarray of shape (S,)
        Half-frame grey level (a 2 × 2 mean of the frame) at the seed.
    """
    b, h, w = half.shape
    pts = cv2.findNonZero(foreground.reshape(b * h, w))
    if pts is None:
        return np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0)
    pts = pts.reshape(-1, 2).astype(np.int64)
    frame = pts[:, 1] // h
    first_row = (frame * h)[:, None]  # of the frame in the (B·h, w) stack
    rows, cols = pts[:, 1:] - first_row, pts[:, :1]  # (F, 1)
    nr, nc = rows + _NEIGHBOURS[:, 0], cols + _NEIGHBOURS[:, 1]  # (F, 8)
    flat = (_clamp(nr, 0, h - 1) + first_row) * w + _clamp(nc, 0, w - 1)
    # A neighbour's level, 0 (below any foreground pixel, which is at least
    # level + 1 above a non-negative background) where it is background or
    # outside the frame.
    nb_val = half.ravel().take(flat) * (foreground.ravel().take(flat) > 0)
    if rows.min() == 0 or cols.min() == 0 or rows.max() == h - 1 or cols.max() == w - 1:
        nb_val *= (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
    value = half.ravel().take(pts[:, 1:] * w + cols)  # (F, 1)
    is_max = (value > nb_val[:, :4]).all(axis=1) & (value >= nb_val[:, 4:]).all(axis=1)
    return frame[is_max], np.concatenate([rows, cols], axis=1)[is_max], value[is_max, 0].astype(float)


def _drop_shoulders(
    half: np.ndarray,
    frame: np.ndarray,
    seeds: np.ndarray,
    value: np.ndarray,
    reach: float,
    min_dip: np.ndarray,
) -> np.ndarray:
    """Indices of seeds that are separate blobs, not noise maxima on a brighter blob.

    A seed (half-frame ``(row, col)`` (S, 2) in the half frame (B, h, w) of
    its ``frame`` (S,)) is dropped when a brighter seed of its frame within
    ``reach`` half-frame pixels is joined to it by a straight path whose
    level (plus-shaped 5-pixel mean of the half frame) never dips more than
    ``min_dip`` (per seed, grey levels) below both ends. Of equal seeds the
    later one is the dimmer.
    """
    pairs = _pairs_within(seeds, reach, frame)
    if pairs.size == 0:
        return np.arange(seeds.shape[0])
    i, j = pairs[:, 0], pairs[:, 1]
    i_dim = (value[i] < value[j]) | ((value[i] == value[j]) & (i > j))
    dim, bright = np.where(i_dim, i, j), np.where(i_dim, j, i)
    steps = int(np.ceil(2 * reach))
    t = np.arange(steps + 1) / steps  # 0 .. 1
    path = seeds[dim, None, :] + t[None, :, None] * (seeds[bright] - seeds[dim])[:, None, :]
    path = np.rint(path).astype(np.intp)
    # Plus-shaped 5-pixel means of the half frame along the path (noise σ/4,
    # about 4 full pixels of smoothing): a noisy flat top does not fake a dip,
    # a real gap between spots a few pixels apart survives.
    _, hh, hw = half.shape
    rows = _clamp(path[..., :1] + _PLUS[:, 0], 0, hh - 1) + (frame[dim] * hh)[:, None, None]  # (K, T, 5)
    cols = _clamp(path[..., 1:] + _PLUS[:, 1], 0, hw - 1)
    level = half.reshape(-1, hw)[rows, cols].sum(axis=2, dtype=np.float32) / np.float32(5.0)
    # A saddle is a low between the two ends.
    dip = np.minimum(level[:, 0], level[:, -1]) - level.min(axis=1)
    joined = dip < min_dip[dim]
    keep = np.ones(seeds.shape[0], bool)
    keep[dim[joined]] = False
    return np.flatnonzero(keep)


_BRUTE_FORCE_POINTS = 256


def _pairs_within(points: np.ndarray, radius: float, frame: np.ndarray | None = None) -> np.ndarray:
    """Index pairs ``(i, j)``, ``i < j``, of points (N, 2) closer than ``radius``: (K, 2) int.

    A pair has ``du² + dv² <= radius²`` and, with ``frame`` (N,) int, both
    points in one frame. Brute force for the usual few points (a k-d tree
    costs more to build than it saves), a k-d tree beyond
    ``_BRUTE_FORCE_POINTS``; the tree only proposes pairs and the same test
    decides, so the pairs do not depend on the path (nor on the batch size).
    """
    points = np.asarray(points, float)
    if points.shape[0] > _BRUTE_FORCE_POINTS:
        if frame is not None:  # frames apart along a third axis: no candidates across frames
            tree = cKDTree(np.column_stack([points, frame * (2.0 * radius + 1.0)]))
        else:
            tree = cKDTree(points)
        i, j = tree.query_pairs(radius * (1 + 1e-9) + 1e-9, output_type="ndarray").T
        du, dv = (points[i] - points[j]).T
        close = du * du + dv * dv <= radius * radius
        if frame is not None:
            close &= frame[i] == frame[j]
        return np.stack([i[close], j[close]], axis=1)
    du = points[:, :1] - points[:, 0]
    dv = points[:, 1:] - points[:, 1]
    close = du * du + dv * dv <= radius * radius
    if frame is not None:
        close &= frame[:, None] == frame
    i, j = np.nonzero(close)
    upper = i < j
    return np.stack([i[upper], j[upper]], axis=1)


def _thin(points: np.ndarray, value: np.ndarray, radius: float, frame: np.ndarray) -> np.ndarray:
    """Indices of points (N, 2) with no brighter point of their ``frame`` (N,) within ``radius``.

    Ties: the lower index wins.
    """
    pairs = _pairs_within(points, radius, frame)
    keep = np.ones(points.shape[0], bool)
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        i_loses = (value[i] < value[j]) | ((value[i] == value[j]) & (i > j))
        loser = np.where(i_loses, i, j)
        keep[loser] = False
    return np.flatnonzero(keep)


@dataclass(frozen=True)
class _HalfFrames:
    """The half-frame stacks of a batch that the measurement reads.

    Attributes
    ----------
    half : ndarray of shape (B, h, w), uint8
        The half frames (2 × 2 means).
    above : ndarray of shape (B, h, w), uint8
        Half frames above their coarse background at foreground pixels, 0 elsewhere.
    level : ndarray of shape (B,)
        Each frame's foreground threshold, grey levels above background.
    ignore : ndarray of shape (h, w), uint8, or None
        255 where masked (:func:`_halve_mask`).
    """

    half: np.ndarray
    above: np.ndarray
    level: np.ndarray
    ignore: np.ndarray | None


def _measure(
    frames: list[np.ndarray],
    halves: _HalfFrames,
    mask: np.ndarray | None,
    frame: np.ndarray,
    seeds: np.ndarray,
    seed_value: np.ndarray,
    sigma: np.ndarray,
    params: BlobParams,
) -> list[Blobs]:
    """Aperture centroids, merging and tests for all seeds of all frames at once (full resolution).

    Parameters
    ----------
    frames : list of B ndarrays of shape (H, W), uint8
        The frames.
    halves : _HalfFrames
        Their half frames, foreground and thresholds.
    mask : ndarray of shape (H, W), bool, optional
        Pixels to ignore, in every frame.
    frame : ndarray of shape (S,), int
        Each seed's frame, ascending.
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)``.
    seed_value : ndarray of shape (S,)
        Half-frame grey levels at the seeds.
    sigma : ndarray of shape (B,)
        Noise σ of each frame, grey levels.
    params : BlobParams
        Detection options.

    Returns
    -------
    list of B Blobs
    """
    radius, centre, busy = _apertures(halves, frame, seeds, params)
    # The seeds other than the busy ones are measured against a plane fitted
    # to a ring; those whose ring is partly foreground with no other blob
    # near (a blob next to a bright region its own pixels did not run into)
    # join the busy ones, measured against the local grey opening.
    plain = np.setdiff1d(np.arange(seeds.shape[0]), busy, assume_unique=True)
    measured = _measure_windows(
        frames, halves.above, mask, frame[plain], centre[plain], radius[plain], seed_value[plain], sigma, params,
        False,
    )
    crowded = (measured.pop("ring_foreground") > _BUSY_RING_FOREGROUND) & params.follow_steps
    if crowded.any():
        strong = measured["contrast"] >= params.min_contrast_sigma  # only blobs, not noise on the region
        crowded &= ~_near_another(centre[plain], radius[plain] + 1.0 + params.ring_width_px, frame[plain], strong)
    if crowded.any():
        again = plain[crowded]
        radius[again], centre[again] = _busy_apertures(halves, frame[again], seeds[again], params)
        radius[again] = _part_close_pairs(centre, radius, frame)[again]
        busy = np.sort(np.concatenate([busy, again]))
        measured = {name: values[~crowded] for name, values in measured.items()}
        plain = plain[~crowded]
    if busy.size:
        opened = _measure_windows(
            frames, halves.above, mask, frame[busy], centre[busy], radius[busy], seed_value[busy], sigma, params,
            True,
        )
        order = np.argsort(np.concatenate([plain, busy]))  # back to the seeds' order (by frame)
        measured = {name: np.concatenate([measured[name], opened[name]])[order] for name in measured}
    keep = _accept(measured, frame, frames[0].shape, params)
    if log.isEnabledFor(logging.DEBUG):  # the noise range costs numpy calls
        log.debug(
            "detect_blobs: %d frames, %d seeds, %d blobs, noise %.2f-%.2f",
            len(frames), seeds.shape[0], keep.size, sigma.min(), sigma.max(),
        )
    bounds = np.searchsorted(frame[keep], np.arange(len(frames) + 1))
    return [
        Blobs(**{name: measured[name][keep[a:b]] for name in _FIGURES}, noise_sigma=float(s))
        for a, b, s in zip(bounds[:-1], bounds[1:], sigma)
    ]


def _apertures(
    halves: _HalfFrames, frame: np.ndarray, seeds: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every seed's aperture radius (S,) and start centre (S, 2), full px, and the busy seeds (indices).

    Busy seeds are next to something larger than a blob (bare skin by a
    marker on a dark shoe, a poster's edge): their own pixels run into it
    (:func:`_own_extent`'s ``unbounded``), or they share its pixels with a
    seed whose own pixels do. Their apertures come from the local top-hat
    instead (:func:`_busy_apertures`), and they are measured against the
    local grey opening (:mod:`tracker.blobs_busy`).
    """
    above = halves.above
    radius, centre, unbounded = _aperture_radius(above, frame, seeds, params)
    # On a flat top (a saturated spot, a motion streak) the seed can sit at
    # one end; once more from the own pixels' centroid.
    moved, far = _off_centre(centre, seeds, above.shape[1:])
    start = seeds.copy()
    if far.size:
        radius[far], centre[far], again = _aperture_radius(above, frame[far], moved[far], params)
        unbounded[far] |= again
        start[far] = moved[far]
    if not params.follow_steps:
        unbounded[:] = False
    if unbounded.any():
        pairs = _pairs_within(start, params.max_diameter_px / 2, frame)
        if pairs.size:
            i, j = pairs[unbounded[pairs[:, 1]], 0], pairs[unbounded[pairs[:, 0]], 1]
            unbounded[i] = unbounded[j] = True
    busy = np.flatnonzero(unbounded)
    if busy.size:
        radius[busy], centre[busy] = _busy_apertures(halves, frame[busy], seeds[busy], params)
    return _part_close_pairs(centre, radius, frame), centre, busy


def _measure_windows(
    frames: list[np.ndarray],
    above: np.ndarray,
    mask: np.ndarray | None,
    frame: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    seed_value: np.ndarray,
    sigma: np.ndarray,
    params: BlobParams,
    opened: bool,
) -> dict[str, np.ndarray]:
    """Centroid and figures of N blobs from their full-resolution windows.

    ``centre`` (N, 2) px is where the aperture centroid starts, ``radius``
    (N,) px the aperture, ``frame`` (N,) ascending; ``seed_value`` (N,) and
    ``sigma`` (B,) as in :func:`_measure`. The local background is a plane
    fitted to a ring around the aperture, or with ``opened`` the window's
    grey opening (:mod:`tracker.blobs_busy`, for blobs next to a step).

    Returns
    -------
    dict of str to ndarray
        ``uv`` (N, 2) and ``flux``, ``peak``, ``diameter``, ``elongation``,
        ``contrast`` (N,) each; without ``opened`` also ``ring_foreground``
        (N,), the fraction of the ring left out as foreground.
    """
    if frame.size == 0:
        empty = {name: np.zeros((0, 2) if name == "uv" else 0) for name in _FIGURES}
        return empty if opened else {**empty, "ring_foreground": np.zeros(0)}
    # One batch of windows, gathered at the start centres, big enough for the
    # largest aperture (with ``opened``, and the opening's reach around it).
    start = np.rint(centre).astype(np.int64)
    square = np.ceil(radius).astype(np.int64)  # half side of the opening's square, px
    s = _half_side(radius.max(), params) + (2 * int(square.max()) if opened else 0)
    win = _Windows.gather(frames, above, mask, frame, start, s)
    start_distance = win.distance(centre)
    if opened:
        signal, local_bg = _opened_signal(win, square)
    else:
        signal, local_bg, ring_foreground = _subtract_background(win, start_distance, centre, radius, params)
    seed_sigma = sigma[frame]
    c = _iterate_centroid(
        signal, win, start_distance, centre, radius, 1.5, int(params.max_iterations),
        params.centroid_floor_sigma * seed_sigma, frame,
    )
    ap = _aperture(win, win.distance(c), radius)
    if params.refine == "gaussian":
        c = _gaussian_refine(signal, ap, win, c, radius)
    measured = _shape_figures(signal, ap, win, c)
    measured["uv"] = c
    measured["contrast"] = (seed_value - local_bg) / seed_sigma
    if not opened:
        measured["ring_foreground"] = ring_foreground
    return measured


def _opened_signal(win: _Windows, square: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signal above each window's grey opening by a square of half side ``square`` (N,) px.

    Returns the signal (N, K, K) float32, 0 at invalid pixels, and the
    opening at each window's centre pixel (N,), grey levels. Windows of
    one square size are opened together.
    """
    value = win.value.astype(np.uint8)  # grey levels, exact
    invalid = ~win.valid
    opening = np.empty_like(value)
    for size in np.unique(square):
        group = np.flatnonzero(square == size)
        opening[group] = open_windows(value[group], invalid[group], int(size))
    signal = value.astype(np.float32) - opening
    signal *= win.valid
    k = value.shape[1] // 2
    return signal, opening[:, k, k].astype(float)


def _busy_apertures(
    halves: _HalfFrames, frame: np.ndarray, seeds: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_aperture_radius` of seeds next to something larger than a blob, from the local top-hat.

    The own pixels are those where the half frame exceeds its grey opening
    by a square larger than the largest blob (``max_diameter_px`` full px)
    by more than the frame's threshold, instead of exceeding the coarse
    background: the bright region next to the blob is no longer foreground.

    Returns ``radius`` (S,) and ``centre`` (S, 2), full px. As for the
    plain apertures, a seed at one end of a flat top is tried again from its
    own pixels' centroid.
    """
    radius, centre = _opened_extent(halves, frame, seeds, params)
    moved, far = _off_centre(centre, seeds, halves.half.shape[1:])
    if far.size:
        radius[far], centre[far] = _opened_extent(halves, frame[far], moved[far], params)
    return radius, centre


def _off_centre(centre: np.ndarray, seeds: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The half pixels (S, 2) (row, col) of the centres ``centre`` (S, 2) full px, and which of them are
    more than a half pixel from their ``seeds`` (indices): the seeds that sat at one end of a flat top."""
    hh, hw = shape
    moved = _clamp(np.rint((centre[:, ::-1] - 0.5) / 2), 0, np.array([hh - 1, hw - 1])).astype(np.int64)
    return moved, np.flatnonzero(np.abs(moved - seeds).max(axis=1) > 1)


def _opened_extent(
    halves: _HalfFrames, frame: np.ndarray, seeds: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray]:
    """One pass of :func:`_busy_apertures` from the half-frame ``seeds`` (S, 2) (row, col)."""
    r, _, _, _ = _own_grid(params.max_diameter_px / 4)
    square = r + 1  # half side, half px: the square spans more than max_diameter_px
    reach = r + 2 * square  # the opening of the own grid reads this far
    values, inside, rows, cols = _own_windows(halves.half, frame, seeds, reach)
    invalid = ~inside
    if halves.ignore is not None:
        ignored = _own_windows(halves.ignore[None], np.zeros_like(frame), seeds, reach)[0] > 0
        invalid = invalid | ignored
    top = values - open_windows(values, invalid, square)  # the opening is at most the image: no wrap
    inner = slice(2 * square, 2 * square + 2 * r + 1)
    top = np.ascontiguousarray(top[:, inner, inner])
    top *= top > halves.level[frame][:, None, None]
    inside_own = inside[..., inner, inner] & (~invalid[..., inner, inner])
    radius, centre, _ = _own_extent(top, inside_own, rows[:, inner], cols[:, inner], frame, seeds, params)
    return radius, centre


#: A blob is measured against its window's grey opening (tracker.blobs_busy)
#: when more than this fraction of its background ring is foreground.
_BUSY_RING_FOREGROUND = 0.15

_FIGURES = ("uv", "diameter", "peak", "elongation", "flux", "contrast")  # the per-blob fields of Blobs


def _half_side(radius: float, params: BlobParams) -> int:
    """Half side, px, of a window holding an aperture of ``radius`` px, its ring and the centroid's walk."""
    return int(np.ceil(radius + 1.0 + params.ring_width_px + 2.5))


def _near_another(centre: np.ndarray, reach: np.ndarray, frame: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Which blobs have an ``other`` (N,) bool blob within their ``reach`` (N,) px plus its own.

    ``centre`` (N, 2) px, ``frame`` (N,): only blobs of one frame are compared.
    """
    near = np.zeros(centre.shape[0], bool)
    pairs = _pairs_within(centre, 2.0 * reach.max(), frame)
    if pairs.size:
        i, j = pairs.T
        close = np.hypot(*(centre[i] - centre[j]).T) < reach[i] + reach[j]
        near[i[close & other[j]]] = True
        near[j[close & other[i]]] = True
    return near


def _part_close_pairs(centre: np.ndarray, radius: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Aperture radii (S,) px limited so close pairs keep to their own side of the midline.

    A blob's radius is at most half the distance to the nearest centre
    (``centre`` (S, 2) px) of its frame plus 1 px, and at least 2 px. Only
    pairs nearer than ``2 (radius - 1)`` can lower it, so only those are searched.
    """
    pairs = _pairs_within(centre, 2.0 * (radius.max() - 1.0), frame)
    if pairs.size == 0:
        return radius
    i, j = pairs.T
    du, dv = (centre[i] - centre[j]).T
    cap = np.maximum(0.5 * np.sqrt(du * du + dv * dv) + 1.0, 2.0)
    radius = radius.copy()
    np.minimum.at(radius, i, cap)
    np.minimum.at(radius, j, cap)
    return radius


def _accept(
    measured: dict[str, np.ndarray], frame: np.ndarray, shape: tuple[int, int], params: BlobParams
) -> np.ndarray:
    """Indices of the accepted blobs, by frame and brightest (by flux) first within a frame.

    Seeds of one frame whose centroids converged within ``merge_distance_px``
    are one blob, the brightest's; the size, shape and contrast tests and
    the frame's bounds (``shape`` (H, W)) reject the rest.
    """
    h, w = shape
    flux, centre, diameter = measured["flux"], measured["uv"], measured["diameter"]
    order = np.argsort(-flux, kind="stable")
    rank = -np.arange(order.size, dtype=float)  # brighter is higher
    keep = order[_thin(centre[order], rank, params.merge_distance_px, frame[order])]
    ok = (
        (flux[keep] > 0)
        & (measured["contrast"][keep] >= params.min_contrast_sigma)
        & (diameter[keep] >= params.min_diameter_px)
        & (diameter[keep] <= params.max_diameter_px)
        & (measured["elongation"][keep] <= params.max_elongation)
        & (centre[keep, 0] >= -0.5) & (centre[keep, 0] <= w - 0.5)
        & (centre[keep, 1] >= -0.5) & (centre[keep, 1] <= h - 0.5)
    )
    keep = keep[ok]  # still brightest first
    return keep[np.argsort(frame[keep], kind="stable")]


def _clamp(a: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray) -> np.ndarray:
    """``a`` limited to ``[lo, hi]`` (``np.clip`` without its per-call overhead, which is large here)."""
    return np.minimum(np.maximum(a, lo), hi)


@functools.lru_cache(maxsize=64)
def _moment_basis(s: int, dtype: type = np.float32) -> np.ndarray:
    """Monomials ``1, du, dv, du², du·dv, dv²`` of the offsets ``-s .. s`` squared, (K·K, 6) of ``dtype``.

    K = 2 s + 1; the grid is row-major
    (``dv`` along rows, ``du`` along columns), matching an (N, K, K) window
    batch reshaped to (N, K·K). ``batch.reshape(N, -1) @ basis`` gives every
    window's raw moments in one matrix product. The entries are integers
    below 2²⁴, exact in float32. Cached (read-only): built once per size.
    """
    offset = np.arange(-s, s + 1, dtype=dtype)
    dv, du = np.meshgrid(offset, offset, indexing="ij")
    du, dv = du.ravel(), dv.ravel()
    basis = np.stack([np.ones_like(du), du, dv, du * du, du * dv, dv * dv], axis=1)
    basis.flags.writeable = False
    return basis


@dataclass(frozen=True)
class _Windows:
    """A batch of square full-resolution windows, one per blob.

    Window ``n`` is centred on the pixel ``base[n]``; its element ``[n, i, j]``
    is the pixel ``(u, v) = base[n] + (offset[j], offset[i])`` (rows are
    ``v``). Positions are formed relative to a centre from ``offset`` in
    float32 without losing precision.

    Attributes
    ----------
    base : ndarray of shape (N, 2), float64
        ``(u, v)`` of each window's centre pixel, px.
    offset : ndarray of shape (K,), float32
        Offsets ``-s .. s`` of the rows and columns from the centre pixel, px.
    value : ndarray of shape (N, K, K), float32
        Grey levels.
    valid : ndarray of shape (N, K, K), bool
        False outside the frame and on the mask.
    fg : ndarray of shape (N, K, K), bool
        The half-frame foreground flag of each pixel.
    basis : ndarray of shape (K·K, 6), float64
        :func:`_moment_basis` of the window's half side.
    """

    base: np.ndarray
    offset: np.ndarray
    value: np.ndarray
    valid: np.ndarray
    fg: np.ndarray
    basis: np.ndarray

    @classmethod
    def gather(
        cls,
        frames: list[np.ndarray],
        above: np.ndarray,
        mask: np.ndarray | None,
        frame: np.ndarray,
        base: np.ndarray,
        s: int,
    ) -> _Windows:
        """Windows of side ``2 s + 1`` around the pixels ``base`` (N, 2) ``(u, v)``, int, of ``frame`` (N,).

        ``frames`` are the B full frames (H, W), ``above`` (B, h, w) uint8 the
        half frames, not 0 where foreground; ``mask`` (H, W) shared; all C-contiguous;
        ``frame`` ascending. Row and column indices are formed and clamped per
        window ((N, K) each) and broadcast into one flat index, so each array
        costs one ``take`` (the frames one per frame: stacking them would
        cost more than the takes).
        """
        h, w = frames[0].shape
        off = np.arange(-s, s + 1)
        cols = base[:, :1] + off  # (N, K) u
        rows = base[:, 1:] + off  # (N, K) v
        valid = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
        ci, ri = _clamp(cols, 0, w - 1), _clamp(rows, 0, h - 1)
        flat = (ri * w)[:, :, None] + ci[:, None, :]
        if mask is not None:
            np.greater(valid, mask.ravel().take(flat), out=valid)  # valid and not masked
        value = np.empty(flat.shape, np.uint8)
        bounds = np.searchsorted(frame, np.arange(len(frames) + 1))
        for f, (a, b) in enumerate(pairwise(bounds)):
            if b > a:
                np.take(frames[f].ravel(), flat[a:b], out=value[a:b], mode="clip")  # indices already clamped
        _, fh, fw = above.shape
        half_rows = np.minimum(ri // 2, fh - 1) + (frame * fh)[:, None]  # rows of the (B·h, w) stack
        flat_half = (half_rows * fw)[:, :, None] + np.minimum(ci // 2, fw - 1)[:, None, :]
        return cls(
            base=base.astype(float),
            offset=off.astype(np.float32),
            value=value.astype(np.float32),
            valid=valid,
            fg=above.ravel().take(flat_half) > 0,
            basis=_moment_basis(s, np.float64),
        )

    def offsets(self, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Column and row positions relative to ``centre`` (N, 2): ``x``, ``y`` (N, K) float32 px."""
        shift = (centre - self.base).astype(np.float32)
        return self.offset[None, :] - shift[:, :1], self.offset[None, :] - shift[:, 1:]

    def distance(self, centre: np.ndarray) -> np.ndarray:
        """Distance of every pixel from ``centre`` (N, 2), (N, K, K) float32 px."""
        x, y = self.offsets(centre)
        return np.sqrt((y * y)[:, :, None] + (x * x)[:, None, :])

    def moments(self, weight: np.ndarray, order: int = 2) -> np.ndarray:
        """Raw moments ``Σ w·(1, du, dv[, du², du·dv, dv²])`` of weights (N, K, K) float32 about ``base``.

        Returns (N, 3) for ``order`` 1, (N, 6) for 2. A float64 matrix
        product: float32's would cost about 1e-5 px on the centroid, and its
        result for a window depends on the other windows of the batch and on
        the window size (how BLAS blocks the sum); float64's, here, on neither.
        """
        basis = self.basis[:, :3] if order == 1 else self.basis
        return _product(weight.reshape(weight.shape[0], -1).astype(float), basis)


_BLAS_ONE_THREAD = 65536 * 4  # OpenBLAS's default threshold for a threaded gemm (SMP_THRESHOLD_MIN × 4)


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of a (N, M) and b (M, P), in row blocks of under ``_BLAS_ONE_THREAD`` multiply-adds.

    OpenBLAS hands a larger product (a batch of 16 frames' windows) to more
    threads; on a busy machine waiting for them cost 5–13 ms a call, far
    more than the product.
    """
    rows = max(1, _BLAS_ONE_THREAD // b.size)
    if a.shape[0] <= rows:
        return a @ b
    out = np.empty((a.shape[0], b.shape[1]), np.result_type(a, b))
    for start in range(0, a.shape[0], rows):
        np.matmul(a[start : start + rows], b, out=out[start : start + rows])
    return out


def _iterate_centroid(
    signal: np.ndarray,
    win: _Windows,
    start_distance: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    walk: float,
    iterations: int,
    floor: np.ndarray,
    frame: np.ndarray,
) -> np.ndarray:
    """Iterate the aperture centroid to its fixed point, (N, 2) px.

    The weights are the signal (N, K, K) less ``floor`` (N,) grey levels,
    clipped at zero: a symmetric blob stays symmetric, so the centre is
    unbiased, while the faint rim, where background texture and noise are
    most of the signal, drops out. ``start_distance`` is
    :meth:`_Windows.distance` at the start ``centre`` (N, 2). A centre that
    would leave its window (further than ``walk`` px from where it started)
    stays where it was. The blobs of a frame (``frame`` (N,)) stop
    together, once none of them moved 2e-3 px: a further step would still move
    them a little, so a frame stops exactly when it would alone.
    """
    start = centre
    floored = signal - floor.astype(np.float32)[:, None, None]
    np.maximum(floored, np.float32(0.0), out=floored)  # 0 at invalid pixels, as the signal
    distance = start_distance
    moving = np.ones(centre.shape[0], bool)
    for k in range(iterations):
        weight = _aperture(win, distance, radius, floored)
        m = win.moments(weight, order=1)
        good = m[:, :1] > 0
        new = np.where(good, win.base + m[:, 1:] / np.where(good, m[:, :1], 1.0), centre)
        d = new - start
        new = np.where(((np.einsum("ij,ij->i", d, d) <= walk * walk) & moving)[:, None], new, centre)
        step = np.abs(new - centre).max(axis=1)  # 0 for the stopped
        centre = new
        if step.max() < 2e-3 or k + 1 == iterations:
            break
        moving &= np.bincount(frame, step >= 2e-3)[frame] > 0  # a frame goes on while any of its blobs moves
        distance = win.distance(centre)
    return centre


@functools.lru_cache(maxsize=8)
def _own_grid(reach: float) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """The half-frame grid of :func:`_aperture_radius` for ``reach`` (half px), cached, read-only.

    Returns ``r`` (the grid's half side, ``ceil(reach)``), ``disc`` (K, K)
    bool (offsets within ``reach``), ``ring`` (K, K) int (the offset's ring,
    ``floor`` of its distance; ``r + 1`` outside the disc) and ``ring_of``
    (K·K, r + 2) float32, the one-hot of ``ring``, so that own-pixel counts
    per ring are one matrix product. K = 2 r + 1.
    """
    r = int(np.ceil(reach))
    off = np.arange(-r, r + 1)
    dist = np.hypot(off[None, :], off[:, None])  # rows dv, columns du
    disc = dist <= reach
    ring = np.where(disc, np.floor(dist), r + 1).astype(np.intp)
    ring_of = np.zeros((ring.size, r + 2), np.float32)
    ring_of[np.arange(ring.size), ring.ravel()] = 1.0
    for a in (disc, ring, ring_of):
        a.flags.writeable = False
    return r, disc, ring, ring_of


def _aperture_radius(
    above: np.ndarray,
    frame: np.ndarray,
    seeds: np.ndarray,
    params: BlobParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each seed's own half-frame foreground pixels: their extent and centroid.

    A foreground pixel within ``max_diameter_px / 2`` (full pixels) of a seed
    belongs to the seed it is nearest to, so close pairs split their pixels,
    and only up to the first ring (1 half pixel wide) around the seed that
    holds none of them.

    Parameters
    ----------
    above : ndarray of shape (B, h, w), uint8
        Half frames above their background (grey levels) at foreground
        pixels, 0 elsewhere; C-contiguous.
    frame : ndarray of shape (S,), int
        Each seed's frame.
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)``.
    params : BlobParams
        Detection options.

    Returns
    -------
    radius : ndarray of shape (S,)
        Aperture radius, full px: ``2·(2√λmax) + 1`` (λmax the largest
        eigenvalue of the own pixels' second moments, half px², the + 1 the
        half pixel's own size) plus ``aperture_margin_px``, in
        ``[2, max_diameter_px / 2 + aperture_margin_px]``.
    centre : ndarray of shape (S, 2)
        Background-subtracted intensity-weighted centroid ``(u, v)`` of the own
        pixels in full-frame px, where the aperture centroid starts.
    unbounded : ndarray of shape (S,), bool
        The own pixels reach the edge of the grid (no empty ring within
        ``max_diameter_px / 2``): the seed sits on something larger than a
        blob, or next to it (see :mod:`tracker.blobs_busy`).
    """
    r, _, _, _ = _own_grid(params.max_diameter_px / 4)
    weight, inside, rows, cols = _own_windows(above, frame, seeds, r)
    return _own_extent(weight, inside, rows, cols, frame, seeds, params)


def _own_windows(
    stack: np.ndarray, frame: np.ndarray, seeds: np.ndarray, r: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The (S, K, K) half-frame windows of ``stack`` (B, h, w) around ``seeds`` (S, 2) (row, col), K = 2 r + 1.

    Returns the windows (uint8), ``inside`` (K, K) or (S, K, K) bool (in the
    frame), and each window's half-frame ``rows`` and ``cols`` (S, K) int.
    """
    h, w = stack.shape[1:]
    off = np.arange(-r, r + 1)
    rows = seeds[:, :1] + off  # (S, K)
    cols = seeds[:, 1:] + off
    if seeds.min() >= r and seeds[:, 0].max() < h - r and seeds[:, 1].max() < w - r:
        flat = (rows * w)[:, :, None] + cols[:, None, :]  # the usual case: all grids inside the frame
        inside = np.ones((2 * r + 1, 2 * r + 1), bool)
    else:
        flat = (_clamp(rows, 0, h - 1) * w)[:, :, None] + _clamp(cols, 0, w - 1)[:, None, :]
        inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    flat += (frame * (h * w))[:, None, None]  # into the (B, h, w) stack
    return stack.ravel().take(flat), inside, rows, cols


def _own_extent(
    weight: np.ndarray,
    inside: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    frame: np.ndarray,
    seeds: np.ndarray,
    params: BlobParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_aperture_radius` from the seeds' windows (:func:`_own_windows`).

    ``weight`` (S, K, K) uint8 is the grey level above background at
    foreground pixels, 0 elsewhere.
    """
    reach = params.max_diameter_px / 4
    r, disc, ring, ring_of = _own_grid(reach)
    n = seeds.shape[0]
    fg = weight > 0
    fg &= inside
    fg &= disc
    pairs = _pairs_within(seeds, 2 * reach, frame)
    if pairs.size:
        _disown(fg, rows, cols, seeds, pairs)
    # Own pixels end at the first empty ring around the seed: foreground
    # beyond a gap belongs to something else (texture, another spot). Ring
    # r + 1 is always empty, so there is always a first gap.
    own = np.empty((2, n, ring.size), np.float32)  # [0]: own pixels, [1]: their weights
    np.copyto(own[0], fg.reshape(n, -1))
    counts = _product(own[0], ring_of)  # (S, r + 2) own pixels per ring
    first_gap = (counts[:, 1:] == 0).argmax(axis=1) + 1
    unbounded = first_gap > np.floor(reach)  # own pixels out to the outermost ring inside the reach
    own[0] *= ring.ravel() < first_gap[:, None]
    np.multiply(weight.reshape(n, -1), own[0], out=own[1])
    # Raw moments about the seed of the own pixels (to second order) and of
    # their weights, in one product; integers, exact in float32.
    m = _product(own.reshape(2 * n, -1), _moment_basis(r)).astype(float)
    mf, mw = m[:n], m[n:]
    total = mw[:, :1]
    shift = np.where(total > 0, mw[:, 1:3] / np.maximum(total, 1e-12), 0.0)  # (S, 2) (du, dv), half px
    # Extent from the own pixels' second moments (a stray pixel barely moves
    # it): a uniform disc of radius a has variance a²/4 along every axis, a
    # streak of half-length L about L²/3 along its length; 2·sqrt(λmax)
    # covers both. The half pixel's own size adds one full pixel. Central
    # moments about ``shift`` from the raw ones: Σ(d - c)² = Σd² - 2cΣd + c²n.
    n_own = np.maximum(mf[:, :1], 1.0)
    raw, lin, frac = mf[:, 3:] / n_own, mf[:, 1:3] / n_own, mf[:, :1] / n_own
    cross = shift[:, [0, 0, 1]] * lin[:, [0, 1, 1]] + shift[:, [0, 1, 1]] * lin[:, [0, 0, 1]]
    sxx, sxy, syy = (raw - cross + frac * shift[:, [0, 0, 1]] * shift[:, [0, 1, 1]]).T
    lmax = (sxx + syy) / 2 + np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    extent = 2.0 * (2.0 * np.sqrt(np.maximum(lmax, 0.0))) + 1.0
    radius = _clamp(extent + params.aperture_margin_px, 2.0, 2 * reach + params.aperture_margin_px)
    centre_half = seeds[:, ::-1] + shift
    return radius, 2.0 * centre_half + 0.5, unbounded


def _disown(fg: np.ndarray, rows: np.ndarray, cols: np.ndarray, seeds: np.ndarray, pairs: np.ndarray) -> None:
    """Clear, in place, the pixels of ``fg`` (S, K, K) bool nearer to another seed than to their own.

    Window ``s`` covers half-frame rows ``rows[s]`` (K,) and columns
    ``cols[s]`` (K,) around ``seeds[s]`` (row, col); of equally near seeds the
    lower index keeps the pixel. A pixel within reach of its seed can only be
    nearer to a seed within twice the reach, so only the ``pairs`` (P, 2) of
    seeds that close (within one frame) are compared: exact integer distances.
    """
    own, other = np.concatenate([pairs, pairs[:, ::-1]]).T  # both ways round
    dr, dc = rows[own] - seeds[own, :1], cols[own] - seeds[own, 1:]  # (2P, K) from the own seed
    er, ec = rows[own] - seeds[other, :1], cols[own] - seeds[other, 1:]  # from the other
    d_own = (dr * dr)[:, :, None] + (dc * dc)[:, None, :]
    d_other = (er * er)[:, :, None] + (ec * ec)[:, None, :]
    lost = (d_other < d_own) | ((d_other == d_own) & (other < own)[:, None, None])
    p, i, j = np.nonzero(lost & fg[own])
    fg[own[p], i, j] = False


def _aperture(
    win: _Windows, distance: np.ndarray, radius: np.ndarray, times: np.ndarray | None = None
) -> np.ndarray:
    """Soft-edged circular aperture weight in [0, 1], (N, K, K) float32, 0 at invalid pixels.

    ``distance`` (N, K, K) px from the aperture's centre, ``radius`` (N,) px:
    1 out to ``radius - 0.5``, 0 from ``radius + 0.5``. With ``times``
    (N, K, K), already 0 at invalid pixels, returns the aperture times it.
    """
    ap = (radius.astype(np.float32) + np.float32(0.5))[:, None, None] - distance
    flat = ap.reshape(ap.shape[0], -1)  # cv2's clipping is several times numpy's speed here
    cv2.threshold(flat, 1.0, 1.0, cv2.THRESH_TRUNC, dst=flat)  # min(ap, 1)
    cv2.threshold(flat, 0.0, 0.0, cv2.THRESH_TOZERO, dst=flat)  # max(ap, 0)
    ap *= win.valid if times is None else times
    return ap


def _subtract_background(
    win: _Windows, distance: np.ndarray, centre: np.ndarray, radius: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray]:
    """Signal above a plane fitted to a ring around each aperture.

    The ring runs from ``radius + 1`` to ``radius + 1 + ring_width_px`` around
    ``centre`` (N, 2), ``distance`` (N, K, K) being each pixel's distance from
    it; foreground and invalid pixels are left out. The plane
    ``a + b·du + c·dv`` (offsets from the window's centre pixel) solves the
    normal equations built from the ring's moments. With fewer than 12 ring
    pixels the ring's median is used as a flat background instead, and
    without any the median of the blob's own square (:func:`_own_square`).

    Returns
    -------
    signal : ndarray of shape (N, K, K)
        Background-subtracted grey levels (0 at invalid pixels), float32.
    local_bg : ndarray of shape (N,)
        The background's value at the centre, grey levels.
    foreground : ndarray of shape (N,)
        Fraction of the (valid) ring's pixels left out as foreground.
    """
    n = centre.shape[0]
    inner = (radius.astype(np.float32) + np.float32(1.0))[:, None, None]
    ring_all = (distance > inner) & (distance <= inner + np.float32(params.ring_width_px))
    ring_all &= win.valid
    ring = np.greater(ring_all, win.fg).astype(np.float32)  # ring and not foreground
    m = win.moments(ring)  # (N, 6): n, Σdu, Σdv, Σdu², Σdu·dv, Σdv²
    rhs = win.moments(ring * win.value, order=1)  # (N, 3): ΣI, ΣI·du, ΣI·dv
    # The symmetric 3 × 3 normal equations [[a, b, c], [b, d, e], [c, e, f]]
    # solved by their adjugate (Cramer), batched: far fewer calls than
    # np.linalg for a dozen tiny systems.
    a, b, c, d, e, f = m.T
    adj = np.stack(
        [d * f - e * e, c * e - b * f, b * e - c * d, a * f - c * c, b * c - a * e, a * d - b * b], axis=1
    )[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(n, 3, 3)
    det = a * adj[:, 0, 0] + b * adj[:, 0, 1] + c * adj[:, 0, 2]
    fit = (a >= 12) & (np.abs(det) > 1e-6)
    coef = np.einsum("nij,nj->ni", adj, rhs) / np.where(fit, det, 1.0)[:, None]
    coef[~fit] = 0.0
    for k in np.flatnonzero(~fit):  # rare: a blob crowded by others or by the mask
        ring_values = win.value[k][ring_all[k]]
        values = ring_values if ring_values.size else _own_square(win, k, radius[k], params)
        coef[k] = (np.median(values), 0.0, 0.0)
    c = coef.astype(np.float32)
    off = win.offset[None, :]
    plane = (c[:, :1] + c[:, 2:3] * off)[:, :, None] + (c[:, 1:2] * off)[:, None, :]
    signal = win.value - plane
    signal *= win.valid
    shift = centre - win.base
    foreground = 1.0 - a / np.maximum(np.count_nonzero(ring_all.reshape(n, -1), axis=1), 1)
    return signal, coef[:, 0] + coef[:, 1] * shift[:, 0] + coef[:, 2] * shift[:, 1], foreground


def _own_square(win: _Windows, k: int, radius: float, params: BlobParams) -> np.ndarray:
    """Grey levels of the central square of window ``k`` that a blob of ``radius`` px alone needs, (L, L).

    The blob's own window, not the batch's (sized by its largest blob), so
    that the fallback background does not depend on the other blobs.
    """
    s = (win.offset.size - 1) // 2
    own = min(s, _half_side(radius, params))
    return win.value[k, s - own : s + own + 1, s - own : s + own + 1]


def _shape_figures(
    signal: np.ndarray, aperture: np.ndarray, win: _Windows, centre: np.ndarray
) -> dict[str, np.ndarray]:
    """Flux, peak, half-maximum diameter and elongation per blob (each (N,)).

    ``signal`` and ``aperture`` are (N, K, K); ``centre`` (N, 2) px is where
    the second moments are taken about.
    """
    n = centre.shape[0]
    weight = signal * aperture
    flux = weight.sum(axis=(1, 2), dtype=float)
    inside = aperture > 0
    # The largest signal inside the aperture: outside it, -inf is added
    # (a masked maximum in numpy is an order of magnitude slower).
    outside = cv2.threshold(aperture.reshape(n, -1), 0.0, np.inf, cv2.THRESH_BINARY_INV)[1]
    peak = (signal.reshape(n, -1) - outside).max(axis=1).astype(float)
    above = inside & (signal >= (0.5 * peak).astype(np.float32)[:, None, None])
    diameter = 2.0 * np.sqrt(np.count_nonzero(above.reshape(n, -1), axis=1) / np.pi)
    m = win.moments(np.maximum(weight, np.float32(0.0)))
    total = np.maximum(m[:, 0], 1e-12)
    cu, cv = (centre - win.base).T
    sxx = (m[:, 3] - 2 * cu * m[:, 1]) / total + cu * cu * (m[:, 0] / total)
    syy = (m[:, 5] - 2 * cv * m[:, 2]) / total + cv * cv * (m[:, 0] / total)
    sxy = (m[:, 4] - cu * m[:, 2] - cv * m[:, 1]) / total + cu * cv * (m[:, 0] / total)
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    lmax, lmin = tr / 2 + disc, np.maximum(tr / 2 - disc, 1e-12)
    elongation = np.sqrt(np.maximum(lmax, 1e-12) / lmin)
    return {"flux": flux, "peak": peak, "diameter": diameter, "elongation": elongation}


def _gaussian_refine(
    signal: np.ndarray,
    aperture: np.ndarray,
    win: _Windows,
    centre: np.ndarray,
    radius: np.ndarray,
    iterations: int = 8,
) -> np.ndarray:
    """Fit ``A exp(-((u-u0)² + (v-v0)²) / (2 s²))`` per blob by batched Gauss–Newton.

    Starts from the aperture centroid; a fit that diverges (moves further than
    the aperture radius, or gives a non-positive amplitude or width) keeps the
    centroid. ``signal`` and ``aperture`` are (N, K, K), ``centre`` (N, 2) and
    ``radius`` (N,) px; the fit uses the pixels inside the aperture.

    Returns
    -------
    ndarray of shape (N, 2)
        Refined ``(u, v)``, pixels.
    """
    n = centre.shape[0]
    wts = (aperture > 0).reshape(n, -1).astype(float)
    signal = signal.reshape(n, -1).astype(float)
    u = win.base[:, :1] + win.basis[None, :, 1].astype(float)
    v = win.base[:, 1:] + win.basis[None, :, 2].astype(float)
    u0, v0 = centre[:, 0].copy(), centre[:, 1].copy()
    pos = np.clip(signal * wts, 0, None)
    amp = pos.max(axis=1)
    s = np.sqrt(np.maximum(pos.sum(axis=1) / np.maximum(2 * np.pi * amp, 1e-12), 0.25))
    for _ in range(iterations):
        dx, dy = u - u0[:, None], v - v0[:, None]
        s2 = (s * s)[:, None]
        g = np.exp(-(dx * dx + dy * dy) / (2 * s2))
        model = amp[:, None] * g
        res = (signal - model) * wts
        jac = np.stack(
            [g, model * dx / s2, model * dy / s2, model * (dx * dx + dy * dy) / (s2 * s[:, None])], axis=2
        ) * wts[..., None]
        jtj = np.einsum("spi,spj->sij", jac, jac) + np.eye(4)[None] * 1e-9
        jtr = np.einsum("spi,sp->si", jac, res)
        delta = np.linalg.solve(jtj, jtr[..., None])[..., 0]
        amp, u0, v0, s = amp + delta[:, 0], u0 + delta[:, 1], v0 + delta[:, 2], s + delta[:, 3]
        s = np.maximum(s, 0.3)
    fitted = np.stack([u0, v0], axis=1)
    sane = (amp > 0) & (np.hypot(*(fitted - centre).T) < radius) & np.isfinite(fitted).all(axis=1)
    return np.where(sane[:, None], fitted, centre)
