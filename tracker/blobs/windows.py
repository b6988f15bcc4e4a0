"""Batches of small square windows and their sums, the arithmetic of the measurement.

:class:`_Windows` gathers one full-resolution window per blob into an
(N, K, K) batch; every sum over a window (ring normal equations, centroid,
second moments) is one matrix product with a fixed table of monomials
(:func:`_moment_basis`), in float64 row blocks (:func:`_product`), so a
window's sums do not depend on the other windows of the batch nor on its
size.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from itertools import pairwise

import numpy as np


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


def _clamp(a: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray) -> np.ndarray:
    """``a`` limited to ``[lo, hi]`` (``np.clip`` without its per-call overhead, which is large here)."""
    return np.minimum(np.maximum(a, lo), hi)
