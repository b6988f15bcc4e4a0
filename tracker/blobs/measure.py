"""The measurement of all seeds of a batch at full resolution, and its result :class:`Blobs`.

Per seed, in a full-resolution window: the local background is a plane
fitted to a ring outside the aperture (other foreground pixels excluded),
or for busy seeds — next to something larger than a blob, or where the
ring shows that the background steps (:func:`_ring_steps`) — the window's
largest line-segment grey opening (:mod:`tracker.blobs.busy`); then the
aperture centroid and shape figures (:mod:`tracker.blobs.centroid`). Seeds
that converged onto one blob are merged; size, shape and contrast tests
reject the rest (:func:`_accept`). Everything runs once for all seeds of
all frames; whatever compares blobs keeps to one frame, so each frame's
result is what it gives alone.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from .apertures import _apertures, _busy_apertures, _part_close_pairs
from .background import _HalfFrames
from .busy import open_windows
from .centroid import _aperture, _gaussian_refine, _iterate_centroid, _shape_figures
from .pairs import _near_another, _thin
from .params import BlobParams
from .windows import _Windows

__all__ = ["Blobs"]

log = logging.getLogger(__name__)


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


#: A blob is measured against its window's grey opening (tracker.blobs.busy)
#: when more than this fraction of its background ring is foreground.
_BUSY_RING_FOREGROUND = 0.15

#: ... or when its ring's mean residual from the ring plane differs between
#: directions (:func:`_ring_steps`) by more than this many noise σ: the
#: background steps under the blob (a pom-pom on a dark shoe by bare skin,
#: a bright line beside it), which a plane cannot follow. On a plane
#: background the sectors' means differ by a few σ / √(pixels per sector).
_BUSY_RING_STEP_SIGMA = 8.0

#: Sectors of the ring by direction, and the fewest usable pixels a sector needs to be compared.
_RING_SECTORS = 12
_MIN_SECTOR_PIXELS = 2

_FIGURES = ("uv", "diameter", "peak", "elongation", "flux", "contrast")  # the per-blob fields of Blobs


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
    # to a ring; those whose ring is partly foreground or steps, with no other
    # blob near (a blob next to a bright region its own pixels did not run
    # into, or on a background a plane cannot follow), join the busy ones,
    # measured against the local grey opening.
    plain = np.setdiff1d(np.arange(seeds.shape[0]), busy, assume_unique=True)
    measured = _measure_windows(
        frames, halves.above, mask, frame[plain], centre[plain], radius[plain], seed_value[plain], sigma, params,
        False,
    )
    crowded = (measured.pop("ring_foreground") > _BUSY_RING_FOREGROUND) | measured.pop("ring_step")
    crowded &= params.follow_steps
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
    grey opening (:mod:`tracker.blobs.busy`, for blobs next to a step).

    Returns
    -------
    dict of str to ndarray
        ``uv`` (N, 2) and ``flux``, ``peak``, ``diameter``, ``elongation``,
        ``contrast`` (N,) each; without ``opened`` also ``ring_foreground``
        (N,), the fraction of the ring left out as foreground.
    """
    if frame.size == 0:
        empty = {name: np.zeros((0, 2) if name == "uv" else 0) for name in _FIGURES}
        return empty if opened else {**empty, "ring_foreground": np.zeros(0), "ring_step": np.zeros(0, bool)}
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
        signal, local_bg, ring_foreground, ring = _subtract_background(win, start_distance, centre, radius, params)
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
        measured["ring_step"] = _ring_steps(win, signal, ring, centre, seed_sigma)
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


def _subtract_background(
    win: _Windows, distance: np.ndarray, centre: np.ndarray, radius: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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
    ring : ndarray of shape (N, K, K), float32
        1 at the ring pixels the plane was fitted to, else 0.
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
    return signal, coef[:, 0] + coef[:, 1] * shift[:, 0] + coef[:, 2] * shift[:, 1], foreground, ring


def _ring_steps(
    win: _Windows, signal: np.ndarray, ring: np.ndarray, centre: np.ndarray, sigma: np.ndarray
) -> np.ndarray:
    """Whether the background steps across each blob's ring, (N,) bool.

    ``signal`` (N, K, K) is the grey level above the ring plane and ``ring``
    (N, K, K) 1 at the ring pixels the plane was fitted to, around ``centre``
    (N, 2) px; ``sigma`` (N,) the noise σ. The ring is cut into
    :data:`_RING_SECTORS` sectors by direction from the window's centre
    pixel; a plane leaves every sector's mean residual near 0, a step or a
    line through the ring does not. True when the largest and smallest of
    the sector means (of those with :data:`_MIN_SECTOR_PIXELS` pixels or
    more, at least half the sectors) differ by more than
    :data:`_BUSY_RING_STEP_SIGMA` σ. Only rings whose residual's RMS exceeds
    1.5 σ (noise alone: σ) are cut into sectors: a step of that spread
    raises the RMS above it, and most rings are spared the sums.
    """
    n = signal.shape[0]
    stepped = np.zeros(n, bool)
    count = ring.reshape(n, -1).sum(axis=1)
    square = (ring * signal * signal).reshape(n, -1).sum(axis=1)
    rough = np.flatnonzero(square > (1.5 * sigma) ** 2 * np.maximum(count, 1))
    if rough.size == 0:
        return stepped
    sector = _sectors(win.offset.size // 2)
    index = (np.arange(rough.size)[:, None] * _RING_SECTORS + sector.ravel()).ravel()
    bins = rough.size * _RING_SECTORS
    weight = ring[rough].ravel()
    count = np.bincount(index, weight, minlength=bins).reshape(-1, _RING_SECTORS)
    total = np.bincount(index, weight * signal[rough].ravel(), minlength=bins).reshape(-1, _RING_SECTORS)
    usable = count >= _MIN_SECTOR_PIXELS
    mean = total / np.maximum(count, 1)
    spread = np.where(usable, mean, -np.inf).max(axis=1) - np.where(usable, mean, np.inf).min(axis=1)
    stepped[rough] = (usable.sum(axis=1) >= _RING_SECTORS // 2) & (spread > _BUSY_RING_STEP_SIGMA * sigma[rough])
    return stepped


@functools.lru_cache(maxsize=64)
def _sectors(s: int) -> np.ndarray:
    """The ring sector (0 … _RING_SECTORS − 1) of every pixel of a window of half side ``s``, (K, K), cached."""
    offset = np.arange(-s, s + 1, dtype=float)
    angle = np.arctan2(offset[:, None], offset[None, :]) + np.pi  # rows are v
    sector = np.minimum((angle * (_RING_SECTORS / (2 * np.pi))).astype(np.int64), _RING_SECTORS - 1)
    sector.flags.writeable = False
    return sector


def _own_square(win: _Windows, k: int, radius: float, params: BlobParams) -> np.ndarray:
    """Grey levels of the central square of window ``k`` that a blob of ``radius`` px alone needs, (L, L).

    The blob's own window, not the batch's (sized by its largest blob), so
    that the fallback background does not depend on the other blobs.
    """
    s = (win.offset.size - 1) // 2
    own = min(s, _half_side(radius, params))
    return win.value[k, s - own : s + own + 1, s - own : s + own + 1]


def _half_side(radius: float, params: BlobParams) -> int:
    """Half side, px, of a window holding an aperture of ``radius`` px, its ring and the centroid's walk."""
    return int(np.ceil(radius + 1.0 + params.ring_width_px + 2.5))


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
