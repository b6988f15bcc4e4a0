"""The whole-image steps of blob detection: half frames, background, noise and foreground.

Detection runs on the frame halved in each direction (2 × 2 pixel means,
``cv2.resize`` ``INTER_AREA``): a quarter of the pixels, and a 2 × 2 mean
is a matched filter for blobs a few pixels across. Per frame of a batch:

1. Background: the half frame averaged over cells of ``background_cell_px``
   full pixels, median-filtered over ``background_cells`` × ``background_cells``
   cells (a blob, smaller than the cell block, does not raise it) and
   interpolated back.
2. Noise: robust standard deviation (:data:`solver.robust.MAD_TO_SIGMA` ×
   median absolute deviation) of frame minus background on a sparse pixel
   grid, unmasked pixels only — of the full frame (σ, used for every test)
   and of the half frame (for the threshold).
3. Foreground: half-frame pixels more than ``threshold_sigma`` half-frame σ
   above background.

:func:`_foreground` runs the three on a batch and returns
:class:`_HalfFrames`, the stacks the later steps read. A frame's results
depend on that frame (and the shared mask) only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from solver.robust import MAD_TO_SIGMA

from .params import BlobParams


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


def _foreground(
    frames: list[np.ndarray], mask: np.ndarray | None, params: BlobParams
) -> tuple[_HalfFrames, np.ndarray]:
    """The whole-image steps of a batch: half frames, their foreground, thresholds and noise.

    Parameters
    ----------
    frames : list of B ndarrays of shape (H, W), uint8
        The frames, one shape, C-contiguous.
    mask : ndarray of shape (H, W), bool, or None
        True where pixels are to be ignored, in every frame.
    params : BlobParams
        Detection options.

    Returns
    -------
    halves : _HalfFrames
        The half frames, their excess over background at foreground pixels,
        each frame's threshold and the half-frame mask.
    sigma : ndarray of shape (B,)
        Each frame's full-resolution noise σ, grey levels.
    """
    half, above, background = _halve_frames(frames, params)
    half_ignore = _halve_mask(mask)
    sigma, sigma_half = _noise_sigma(_noise_samples(frames, half, background, mask, half_ignore), params)
    level = np.ceil(params.threshold_sigma * sigma_half)
    _keep_foreground(above, half_ignore, level)
    return _HalfFrames(half, above, level, half_ignore), sigma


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
