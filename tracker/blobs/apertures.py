"""Each seed's aperture: its own foreground pixels, their extent and centroid.

A foreground pixel near a seed belongs to the seed it is nearest to, out to
the first empty ring around it; the own pixels' second moments give the
aperture radius and their centroid the start of the aperture centroid
(:func:`_aperture_radius`). Seeds whose own pixels run into something
larger than a blob are busy (:func:`_apertures`): their own pixels come
from the half frame's local top-hat instead (:func:`_busy_apertures`,
:mod:`tracker.blobs.busy`). Close pairs keep to their own side of the
midline (:func:`_part_close_pairs`).
"""

from __future__ import annotations

import functools

import numpy as np

from .background import _HalfFrames
from .busy import open_windows
from .pairs import _pairs_within
from .params import BlobParams
from .windows import _clamp, _moment_basis, _product


def _apertures(
    halves: _HalfFrames, frame: np.ndarray, seeds: np.ndarray, params: BlobParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every seed's aperture radius (S,) and start centre (S, 2), full px, and the busy seeds (indices).

    Busy seeds are next to something larger than a blob (bare skin by a
    marker on a dark shoe, a poster's edge): their own pixels run into it
    (:func:`_own_extent`'s ``unbounded``), or they share its pixels with a
    seed whose own pixels do. Their apertures come from the local top-hat
    instead (:func:`_busy_apertures`), and they are measured against the
    local grey opening (:mod:`tracker.blobs.busy`).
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
        blob, or next to it (see :mod:`tracker.blobs.busy`).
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
