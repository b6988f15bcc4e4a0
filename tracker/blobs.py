"""Bright-blob detection with subpixel centroids: targets and calibration beads.

One function, :func:`detect_blobs`, runs on every frame of every camera, so it
is built from whole-image OpenCV operations (a coarse median background, a
threshold) followed by numpy work on small windows around the few candidate
maxima, batched over all candidates at once.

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
2. Noise: robust standard deviation (1.4826 × median absolute deviation) of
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

Speed
-----
The function runs on every frame, so its cost is kept near that of decoding
the frame. The whole-image work is a handful of OpenCV calls on the half
frame (each allocates one image: fewer images mean fewer page faults, which
cost as much as the arithmetic here); seeds are found among the few
foreground pixels only. All blobs of a frame are then measured in one batch
of equal square windows, an (N, K, K) float32 array: distances are formed
from per-window row and column offsets, every sum over a window (the
background ring's normal equations, the centroid, the second moments) is one
matrix product with a fixed table of monomials, and clipping uses
``cv2.threshold``, several times faster than numpy's. No Python loop runs
per pixel, and per blob only in the rare fallback of a background ring
crowded out by other blobs or the mask.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, fields
from typing import Literal

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tracker.errors import ConfigError, InputError

__all__ = ["BlobParams", "Blobs", "detect_blobs"]

log = logging.getLogger(__name__)

_MAD_TO_SIGMA = 1.4826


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

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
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
    """
    grey, mask = _check_inputs(grey, mask)
    half, half_ignore = _halve(grey, mask)
    background = _background(half, params)
    sigma = _noise_sigma(grey, background, mask, params, scale=2)
    sigma_half = _noise_sigma(half, background, half_ignore, params, scale=1)
    level = int(np.ceil(params.threshold_sigma * sigma_half))
    # Half frame above background, saturated at 0: the foreground test and
    # the weights of each seed's own pixels.
    above = cv2.subtract(half, background)
    foreground = cv2.threshold(above, level, 1, cv2.THRESH_BINARY)[1]  # uint8 0 / 1
    if half_ignore is not None:
        foreground = cv2.subtract(foreground, half_ignore.view(np.uint8))
    seeds, seed_value = _seeds(half, foreground)
    coarse = background[seeds[:, 0], seeds[:, 1]].astype(float)
    # Cheap contrast pre-test against the coarse background: most texture and
    # noise maxima stop here, before any window is gathered.
    strong = (seed_value - coarse) >= 0.5 * params.min_contrast_sigma * sigma
    seeds, seed_value, coarse = seeds[strong], seed_value[strong], coarse[strong]
    # A real saddle between two blobs dips by more than the noise of the
    # lowest of a path's samples and by a tenth of the dimmer one's contrast.
    min_dip = np.maximum(2.0 * sigma, 0.1 * (seed_value - coarse))
    keep = _drop_shoulders(half, seeds, seed_value, params.max_diameter_px / 4, min_dip)
    seeds, seed_value = seeds[keep], seed_value[keep]
    if seeds.shape[0] == 0:
        return _empty(sigma)
    return _measure(grey, above, foreground.view(bool), mask, seeds, seed_value, sigma, params)


def _check_inputs(grey: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """The frame as a contiguous uint8 array and the mask as bool; InputError otherwise."""
    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8 or min(grey.shape) < 8:
        raise InputError(
            f"detect_blobs needs a grey uint8 frame of shape (H, W), at least 8 px each way; "
            f"got {grey.dtype} {grey.shape}. Convert colour frames with cv2.cvtColor first."
        )
    if mask is not None:
        mask = np.ascontiguousarray(mask, dtype=bool)
        if mask.shape != grey.shape:
            raise InputError(
                f"detect_blobs mask has shape {mask.shape} but the frame is {grey.shape}; "
                "pass a mask of the frame's shape."
            )
    return np.ascontiguousarray(grey), mask


def _empty(sigma: float) -> Blobs:
    """No blobs."""
    z = np.zeros(0)
    return Blobs(np.zeros((0, 2)), z, z.copy(), z.copy(), z.copy(), z.copy(), float(sigma))


def _halve(grey: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """2 × 2 means of the frame, (H // 2, W // 2), and the half-frame mask.

    Half pixel ``(r, c)`` covers full pixels ``2r, 2r + 1`` × ``2c, 2c + 1``, so
    its centre is at full ``(u, v) = (2c + 0.5, 2r + 0.5)``. A half pixel is
    masked (True, stored as a 0 / 1 byte so that it is also a cv2 operand)
    if any of its four is.
    """
    h, w = grey.shape
    h2, w2 = h // 2, w // 2
    half = cv2.resize(grey[: 2 * h2, : 2 * w2], (w2, h2), interpolation=cv2.INTER_AREA)
    half_ignore = None
    if mask is not None:
        m = np.ascontiguousarray(mask[: 2 * h2, : 2 * w2]).view(np.uint8)
        m = cv2.threshold(m, 0, 255, cv2.THRESH_BINARY)[1]  # so one masked pixel of four still counts
        m = cv2.resize(m, (w2, h2), interpolation=cv2.INTER_AREA)
        half_ignore = cv2.threshold(m, 0, 1, cv2.THRESH_BINARY)[1].view(bool)
    return half, half_ignore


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


def _noise_sigma(
    image: np.ndarray, background: np.ndarray, mask: np.ndarray | None, params: BlobParams, scale: int
) -> float:
    """Robust σ (grey levels) of ``image`` minus background on a sparse grid.

    ``background`` is on the half grid; ``scale`` is 2 for the full frame
    (pixel ``(r, c)`` then reads background ``(r // 2, c // 2)``), 1 for the
    half frame. ``mask`` (bool, of ``image``'s shape) marks pixels to leave out.
    The median absolute deviation comes from the histogram of the
    differences (511 bins) rather than from the samples themselves.
    """
    hb, wb = background.shape
    step = 2 * max(1, int(np.sqrt(hb * wb * scale * scale / 5000) / 2))  # even, so it maps onto the half grid
    img = image[: hb * scale : step, : wb * scale : step]
    bg = background[:: step // scale, :: step // scale][: img.shape[0], : img.shape[1]]
    g = img.astype(np.int16) - bg + np.int16(255)  # 0 .. 510
    if mask is not None:
        g = g[~mask[: hb * scale : step, : wb * scale : step]]
    if g.size == 0:
        return float(params.min_noise_sigma)
    counts = np.bincount(g.ravel(), minlength=511)
    centre = _histogram_median(counts)  # median of the differences, plus 255
    deviation = np.rint(np.abs(np.arange(511) - centre)).astype(np.intp)
    mad = _histogram_median(np.bincount(deviation, weights=counts, minlength=511))
    return float(max(_MAD_TO_SIGMA * mad, params.min_noise_sigma))


def _histogram_median(counts: np.ndarray) -> float:
    """Median of small non-negative integers from their histogram ``counts`` (K,).

    Returns the (interpolated) value, as an index offset: for a histogram of
    ``g + 255`` it is the median of ``g`` plus 255. Linear interpolation
    inside the median bin (values spread over ``[k - 0.5, k + 0.5)``) keeps
    it continuous, which matters when the noise spans only a few grey levels.
    """
    cum = np.cumsum(counts)
    half = cum[-1] / 2.0
    k = int(np.searchsorted(cum, half))
    below = cum[k - 1] if k > 0 else 0
    return float(k - 0.5 + (half - below) / max(counts[k], 1))


_NEIGHBOURS = np.array([[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]])  # row-major
_PLUS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])  # the plus-shaped 5-pixel neighbourhood


def _seeds(half: np.ndarray, foreground: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local maxima of the half frame among its foreground pixels.

    A foreground pixel is a maximum when no foreground pixel among its eight
    neighbours is brighter (background neighbours count as lower) and, so
    that a plateau gives one seed, none of the four before it in row-major
    order is as bright: the first pixel of a plateau wins. Only the (few)
    foreground pixels and their neighbours are read: no whole-image pass
    beyond ``cv2.findNonZero``.

    Parameters
    ----------
    half : ndarray of shape (h, w), uint8
        The half frame, C-contiguous.
    foreground : ndarray of shape (h, w), uint8
        1 at foreground pixels, 0 elsewhere, C-contiguous.

    Returns
    -------
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)`` of each seed, in row-major order.
    value : ndarray of shape (S,)
        Half-frame grey level (a 2 × 2 mean of the frame) at the seed.
    """
    h, w = half.shape
    pts = cv2.findNonZero(foreground)
    if pts is None:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    pts = pts.reshape(-1, 2).astype(np.int64)
    rows, cols = pts[:, 1:], pts[:, :1]  # (F, 1)
    nr, nc = rows + _NEIGHBOURS[:, 0], cols + _NEIGHBOURS[:, 1]  # (F, 8)
    flat = _clamp(nr, 0, h - 1) * w + _clamp(nc, 0, w - 1)
    # A neighbour's level, 0 (below any foreground pixel, which is at least
    # level + 1 above a non-negative background) where it is background or
    # outside the frame.
    nb_val = half.ravel().take(flat) * foreground.ravel().take(flat)
    if rows.min() == 0 or cols.min() == 0 or rows.max() == h - 1 or cols.max() == w - 1:
        nb_val *= (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
    value = half[rows, cols]  # (F, 1)
    is_max = (value > nb_val[:, :4]).all(axis=1) & (value >= nb_val[:, 4:]).all(axis=1)
    return np.concatenate([rows, cols], axis=1)[is_max], value[is_max, 0].astype(float)


def _drop_shoulders(
    half: np.ndarray, seeds: np.ndarray, value: np.ndarray, reach: float, min_dip: np.ndarray
) -> np.ndarray:
    """Indices of seeds that are separate blobs, not noise maxima on a brighter blob.

    A seed is dropped when a brighter seed within ``reach`` half-frame pixels
    is joined to it by a straight path whose level (plus-shaped 5-pixel mean
    of the half frame) never dips more than ``min_dip`` (per seed, grey
    levels) below both ends. Of equal seeds the later one is the dimmer.
    """
    if seeds.shape[0] < 2:
        return np.arange(seeds.shape[0])
    pairs = _pairs_within(seeds, reach)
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
    hh, hw = half.shape
    rows = _clamp(path[..., :1] + _PLUS[:, 0], 0, hh - 1)  # (K, T, 5)
    cols = _clamp(path[..., 1:] + _PLUS[:, 1], 0, hw - 1)
    level = half[rows, cols].sum(axis=2, dtype=np.float32) / np.float32(5.0)
    # A saddle is a low between the two ends.
    dip = np.minimum(level[:, 0], level[:, -1]) - level.min(axis=1)
    joined = dip < min_dip[dim]
    keep = np.ones(seeds.shape[0], bool)
    keep[dim[joined]] = False
    return np.flatnonzero(keep)


_BRUTE_FORCE_POINTS = 256


def _pairs_within(points: np.ndarray, radius: float) -> np.ndarray:
    """Index pairs ``(i, j)``, ``i < j``, of points (N, 2) closer than ``radius``: (K, 2) int.

    Brute force for the usual few points (a k-d tree costs more to build than
    it saves), a k-d tree beyond ``_BRUTE_FORCE_POINTS``.
    """
    points = np.asarray(points, float)
    if points.shape[0] > _BRUTE_FORCE_POINTS:
        return cKDTree(points).query_pairs(radius, output_type="ndarray")
    du = points[:, :1] - points[:, 0]
    dv = points[:, 1:] - points[:, 1]
    i, j = np.nonzero(du * du + dv * dv <= radius * radius)
    upper = i < j
    return np.stack([i[upper], j[upper]], axis=1)


def _nearest(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index (M,) of the nearest of ``points`` (N, 2) to each of ``queries`` (M, 2)."""
    if points.shape[0] > _BRUTE_FORCE_POINTS or points.shape[0] * queries.shape[0] > 1_000_000:
        return cKDTree(points).query(queries)[1]
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    return np.argmin(d2, axis=1)


def _thin(points: np.ndarray, value: np.ndarray, radius: float) -> np.ndarray:
    """Indices of points with no brighter point within ``radius`` (ties: lower index wins)."""
    pairs = _pairs_within(points, radius)
    keep = np.ones(points.shape[0], bool)
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        i_loses = (value[i] < value[j]) | ((value[i] == value[j]) & (i > j))
        loser = np.where(i_loses, i, j)
        keep[loser] = False
    return np.flatnonzero(keep)


def _measure(
    grey: np.ndarray,
    above: np.ndarray,
    foreground: np.ndarray,
    mask: np.ndarray | None,
    seeds: np.ndarray,
    seed_value: np.ndarray,
    sigma: float,
    params: BlobParams,
) -> Blobs:
    """Aperture centroids, merging and tests for all seeds at once (full resolution).

    ``above`` is the half frame above its background (uint8, saturated at 0),
    ``foreground`` its bool foreground, ``seeds`` (S, 2) half-frame
    ``(row, col)`` and ``seed_value`` (S,) their half-frame grey levels.
    """
    h, w = grey.shape
    radius, centre = _aperture_radius(above, foreground, seeds, params)
    # On a flat top (a saturated spot, a motion streak) the seed can sit at
    # one end; once more from the own pixels' centroid.
    hh, hw = foreground.shape
    moved = _clamp(np.rint((centre[:, ::-1] - 0.5) / 2), 0, np.array([hh - 1, hw - 1])).astype(np.int64)
    far = np.flatnonzero(np.abs(moved - seeds).max(axis=1) > 1)
    if far.size:
        radius[far], centre[far] = _aperture_radius(above, foreground, moved[far], params)
    if centre.shape[0] > 1:
        # Close pairs: keep each aperture on its own side of the midline.
        d = centre[:, None, :] - centre[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", d, d)
        np.fill_diagonal(d2, np.inf)
        radius = np.minimum(radius, np.maximum(0.5 * np.sqrt(d2.min(axis=1)) + 1.0, 2.0))
    # One batch of windows, gathered at the start centres, big enough for the
    # largest aperture, its background ring and the centroid's walk.
    half_side = int(np.ceil(radius.max() + 1.0 + params.ring_width_px + 2.5))
    win = _Windows.gather(grey, foreground, mask, np.rint(centre).astype(np.int64), half_side)
    start_distance = win.distance(centre)
    signal, local_bg = _subtract_background(win, start_distance, centre, radius, params)
    c = _iterate_centroid(
        signal, win, start_distance, centre, radius, 1.5, int(params.max_iterations),
        params.centroid_floor_sigma * sigma,
    )
    ap = _aperture(win, win.distance(c), radius)
    if params.refine == "gaussian":
        c = _gaussian_refine(signal, ap, win, c, radius)
    centre = c
    measured = _shape_figures(signal, ap, win, c)
    flux = measured["flux"]
    contrast = (seed_value - local_bg) / sigma

    order = np.argsort(-flux, kind="stable")
    keep = order[_thin(centre[order], -np.arange(order.size, dtype=float), params.merge_distance_px)]
    ok = (
        (flux[keep] > 0)
        & (contrast[keep] >= params.min_contrast_sigma)
        & (measured["diameter"][keep] >= params.min_diameter_px)
        & (measured["diameter"][keep] <= params.max_diameter_px)
        & (measured["elongation"][keep] <= params.max_elongation)
        & (centre[keep, 0] >= -0.5) & (centre[keep, 0] <= w - 0.5)
        & (centre[keep, 1] >= -0.5) & (centre[keep, 1] <= h - 0.5)
    )
    keep = keep[ok]
    keep = keep[np.argsort(-flux[keep], kind="stable")]
    log.debug("detect_blobs: %d seeds, %d blobs, noise %.2f", seeds.shape[0], keep.size, sigma)
    return Blobs(
        uv=centre[keep],
        diameter=measured["diameter"][keep],
        peak=measured["peak"][keep],
        elongation=measured["elongation"][keep],
        flux=flux[keep],
        contrast=contrast[keep],
        noise_sigma=float(sigma),
    )


def _clamp(a: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray) -> np.ndarray:
    """``a`` limited to ``[lo, hi]`` (``np.clip`` without its per-call overhead, which is large here)."""
    return np.minimum(np.maximum(a, lo), hi)


@functools.lru_cache(maxsize=64)
def _moment_basis(s: int) -> np.ndarray:
    """Monomials ``1, du, dv, du², du·dv, dv²`` of the offsets ``-s .. s`` squared, (K·K, 6) float32.

    K = 2 s + 1; the grid is row-major
    (``dv`` along rows, ``du`` along columns), matching an (N, K, K) window
    batch reshaped to (N, K·K). ``batch.reshape(N, -1) @ basis`` gives every
    window's raw moments in one matrix product. The entries are integers
    below 2²⁴, exact in float32. Cached (read-only): built once per size.
    """
    offset = np.arange(-s, s + 1, dtype=np.float32)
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
    basis : ndarray of shape (K·K, 6), float32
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
        cls, grey: np.ndarray, foreground: np.ndarray, mask: np.ndarray | None, base: np.ndarray, s: int
    ) -> _Windows:
        """Windows of side ``2 s + 1`` around the pixels ``base`` (N, 2) ``(u, v)``, int.

        Row and column indices are formed and clamped per window ((N, K)
        each) and broadcast into one flat index, so each full-size array
        costs one ``take``. ``grey``, ``foreground`` (half frame, bool) and
        ``mask`` must be C-contiguous.
        """
        h, w = grey.shape
        off = np.arange(-s, s + 1)
        cols = base[:, :1] + off  # (N, K) u
        rows = base[:, 1:] + off  # (N, K) v
        valid = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
        ci, ri = _clamp(cols, 0, w - 1), _clamp(rows, 0, h - 1)
        flat = (ri * w)[:, :, None] + ci[:, None, :]
        if mask is not None:
            np.greater(valid, mask.ravel().take(flat), out=valid)  # valid and not masked
        fh, fw = foreground.shape
        flat_half = (np.minimum(ri // 2, fh - 1) * fw)[:, :, None] + np.minimum(ci // 2, fw - 1)[:, None, :]
        return cls(
            base=base.astype(float),
            offset=off.astype(np.float32),
            value=grey.ravel().take(flat).astype(np.float32),
            valid=valid,
            fg=foreground.ravel().take(flat_half),
            basis=_moment_basis(s),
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

        One float32 matrix product; returns (N, 3) for ``order`` 1, (N, 6)
        for 2, as float64. (Sums of integers, as in the background fit,
        are exact; for the centroid the float32 sums cost about 1e-5 px.)
        """
        basis = self.basis[:, :3] if order == 1 else self.basis
        return (weight.reshape(weight.shape[0], -1) @ basis).astype(float)


def _iterate_centroid(
    signal: np.ndarray,
    win: _Windows,
    start_distance: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    walk: float,
    iterations: int,
    floor: float,
) -> np.ndarray:
    """Iterate the aperture centroid to its fixed point, (N, 2) px.

    The weights are the signal (N, K, K) less ``floor`` (grey levels), clipped
    at zero: a symmetric blob stays symmetric, so the centre is unbiased,
    while the faint rim, where background texture and noise are most of the
    signal, drops out. ``start_distance`` is :meth:`_Windows.distance` at the
    start ``centre`` (N, 2). A centre that would leave its window (further
    than ``walk`` px from where it started) stays where it was.
    """
    start = centre
    floored = signal - np.float32(floor)
    np.maximum(floored, np.float32(0.0), out=floored)  # 0 at invalid pixels, as the signal
    distance = start_distance
    for k in range(iterations):
        weight = _aperture(win, distance, radius, floored)
        m = win.moments(weight, order=1)
        good = m[:, :1] > 0
        new = np.where(good, win.base + m[:, 1:] / np.where(good, m[:, :1], 1.0), centre)
        d = new - start
        new = np.where((np.einsum("ij,ij->i", d, d) <= walk * walk)[:, None], new, centre)
        step = np.abs(new - centre).max(initial=0.0)
        centre = new
        if step < 2e-3 or k + 1 == iterations:
            break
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
    foreground: np.ndarray,
    seeds: np.ndarray,
    params: BlobParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Each seed's own half-frame foreground pixels: their extent and centroid.

    A foreground pixel within ``max_diameter_px / 2`` (full pixels) of a seed
    belongs to the seed it is nearest to, so close pairs split their pixels,
    and only up to the first ring (1 half pixel wide) around the seed that
    holds none of them.

    Parameters
    ----------
    above : ndarray of shape (h, w), uint8
        Half frame above its background, saturated at 0, grey levels; C-contiguous.
    foreground : ndarray of shape (h, w), bool
        Half-frame foreground; C-contiguous.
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
    """
    h, w = foreground.shape
    reach = params.max_diameter_px / 4
    r, disc, ring, ring_of = _own_grid(reach)
    n = seeds.shape[0]
    off = np.arange(-r, r + 1)
    rows = seeds[:, :1] + off  # (S, K)
    cols = seeds[:, 1:] + off
    if seeds.min() >= r and seeds[:, 0].max() < h - r and seeds[:, 1].max() < w - r:
        flat = (rows * w)[:, :, None] + cols[:, None, :]  # the usual case: all grids inside the frame
        inside = disc
    else:
        flat = (_clamp(rows, 0, h - 1) * w)[:, :, None] + _clamp(cols, 0, w - 1)[:, None, :]
        inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
        inside &= disc
    fg = foreground.ravel().take(flat)
    fg &= inside  # (S, K, K)
    if n > 1:
        pairs = _pairs_within(seeds, 2 * reach)
        if pairs.size:
            crowded = np.zeros(n, bool)
            crowded[pairs.ravel()] = True
            own, i, j = np.nonzero(fg & crowded[:, None, None])
            pix = np.stack([rows[own, i], cols[own, j]], axis=1).astype(float)
            lost = _nearest(seeds.astype(float), pix) != own
            fg[own[lost], i[lost], j[lost]] = False
    # Own pixels end at the first empty ring around the seed: foreground
    # beyond a gap belongs to something else (texture, another spot). Ring
    # r + 1 is always empty, so there is always a first gap.
    own = np.empty((2, n, ring.size), np.float32)  # [0]: own pixels, [1]: their weights
    np.copyto(own[0], fg.reshape(n, -1))
    counts = own[0] @ ring_of  # (S, r + 2) own pixels per ring
    first_gap = (counts[:, 1:] == 0).argmax(axis=1) + 1
    own[0] *= ring.ravel() < first_gap[:, None]
    np.multiply(above.ravel().take(flat.reshape(n, -1)), own[0], out=own[1])  # grey levels above background
    # Raw moments about the seed of the own pixels (to second order) and of
    # their weights, in one product; integers, exact in float32.
    m = (own.reshape(2 * n, -1) @ _moment_basis(r)).astype(float)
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
    return radius, 2.0 * centre_half + 0.5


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
    pixels the ring's median is used as a flat background instead.

    Returns
    -------
    signal : ndarray of shape (N, K, K)
        Background-subtracted grey levels (0 at invalid pixels), float32.
    local_bg : ndarray of shape (N,)
        The background's value at the centre, grey levels.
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
        coef[k] = (np.median(ring_values) if ring_values.size else np.median(win.value[k]), 0.0, 0.0)
    c = coef.astype(np.float32)
    off = win.offset[None, :]
    plane = (c[:, :1] + c[:, 2:3] * off)[:, :, None] + (c[:, 1:2] * off)[:, None, :]
    signal = win.value - plane
    signal *= win.valid
    shift = centre - win.base
    return signal, coef[:, 0] + coef[:, 1] * shift[:, 0] + coef[:, 2] * shift[:, 1]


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
    peak = (signal.reshape(n, -1) - outside).max(axis=1)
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
