"""Bright-blob detection with subpixel centroids: targets and calibration beads.

:func:`detect_blobs` finds the small bright blobs of one grey frame;
:func:`detect_blobs_batch` does the same for several frames of one camera in
one call, each frame's result the same as alone, at a lower cost per frame.
Options are a :class:`BlobParams`, results a :class:`Blobs` per frame.
Pixel convention (SPEC §2): ``u`` to the right, ``v`` down, the centre of
the top-left pixel at ``(0, 0)``.

The steps, one module each, in the order they run:

- :mod:`~tracker.blobs.background` — half frames, background, noise σ, foreground;
- :mod:`~tracker.blobs.seeds` — the foreground's local maxima that can be blobs;
- :mod:`~tracker.blobs.apertures` — each seed's own pixels: aperture radius and start;
- :mod:`~tracker.blobs.measure` — local background, centroid (:mod:`~tracker.blobs.centroid`),
  merging and tests; busy seeds against :mod:`~tracker.blobs.busy`'s openings;
- :mod:`~tracker.blobs.detect` — the entry points running them.

:mod:`~tracker.blobs.windows` and :mod:`~tracker.blobs.pairs` hold the
batched window sums and the close-pair search the steps share. Figures and
how they are measured: ``docs/blobs.md``.
"""

from .params import BlobParams

# The detection (tracker.blobs.detect: detect_blobs, detect_blobs_batch) and
# its result (tracker.blobs.measure: Blobs) are imported from their modules,
# not with the package: they bring scipy.spatial, which a run that decodes
# nothing (every scan cached) never needs.
__all__ = ["BlobParams"]
