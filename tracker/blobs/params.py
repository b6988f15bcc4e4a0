"""The options of blob detection, :class:`BlobParams`, checked on construction.

Every option is a positive finite number except ``refine`` (``"centroid"`` or
``"gaussian"``), ``follow_steps`` (a bool) and ``centroid_floor_sigma``
(which may be 0); a bad value raises :class:`~tracker.errors.ConfigError`
naming the field and what to give instead.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from tracker.errors import ConfigError

__all__ = ["BlobParams"]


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
    follow_steps : bool
        Measure blobs next to something larger than a blob against their
        window's line-segment opening (:mod:`tracker.blobs.busy`); False
        measures every blob against its ring plane.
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
    follow_steps: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "follow_steps":
                if not isinstance(value, bool):
                    raise ConfigError(f"BlobParams.follow_steps is {value!r}; give True or False.")
                continue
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
