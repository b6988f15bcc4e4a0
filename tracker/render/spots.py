"""Soft round spots (targets, beads, reflections) drawn at sub-pixel positions.

Pixel convention (SPEC §2): ``u`` to the right, ``v`` down, the centre of the
top-left pixel at ``(0, 0)``; pixel ``(row, col)`` covers
``u in [col - 0.5, col + 0.5)``, ``v in [row - 0.5, row + 0.5)``.

A spot is a *soft disc*: a uniformly bright disc of diameter ``D`` blurred by
a Gaussian edge of standard deviation ``edge_sigma_px`` (lens blur). Its
radial profile is ``peak * 0.5 * erfc((r - D/2) / (sqrt(2) * edge_sigma_px))``,
so ``D`` is the full width at half maximum and ``peak`` is the level at the
centre of a still spot (for ``D`` well above the edge width). The alternative
``profile="gaussian"`` is a Gaussian of the same full width at half maximum.
Each pixel receives the mean of the profile over a regular ``supersample``
× ``supersample`` grid inside it, i.e. an approximation of the integral of the
light falling on it.

Motion blur: with ``centers`` of shape ``(N, S, 2)`` the ``S`` positions are
samples across the exposure (equally spaced in time) and the spot image is the
mean of the ``S`` still images. The *truth centroid* of such a blurred spot is
the mean of its ``S`` sample positions (the centroid of the continuous image),
which is what the renderer's ground truth stores.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.special import erfc

from tracker.errors import InputError

__all__ = ["draw_spots", "spot_window_radius"]

log = logging.getLogger(__name__)

#: Largest number of float elements evaluated at once (bounds peak memory).
_CHUNK_ELEMENTS = 4_000_000


def spot_window_radius(diameter_px: float, edge_sigma_px: float, profile: str = "disc") -> int:
    """Half-size in pixels of the square window that holds a spot's light.

    Parameters
    ----------
    diameter_px : float
        Full width at half maximum of the spot, px.
    edge_sigma_px : float
        Edge blur standard deviation, px (``profile="disc"`` only).
    profile : {"disc", "gaussian"}
        Spot profile.

    Returns
    -------
    int
        Window half-size ``h``: the window is ``2h + 1`` pixels wide.
        Beyond it the profile is below 1e-4 of its peak.
    """
    if profile == "gaussian":
        sigma = diameter_px / (2.0 * np.sqrt(2.0 * np.log(2.0)))
        return int(np.ceil(4.3 * sigma + 1.0))
    return int(np.ceil(diameter_px / 2.0 + 4.0 * edge_sigma_px + 1.0))


def _profile(r: np.ndarray, radius: np.ndarray, edge_sigma_px: float, profile: str) -> np.ndarray:
    """Unit-peak radial profile at distances ``r`` px (broadcasting with ``radius``)."""
    if profile == "gaussian":
        sigma = radius / np.sqrt(2.0 * np.log(2.0))
        return np.exp(-0.5 * (r / sigma) ** 2)
    return 0.5 * erfc((r - radius) * np.float32(1.0 / (np.sqrt(2.0) * edge_sigma_px)))


def _as_per_spot(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InputError(f"draw_spots: {name} has shape {arr.shape}, expected a scalar or ({n},); pass one value per spot")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"draw_spots: {name} contains non-finite values; pass finite values per spot")
    return arr


def draw_spots(
    image: np.ndarray,
    centers: np.ndarray,
    diameter_px,
    peak,
    *,
    profile: str = "disc",
    edge_sigma_px: float = 0.6,
    supersample: int = 4,
) -> None:
    """Add soft round spots to ``image`` in place at exact sub-pixel positions.

    Parameters
    ----------
    image : ndarray of shape (H, W), float32 or float64
        Image to draw into (grey levels); modified in place. Spots add to it.
    centers : ndarray of shape (N, 2) or (N, S, 2)
        Spot centres ``(u, v)`` in px (SPEC §2 convention). With shape
        ``(N, S, 2)`` the ``S`` rows are positions sampled evenly across the
        exposure; the drawn spot is their mean (motion blur) and its true
        centroid is ``centers.mean(axis=1)``. Spots with a non-finite centre
        are not drawn. Spots partly outside the image are clipped.
    diameter_px : float or ndarray of shape (N,)
        Full width at half maximum of each still spot, px (> 0).
    peak : float or ndarray of shape (N,)
        Grey level added at the centre of a still spot.
    profile : {"disc", "gaussian"}, optional
        Soft disc (flat top, erf edge) or Gaussian. Default "disc".
    edge_sigma_px : float, optional
        Standard deviation of the disc's edge blur, px. Default 0.6.
    supersample : int, optional
        Sub-samples per pixel side for the pixel-area average. Default 4.

    Raises
    ------
    InputError
        On wrong shapes, non-positive diameters or an unknown profile.

    Notes
    -----
    The work is vectorised over all spots, samples and window pixels at once
    (chunked over spots to bound memory); overlapping spots add.
    """
    if profile not in ("disc", "gaussian"):
        raise InputError(f"draw_spots: unknown profile {profile!r}; use 'disc' or 'gaussian'")
    if image.ndim != 2 or not np.issubdtype(image.dtype, np.floating):
        raise InputError(f"draw_spots: image must be a float (H, W) array, got {image.dtype} {image.shape}; convert with astype(np.float32)")
    pts = np.asarray(centers, dtype=np.float64)
    if pts.ndim == 2:
        pts = pts[:, None, :]
    if pts.ndim != 3 or pts.shape[-1] != 2:
        raise InputError(f"draw_spots: centers has shape {np.shape(centers)}, expected (N, 2) or (N, S, 2) px")
    n_spots, n_samples = pts.shape[0], pts.shape[1]
    if n_spots == 0 or n_samples == 0:
        return
    diameters = _as_per_spot(diameter_px, n_spots, "diameter_px")
    peaks = _as_per_spot(peak, n_spots, "peak")
    if np.any(diameters <= 0):
        raise InputError("draw_spots: diameter_px must be > 0 px for every spot")
    if edge_sigma_px <= 0 or supersample < 1:
        raise InputError("draw_spots: edge_sigma_px must be > 0 px and supersample >= 1")

    finite = np.all(np.isfinite(pts), axis=(1, 2))
    pts, diameters, peaks = pts[finite], diameters[finite], peaks[finite]
    height, width = image.shape
    lo = pts.min(axis=1)
    hi = pts.max(axis=1)
    reach = spot_window_radius(diameters.max(), edge_sigma_px, profile)
    inside = (hi[:, 0] + reach >= -0.5) & (lo[:, 0] - reach <= width - 0.5) & (hi[:, 1] + reach >= -0.5) & (lo[:, 1] - reach <= height - 0.5)
    pts, diameters, peaks, lo, hi = pts[inside], diameters[inside], peaks[inside], lo[inside], hi[inside]
    if len(pts) == 0:
        return

    # One common window size (the largest needed) keeps the arrays rectangular.
    extent = np.max(hi - lo, axis=0)
    half = reach
    size_u = int(np.ceil(extent[0])) + 2 * half + 1
    size_v = int(np.ceil(extent[1])) + 2 * half + 1
    origin = np.floor(lo + 0.5).astype(np.int64) - half  # (N, 2) top-left pixel (col, row)
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5  # (s,) offsets inside a pixel
    # Window-relative coordinates are small, so float32 keeps ~1e-5 px precision.
    grid_u = (np.arange(size_u)[:, None] + sub[None, :]).ravel().astype(np.float32)  # (Ku*s,)
    grid_v = (np.arange(size_v)[:, None] + sub[None, :]).ravel().astype(np.float32)  # (Kv*s,)

    per_spot = n_samples * grid_u.size * grid_v.size
    chunk = max(1, _CHUNK_ELEMENTS // per_spot)
    cols_rel, rows_rel = np.meshgrid(np.arange(size_u), np.arange(size_v))  # (Kv, Ku)
    for start in range(0, len(pts), chunk):
        sl = slice(start, start + chunk)
        rel = (pts[sl] - origin[sl][:, None, :]).astype(np.float32)  # (n, S, 2) relative to window origin
        du = grid_u[None, None, :] - rel[:, :, 0, None]  # (n, S, Ku*s)
        dv = grid_v[None, None, :] - rel[:, :, 1, None]  # (n, S, Kv*s)
        r = np.sqrt(dv[:, :, :, None] ** 2 + du[:, :, None, :] ** 2)  # (n, S, Kv*s, Ku*s)
        radius = (diameters[sl] / 2.0).astype(np.float32)[:, None, None, None]
        values = _profile(r, radius, edge_sigma_px, profile)
        n = values.shape[0]
        values = values.reshape(n, n_samples, size_v, supersample, size_u, supersample).mean(axis=(1, 3, 5))
        values *= peaks[sl][:, None, None]  # (n, Kv, Ku)
        rows = origin[sl][:, 1, None, None] + rows_rel[None]
        cols = origin[sl][:, 0, None, None] + cols_rel[None]
        keep = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
        np.add.at(image, (rows[keep], cols[keep]), values[keep].astype(image.dtype))
