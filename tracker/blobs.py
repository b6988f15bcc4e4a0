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

Blobs are measured in a few batches of equal window size, vectorised over
blobs and pixels; no Python loop runs per pixel, and per blob only in the
rare fallback of a background ring crowded out by other blobs or the mask.
"""

from __future__ import annotations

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
    half, half_mask = _halve(grey, mask)
    background = _background(half, params)
    sigma = _noise_sigma(grey, background, mask, params, scale=2)
    sigma_half = _noise_sigma(half, background, half_mask, params, scale=1)
    level = int(np.ceil(params.threshold_sigma * sigma_half))
    foreground = cv2.subtract(half, background) > level
    if half_mask is not None:
        foreground &= ~half_mask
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
    return _measure(grey, half, foreground, mask, background, seeds, seed_value, sigma, params)


def _check_inputs(grey: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """The frame as a contiguous uint8 array and the mask as bool; InputError otherwise."""
    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8 or min(grey.shape) < 8:
        raise InputError(
            f"detect_blobs needs a grey uint8 frame of shape (H, W), at least 8 px each way; "
            f"got {grey.dtype} {grey.shape}. Convert colour frames with cv2.cvtColor first."
        )
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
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
    """2 × 2 means of the frame, (H // 2, W // 2); a half pixel is masked if any of its four is.

    Half pixel ``(r, c)`` covers full pixels ``2r, 2r + 1`` × ``2c, 2c + 1``, so
    its centre is at full ``(u, v) = (2c + 0.5, 2r + 0.5)``.
    """
    h, w = grey.shape
    h2, w2 = h // 2, w // 2
    half = cv2.resize(grey[: 2 * h2, : 2 * w2], (w2, h2), interpolation=cv2.INTER_AREA)
    half_mask = None
    if mask is not None:
        m = np.ascontiguousarray(mask[: 2 * h2, : 2 * w2]).view(np.uint8) * np.uint8(255)
        half_mask = cv2.resize(m, (w2, h2), interpolation=cv2.INTER_AREA) > 0
    return half, half_mask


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
    half frame.
    """
    hb, wb = background.shape
    step = 2 * max(1, int(np.sqrt(hb * wb * scale * scale / 5000) / 2))  # even, so it maps onto the half grid
    img = image[: hb * scale : step, : wb * scale : step]
    bg = background[:: step // scale, :: step // scale][: img.shape[0], : img.shape[1]]
    g = img.astype(np.int16) - bg
    if mask is not None:
        g = g[~mask[: hb * scale : step, : wb * scale : step]]
    if g.size == 0:
        return float(params.min_noise_sigma)
    g = g.ravel().astype(np.int64) + 255  # 0 .. 510
    centre = _histogram_median(np.bincount(g, minlength=511))  # median of g, plus 255
    deviation = np.abs(g - centre)
    mad = _histogram_median(np.bincount(np.rint(deviation).astype(np.int64), minlength=511))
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


def _seeds(half: np.ndarray, foreground: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local maxima of the half frame among its foreground pixels.

    Returns
    -------
    seeds : ndarray of shape (S, 2), int
        Half-frame ``(row, col)`` of each seed.
    value : ndarray of shape (S,)
        Half-frame grey level (a 2 × 2 mean of the frame) at the seed.
    """
    h, w = half.shape
    pts = cv2.findNonZero(foreground.view(np.uint8))
    if pts is None:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    pts = pts.reshape(-1, 2).astype(np.int64)
    rows, cols = pts[:, 1], pts[:, 0]
    value = half[rows, cols].astype(float)
    # Neighbours are looked up among the foreground pixels (row-major sorted);
    # background neighbours count as lower. Ties on a plateau: the first
    # pixel in row-major order wins (it must beat earlier neighbours strictly).
    linear = rows * w + cols
    dr = np.array([-1, -1, -1, 0, 0, 1, 1, 1])[:, None]
    dc = np.array([-1, 0, 1, -1, 1, -1, 0, 1])[:, None]
    nb = (rows + dr) * w + (cols + dc)  # (8, F)
    inside = (rows + dr >= 0) & (rows + dr < h) & (cols + dc >= 0) & (cols + dc < w)
    j = np.minimum(np.searchsorted(linear, nb), linear.size - 1)
    nb_val = np.where(inside & (linear[j] == nb), value[j], -np.inf)
    earlier = np.arange(8)[:, None] < 4
    is_max = np.all(np.where(earlier, value > nb_val, value >= nb_val), axis=0)
    return np.stack([rows[is_max], cols[is_max]], axis=1), value[is_max]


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
    t = np.linspace(0.0, 1.0, int(np.ceil(2 * reach)) + 1)
    path = seeds[dim, None, :] + t[None, :, None] * (seeds[bright] - seeds[dim])[:, None, :]
    path = np.rint(path).astype(np.intp)
    # Plus-shaped 5-pixel means of the half frame along the path (noise σ/4,
    # about 4 full pixels of smoothing): a noisy flat top does not fake a dip,
    # a real gap between spots a few pixels apart survives.
    hh, hw = half.shape
    level = np.zeros(path.shape[:2], np.float32)
    for dr, dc in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)):
        level += half[np.clip(path[..., 0] + dr, 0, hh - 1), np.clip(path[..., 1] + dc, 0, hw - 1)]
    level /= 5.0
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
    d = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    i, j = np.nonzero(np.triu(d <= radius, k=1))
    return np.stack([i, j], axis=1)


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
    half: np.ndarray,
    foreground: np.ndarray,
    mask: np.ndarray | None,
    background: np.ndarray,
    seeds: np.ndarray,
    seed_value: np.ndarray,
    sigma: float,
    params: BlobParams,
) -> Blobs:
    """Aperture centroids, merging and tests for all seeds at once (full resolution)."""
    h, w = grey.shape
    radius, centre = _aperture_radius(half, foreground, background, seeds, params)
    # On a flat top (a saturated spot, a motion streak) the seed can sit at
    # one end; once more from the own pixels' centroid.
    hh, hw = half.shape
    moved = np.stack(
        [np.clip(np.rint((centre[:, 1] - 0.5) / 2), 0, hh - 1), np.clip(np.rint((centre[:, 0] - 0.5) / 2), 0, hw - 1)],
        axis=1,
    ).astype(np.int64)
    far = np.flatnonzero(np.abs(moved - seeds).max(axis=1) > 1)
    if far.size:
        radius[far], centre[far] = _aperture_radius(half, foreground, background, moved[far], params)
    if centre.shape[0] > 1:
        # Close pairs: keep each aperture on its own side of the midline.
        d = np.hypot(*(centre[:, None, :] - centre[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        radius = np.minimum(radius, np.maximum(0.5 * d.min(axis=1) + 1.0, 2.0))
    # Windows are gathered at the start centre; seeds are grouped by window
    # size so that one large blob does not inflate every window.
    size = np.ceil(radius + 1.0 + params.ring_width_px + 2.5).astype(int)
    size = np.where(size <= 14, min(14, size.max()), size.max())
    parts = []
    for s in np.unique(size):
        idx = np.flatnonzero(size == s)
        off = np.arange(-s, s + 1, dtype=float)
        dv, du = np.meshgrid(off, off, indexing="ij")
        base = np.rint(centre[idx, ::-1]).astype(np.int64)
        win = _window(grey, foreground, mask, base, du.ravel(), dv.ravel())
        signal, local_bg = _subtract_background(win, centre[idx], radius[idx], params)
        c = _iterate_centroid(
            signal, win, centre[idx], radius[idx], 1.5, int(params.max_iterations),
            params.centroid_floor_sigma * sigma,
        )
        ap = _aperture(win, c, radius[idx])
        if params.refine == "gaussian":
            c = _gaussian_refine(signal, ap, win, c, radius[idx])
        parts.append((idx, c, local_bg, _shape_figures(signal, ap, win, c)))
    idx = np.concatenate([p[0] for p in parts])
    inverse = np.empty_like(idx)
    inverse[idx] = np.arange(idx.size)
    centre = np.concatenate([p[1] for p in parts])[inverse]
    local_bg = np.concatenate([p[2] for p in parts])[inverse]
    measured = {k: np.concatenate([p[3][k] for p in parts])[inverse] for k in parts[0][3]}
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


def _iterate_centroid(
    signal: np.ndarray,
    win: dict[str, np.ndarray],
    centre: np.ndarray,
    radius: np.ndarray,
    walk: float,
    iterations: int,
    floor: float,
) -> np.ndarray:
    """Iterate the aperture centroid to its fixed point, (S, 2) px.

    The weights are the signal less ``floor`` (grey levels), clipped at zero:
    a symmetric blob stays symmetric, so the centre is unbiased, while the
    faint rim, where background texture and noise are most of the signal,
    drops out. A centre that would leave its window (further than ``walk``
    from where it started) stays where it was.
    """
    start = centre
    for _ in range(iterations):
        x, y = _offsets(win, centre)
        weight = np.maximum(signal - np.float32(floor), 0.0) * np.clip(
            radius[:, None].astype(np.float32) + np.float32(0.5) - np.sqrt(x * x + y * y), 0.0, 1.0
        ) * win["valid"]
        flux = weight.sum(axis=1, dtype=float)
        good = flux > 0
        new = centre.copy()
        new[good, 0] += (weight[good] * x[good]).sum(axis=1, dtype=float) / flux[good]
        new[good, 1] += (weight[good] * y[good]).sum(axis=1, dtype=float) / flux[good]
        near = np.hypot(*(new - start).T) <= walk
        new = np.where(near[:, None], new, centre)
        step = np.abs(new - centre).max(axis=1)
        centre = new
        if step.max(initial=0.0) < 2e-3:
            break
    return centre


def _window(
    grey: np.ndarray,
    foreground: np.ndarray,
    mask: np.ndarray | None,
    base: np.ndarray,
    du: np.ndarray,
    dv: np.ndarray,
) -> dict[str, np.ndarray]:
    """Gather a full-resolution square window around each base pixel (arrays (S, P)).

    ``base`` is (S, 2) ``(row, col)``; ``du``, ``dv`` (P,) the offsets (kept,
    with ``base`` as ``(u, v)``, so positions are formed relative to a centre
    in float32 without losing precision). ``value`` is grey levels, ``fg`` the
    half-frame foreground flag of the pixel and ``valid`` False outside the
    frame or on the mask.
    """
    h, w = grey.shape
    u = base[:, 1:2] + du[None, :].astype(np.int64)
    v = base[:, 0:1] + dv[None, :].astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    ui = np.clip(u, 0, w - 1)
    vi = np.clip(v, 0, h - 1)
    valid = inside if mask is None else inside & ~mask[vi, ui]
    fh, fw = foreground.shape
    return {
        "base": base[:, ::-1].astype(float),  # (S, 2) u, v of the window centre pixel
        "du": du.astype(np.float32),
        "dv": dv.astype(np.float32),
        "value": grey[vi, ui].astype(np.float32),
        "fg": foreground[np.minimum(vi // 2, fh - 1), np.minimum(ui // 2, fw - 1)],
        "valid": valid,
    }


def _offsets(win: dict[str, np.ndarray], centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Window pixel positions relative to ``centre`` (S, 2): ``x``, ``y`` of shape (S, P), float32 px."""
    shift = (centre - win["base"]).astype(np.float32)
    return win["du"][None, :] - shift[:, :1], win["dv"][None, :] - shift[:, 1:]


def _aperture_radius(
    half: np.ndarray,
    foreground: np.ndarray,
    background: np.ndarray,
    seeds: np.ndarray,
    params: BlobParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Each seed's own half-frame foreground pixels: their extent and centroid.

    A foreground pixel within ``max_diameter_px / 2`` (full pixels) of a seed
    belongs to the seed it is nearest to, so close pairs split their pixels,
    and only up to the first ring (1 half pixel wide) around the seed that
    holds none of them.

    Returns
    -------
    radius : ndarray of shape (S,)
        Aperture radius, full px: the largest distance of an own pixel from
XX
        ``aperture_margin_px``.
    centre : ndarray of shape (S, 2)
        Background-subtracted intensity-weighted centroid ``(u, v)`` of the own
        pixels in full-frame px, where the aperture centroid starts.
    """
    h, w = foreground.shape
    reach = params.max_diameter_px / 4
    r = int(np.ceil(reach))
    off = np.arange(-r, r + 1)
    dv, du = np.meshgrid(off, off, indexing="ij")
    disc = np.hypot(du, dv) <= reach
    du, dv = du[disc], dv[disc]
    u = seeds[:, 1:2] + du[None, :]
    v = seeds[:, 0:1] + dv[None, :]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    ui, vi = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    fg = foreground[vi, ui] & inside
    n = seeds.shape[0]
    crowded = np.zeros(n, bool)
    if n > 1:
        crowded[_pairs_within(seeds, 2 * reach).ravel()] = True
    if crowded.any():
        rows, cols = np.nonzero(fg & crowded[:, None])
        pix = np.stack([v[rows, cols], u[rows, cols]], axis=1).astype(float)
        nearest = _nearest(seeds.astype(float), pix)
        fg[rows[nearest != rows], cols[nearest != rows]] = False
    # Own pixels end at the first empty ring around the seed: foreground
    # beyond a gap belongs to something else (texture, another spot).
    ring = np.floor(np.hypot(du, dv)).astype(np.intp)  # (P,)
    rows, cols = np.nonzero(fg)
    counts = np.bincount(rows * (r + 2) + ring[cols], minlength=n * (r + 2)).reshape(n, r + 2)
    empty = counts[:, 1:] == 0
    first_gap = np.where(empty.any(axis=1), empty.argmax(axis=1) + 1, r + 2)
    fg &= ring[None, :] < first_gap[:, None]
    weight = np.where(fg, half[vi, ui].astype(float) - background[vi, ui], 0.0)
    weight = np.maximum(weight, 0.0)
    total = weight.sum(axis=1)
    safe = np.maximum(total, 1e-12)
    centre_half = np.where(
        (total > 0)[:, None],
        np.stack([(weight * u).sum(axis=1) / safe, (weight * v).sum(axis=1) / safe], axis=1),
        seeds[:, ::-1].astype(float),
    )
    # Extent from the own pixels' second moments (a stray pixel barely moves
    # it): a uniform disc of radius a has variance a²/4 along every axis, a
    # streak of half-length L about L²/3 along its length; 2·sqrt(λmax)
    # covers both. The half pixel's own size adds one full pixel.
    n_own = np.maximum(fg.sum(axis=1), 1)
    x = np.where(fg, u - centre_half[:, :1], 0.0)
    y = np.where(fg, v - centre_half[:, 1:], 0.0)
    sxx, syy, sxy = (x * x).sum(axis=1) / n_own, (y * y).sum(axis=1) / n_own, (x * y).sum(axis=1) / n_own
    lmax = (sxx + syy) / 2 + np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    extent = 2.0 * (2.0 * np.sqrt(lmax)) + 1.0
    radius = np.clip(extent + params.aperture_margin_px, 2.0, 2 * reach + params.aperture_margin_px)
    return radius, 2.0 * centre_half + 0.5


def _aperture(win: dict[str, np.ndarray], centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Soft-edged circular aperture weight in [0, 1], (S, P) float32, 0 at invalid pixels."""
    x, y = _offsets(win, centre)
    r = np.sqrt(x * x + y * y)
    return np.clip(radius[:, None].astype(np.float32) + np.float32(0.5) - r, 0.0, 1.0) * win["valid"]


def _subtract_background(
    win: dict[str, np.ndarray], centre: np.ndarray, radius: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray]:
    """Signal above a plane fitted to a ring around each aperture.

    The ring runs from ``radius + 1`` to ``radius + 1 + ring_width_px`` around
    ``centre``; foreground and invalid pixels are left out. With fewer than 12
    ring pixels the ring's median is used as a flat background instead.

    Returns
    -------
    signal : ndarray of shape (S, P)
        Background-subtracted grey levels (0 at invalid pixels).
    local_bg : ndarray of shape (S,)
        The background's value at the centre, grey levels.
    """
    x, y = _offsets(win, centre)
    r = np.sqrt(x * x + y * y)
    rad = radius[:, None].astype(np.float32)
    ring_all = (r > rad + 1.0) & (r <= rad + np.float32(1.0 + params.ring_width_px)) & win["valid"]
    ring = ring_all & ~win["fg"]
    rw = ring.astype(np.float32)
    basis = np.stack([rw, rw * x, rw * y], axis=1)  # (S, 3, P)
    design = np.stack([np.ones_like(x), x, y], axis=2)  # (S, P, 3)
    normal = (basis @ design).astype(float)  # (S, 3, 3)
    rhs = (basis @ win["value"][..., None]).astype(float)  # (S, 3, 1)
    coef = np.zeros((centre.shape[0], 3))
    det = np.linalg.det(normal)
    fit = (rw.sum(axis=1) >= 12) & (np.abs(det) > 1e-6)
    if fit.any():
        coef[fit] = np.linalg.solve(normal[fit], rhs[fit])[..., 0]
    for k in np.flatnonzero(~fit):  # rare: a blob crowded by others or by the mask
        ring_values = win["value"][k][ring_all[k]]
        coef[k, 0] = np.median(ring_values) if ring_values.size else np.median(win["value"][k])
    c = coef.astype(np.float32)
    plane = c[:, :1] + c[:, 1:2] * x + c[:, 2:3] * y
    signal = (win["value"] - plane) * win["valid"]
    return signal, coef[:, 0]


def _shape_figures(
    signal: np.ndarray, aperture: np.ndarray, win: dict[str, np.ndarray], centre: np.ndarray
) -> dict[str, np.ndarray]:
    """Flux, peak, half-maximum diameter and elongation per blob (each (S,))."""
    weight = signal * aperture
    flux = weight.sum(axis=1, dtype=float)
    inside = aperture > 0
    peak = np.where(inside, signal, -np.inf).max(axis=1)
    above = inside & (signal >= 0.5 * peak[:, None])
    diameter = 2.0 * np.sqrt(above.sum(axis=1) / np.pi)
    pos = np.clip(weight, 0.0, None)
    total = np.maximum(pos.sum(axis=1), 1e-12)
    x, y = _offsets(win, centre)
    sxx = (pos * x * x).sum(axis=1) / total
    syy = (pos * y * y).sum(axis=1) / total
    sxy = (pos * x * y).sum(axis=1) / total
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    lmax, lmin = tr / 2 + disc, np.maximum(tr / 2 - disc, 1e-12)
    elongation = np.sqrt(np.maximum(lmax, 1e-12) / lmin)
    return {"flux": flux, "peak": peak, "diameter": diameter, "elongation": elongation}


def _gaussian_refine(
    signal: np.ndarray,
    aperture: np.ndarray,
    win: dict[str, np.ndarray],
    centre: np.ndarray,
    radius: np.ndarray,
    iterations: int = 8,
) -> np.ndarray:
    """Fit ``A exp(-((u-u0)² + (v-v0)²) / (2 s²))`` per blob by batched Gauss–Newton.

    Starts from the aperture centroid; a fit that diverges (moves further than
    the aperture radius, or gives a non-positive amplitude or width) keeps the
    centroid.

    Returns
    -------
    ndarray of shape (S, 2)
        Refined ``(u, v)``, pixels.
    """
    wts = (aperture > 0).astype(float)
    signal = signal.astype(float)
    u = win["base"][:, :1] + win["du"][None, :].astype(float)
    v = win["base"][:, 1:] + win["dv"][None, :].astype(float)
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
