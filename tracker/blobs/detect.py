"""The public entry points :func:`detect_blobs` and :func:`detect_blobs_batch`.

They check their input, then run the steps in order: background, noise and
foreground (:mod:`tracker.blobs.background`), seeds
(:mod:`tracker.blobs.seeds`), measurement (:mod:`tracker.blobs.measure`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tracker.errors import InputError

from .background import _foreground
from .measure import Blobs, _measure
from .params import BlobParams
from .seeds import _candidates

__all__ = ["detect_blobs", "detect_blobs_batch"]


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
    halves, sigma = _foreground(frames, mask, params)
    frame, seeds, seed_value = _candidates(halves.half, halves.above, sigma, params)
    if seeds.shape[0] == 0:
        return [_empty(s) for s in sigma]
    return _measure(frames, halves, mask, frame, seeds, seed_value, sigma, params)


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
