"""Subpixel position and shape of blobs in a batch of background-subtracted windows.

The background-subtracted, intensity-weighted centroid inside a soft-edged
circular aperture (:func:`_aperture`) centred on the current estimate is
iterated to its fixed point (:func:`_iterate_centroid`): with the aperture
centred to subpixel precision, a residual uniform background does not bias
it. Optionally a circular Gaussian is fitted from there
(:func:`_gaussian_refine`). :func:`_shape_figures` gives flux, peak,
half-maximum diameter and elongation.
"""

from __future__ import annotations

import cv2
import numpy as np

from .windows import _Windows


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
