"""Where a camera sees the timing-light panel, and which of its pixels are the panel.

Owns :class:`PanelLocation` (lamp centres, radius, corners and the
board-to-image homography of one camera's view, with the pixel indices that
sample each lamp), :func:`find_panel` (once per video, from one frame) and
:func:`panel_mask` (the pixels blob detection ignores).

Orientation: the panel's long axis holds the digits. Row 0 is taken as the
end of the long axis nearer the top of the image, and the board as seen from
its front (not in a mirror); a panel mounted upside down needs the corners
override (:meth:`PanelLocation.from_corners`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tracker.errors import InputError, TimingError
from tracker.lights.rolling import LampRows
from tracker.lights.lattice import TOPHAT_SIZE, disc_candidates, full_grid, grow_lattice, orient_grid
from tracker.lights.layout import (
    BOARD_HEIGHT,
    BOARD_WIDTH,
    LAMP_PITCH,
    LAMP_RADIUS,
    N_COLUMNS,
    N_ROWS,
    apply_homography,
    board_corners,
    board_to_image,
    lamp_centres_board,
)

__all__ = ["PanelLocation", "find_panel", "panel_mask"]

logger = logging.getLogger(__name__)

_SAMPLE_RADIUS = 0.6
"""Fraction of the lamp radius sampled: the inner disc, clear of the anti-aliased rim."""
_MAX_SAMPLES = 48
"""Most pixels averaged per lamp and frame (noise falls as 1/√n; cost as n)."""
_PYRAMID_LEVELS = 4
"""Pyramid levels searched for lamps, coarse first (lamp radius ~2 px and up)."""


@dataclass(frozen=True)
class PanelLocation:
    """Where the panel is in a camera's image.

    Attributes
    ----------
    centres : ndarray of shape (10, 4, 2)
        Lamp centres ``(u, v)`` in pixels, ``[digit, column]``, columns
        seconds, tenths, hundredths, thousandths.
    radius : float
        Mean lamp radius in pixels.
    corners : ndarray of shape (4, 2)
        The board's top-left, top-right, bottom-right, bottom-left corners, px.
    homography : ndarray of shape (3, 3)
        Board units (mm, :mod:`tracker.lights.layout`) to pixels.
    residual_px : float
        RMS distance of the detected lamp centroids from the fitted lattice, px
        (0 for a panel given by its corners).
    """

    centres: np.ndarray
    radius: float
    corners: np.ndarray
    homography: np.ndarray
    residual_px: float = 0.0
    _samplers: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_homography(cls, homography: np.ndarray, residual_px: float = 0.0) -> "PanelLocation":
        """The panel seen through a homography from board units to pixels.

        Parameters
        ----------
        homography : ndarray of shape (3, 3)
            Board units to pixels.
        residual_px : float
            Fit residual to record, pixels.

        Returns
        -------
        PanelLocation
        """
        homography = np.asarray(homography, dtype=float)
        centres_board = lamp_centres_board()
        centres = apply_homography(homography, centres_board)
        # Local scale (px per board unit) at each lamp from the Jacobian.
        step = 1e-3 * LAMP_PITCH
        du = apply_homography(homography, centres_board + [step, 0.0]) - centres
        dv = apply_homography(homography, centres_board + [0.0, step]) - centres
        area = np.abs(du[..., 0] * dv[..., 1] - du[..., 1] * dv[..., 0]) / step**2
        radius = float(LAMP_RADIUS * np.sqrt(area).mean())
        corners = apply_homography(homography, board_corners())
        return cls(centres, radius, corners, homography, float(residual_px))

    @classmethod
    def from_corners(cls, corners) -> "PanelLocation":
        """The documented override: the panel given by its four image corners.

        Parameters
        ----------
        corners : array_like of shape (4, 2)
            The board's top-left, top-right, bottom-right and bottom-left
            corners in the image, pixels (top = the digit-0 end, left = the
            seconds column).

        Returns
        -------
        PanelLocation

        Raises
        ------
        InputError
            If the corners are not a finite (4, 2) array or are degenerate.
        """
        return cls.from_homography(board_to_image(corners))

    def sampler(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel indices that sample each lamp's inner disc, for an image shape.

        Parameters
        ----------
        shape : tuple (H, W)
            Image shape.

        Returns
        -------
        flat_index : ndarray of shape (M,) int
            Row-major pixel indices into an ``(H, W)`` image.
        lamp : ndarray of shape (M,) int
            Lamp ``digit * 4 + column`` each index samples.
        count : ndarray of shape (40,)
            Pixels per lamp (at least 1).

        Raises
        ------
        TimingError
            If a lamp lies outside the image.
        """
        key = tuple(int(s) for s in shape[:2])
        if key not in self._samplers:
            self._samplers[key] = _build_sampler(self, key)
        return self._samplers[key]

    def lamp_rows(self, shape: tuple[int, int]) -> LampRows:
        """The lamps' rows in an image of ``shape`` (H, W), for a rolling shutter's row times.

        Returns
        -------
        LampRows
            Each lamp's mean sampled pixel row, px (a lamp's sampled level is
            the mean over those pixels, so over their rows' times), and ``H``.
        """
        return LampRows(_lamp_rows(self, shape), int(shape[0]))


def _lamp_rows(panel: PanelLocation, shape: tuple[int, int]) -> np.ndarray:
    """Mean image row (10, 4) of the pixels that sample each lamp, px."""
    flat_index, lamp, count = panel.sampler(shape)
    rows = (flat_index // int(shape[1])).astype(float)
    return (np.bincount(lamp, weights=rows, minlength=count.size) / count).reshape(N_ROWS, N_COLUMNS)


def _build_sampler(panel: PanelLocation, shape: tuple[int, int]):
    """Pixel indices inside each lamp's inner disc (see :meth:`PanelLocation.sampler`)."""
    height, width = shape
    centres = panel.centres.reshape(-1, 2)
    if (
        centres[:, 0].min() < 0
        or centres[:, 1].min() < 0
        or centres[:, 0].max() > width - 1
        or centres[:, 1].max() > height - 1
    ):
        raise TimingError(
            f"timing-light panel at corners {np.round(panel.corners, 1).tolist()} lies outside "
            f"the {width}x{height} image; give the panel corners of this camera's view"
        )
    reach = int(np.ceil(panel.radius * 1.5)) + 1
    offsets = np.arange(-reach, reach + 1)
    du, dv = np.meshgrid(offsets, offsets)
    base = np.rint(centres).astype(int)  # (40, 2)
    u = np.clip(base[:, 0, None] + du.ravel()[None, :], 0, width - 1)  # (40, P)
    v = np.clip(base[:, 1, None] + dv.ravel()[None, :], 0, height - 1)
    inverse = np.linalg.inv(panel.homography)
    board = apply_homography(inverse, np.stack([u, v], axis=-1).astype(float))  # (40, P, 2)
    own = lamp_centres_board().reshape(-1, 2)
    dist2 = ((board - own[:, None, :]) ** 2).sum(axis=-1)
    inside = dist2 < (_SAMPLE_RADIUS * LAMP_RADIUS) ** 2
    # A lamp too small to hold a pixel centre in its inner disc: its nearest pixel.
    nearest = np.argmin(dist2, axis=1)
    inside[np.arange(len(own)), nearest] = True
    # A large lamp: an even subset of at most _MAX_SAMPLES of its pixels.
    step = np.ceil(inside.sum(axis=1) / _MAX_SAMPLES).astype(int)[:, None]
    rank = np.cumsum(inside, axis=1) - 1
    inside &= rank % step == 0
    lamp = np.nonzero(inside)[0]
    flat_index = (v * width + u)[inside]
    count = np.bincount(lamp, minlength=len(own)).astype(float)
    return flat_index, lamp, count


def find_panel(grey: np.ndarray, *, min_contrast: float = 15.0) -> PanelLocation:
    """Find the timing-light panel: the 4 x 10 lattice of discs, in perspective.

    Disc candidates are compact connected regions of the white top-hat of a
    smoothed image pyramid (so lamps of any size from a few pixels across are
    seen, dim unlit ones included, and large bright areas are not). From each
    candidate a lattice is grown: its nearest neighbour and the nearest one in
    another direction give a first basis (kept only if the parallelogram
    closes and each axis has a third lamp — most stray spots stop there),
    and lattice points are added one
    ring at a time where a candidate lies within 0.3 pitch of the position
    predicted by the homography fitted so far. A lattice that contains exactly
    one fully filled 4 x 10 window is the panel; the board-to-image homography
    is then fitted to its 40 centroids. Other bright spots (beads, targets,
    reflections) do not fall on the lattice and are ignored.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
        Grey frame, 0–255 scale (the first frame of a video will do).
    min_contrast : float
        Least grey-level excess of an unlit lamp over the board around it.

    Returns
    -------
    PanelLocation

    Raises
    ------
    TimingError
        If no full 4 x 10 grid is found (the message says what was found), or
        two panels are.
    """
    if grey.ndim != 2:
        raise InputError(f"find_panel needs a grey (H, W) frame, got shape {grey.shape}")
    image = grey.astype(np.float32)
    best_partial = 0
    n_spots = 0
    # Coarse levels first: they hold few candidates, so a panel of lamps a few
    # pixels across or more is found fast; the fine levels only when needed.
    for level in reversed(range(_PYRAMID_LEVELS)):
        if min(image.shape) >> level < 2 * TOPHAT_SIZE:
            continue
        uv = disc_candidates(image, level, min_contrast)
        n_spots = max(n_spots, len(uv))
        if len(uv) < N_ROWS * N_COLUMNS:
            continue
        panels, largest = _panels_among(uv, image)
        best_partial = max(best_partial, largest)
        if len(panels) > 1:
            raise TimingError(
                f"found {len(panels)} timing-light panels at "
                f"{[np.round(p.centres[0, 0], 1).tolist() for p in panels]} (top-left lamp, px); "
                "give this camera's panel corners to choose one"
            )
        if panels:
            panel = panels[0]
            logger.debug(
                "timing-light panel found: lamp radius %.1f px, lattice residual %.2f px",
                panel.radius,
                panel.residual_px,
            )
            return panel
    raise TimingError(
        f"no 4 x 10 timing-light lamp grid in the frame ({n_spots} disc-like spots, largest "
        f"lattice {best_partial} lamps); check the panel is in view, or give its corners "
        "(PanelLocation.from_corners)"
    )


def _panels_among(uv: np.ndarray, image: np.ndarray) -> tuple[list[PanelLocation], int]:
    """Every panel whose lattice grows from the candidates of one pyramid level.

    Parameters
    ----------
    uv : ndarray of shape (N, 2)
        Disc candidates, full-resolution pixels.
    image : ndarray of shape (H, W), float32
        The grey frame (for refining the lamp centres).

    Returns
    -------
    panels : list of PanelLocation
        One per distinct full 4 x 10 lattice.
    largest : int
        Lamps in the largest lattice grown (for the message when none is full).
    """
    tree = cKDTree(uv)
    used: set[int] = set()
    panels = []
    largest = 0
    for seed in range(len(uv)):
        if seed in used:
            continue
        members = grow_lattice(seed, uv, tree)
        if members is None:
            continue
        largest = max(largest, len(members))
        grid = full_grid(members)
        if grid is None:
            continue
        if used & set(grid.ravel().tolist()):
            continue  # the same panel again, grown from another seed
        grid = orient_grid(grid, uv)
        used |= set(members.values())
        panels.append(_fit_panel(grid, uv, image))
    return panels, largest


def _refine_centres(grey: np.ndarray, centres: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Lamp centres (N, 2) refined to the centroid of each lamp's light.

    Within a disc of 0.45 pitch around each estimate (clear of the
    neighbours, which are one pitch away and one third of a pitch in radius),
    the weight of a pixel is its excess over the window's 20th percentile
    (the board); the centre becomes the weighted centroid.
    """
    height, width = grey.shape
    reach = int(np.ceil(0.45 * pitch.max())) + 1
    offsets = np.arange(-reach, reach + 1)
    du, dv = [o.ravel() for o in np.meshgrid(offsets, offsets)]
    base = np.rint(centres).astype(int)
    u = base[:, 0, None] + du[None, :]
    v = base[:, 1, None] + dv[None, :]
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    values = grey[np.clip(v, 0, height - 1), np.clip(u, 0, width - 1)].astype(float)
    dist2 = (u - centres[:, 0, None]) ** 2 + (v - centres[:, 1, None]) ** 2
    window = inside & (dist2 <= (0.45 * pitch[:, None]) ** 2)
    masked = np.where(window, values, np.nan)
    board = np.nanpercentile(masked, 20, axis=1)
    weight = np.where(window, np.maximum(values - board[:, None], 0.0), 0.0)
    total = weight.sum(axis=1)
    ok = total > 0
    refined = centres.copy()
    refined[ok, 0] = (weight * u).sum(axis=1)[ok] / total[ok]
    refined[ok, 1] = (weight * v).sum(axis=1)[ok] / total[ok]
    return refined


def _fit_panel(grid: np.ndarray, uv: np.ndarray, grey: np.ndarray) -> PanelLocation:
    """Fit the board-to-image homography to a (10, 4) grid of candidates, refining centres."""
    src = lamp_centres_board().reshape(-1, 2)
    dst = uv[grid].reshape(-1, 2)
    homography = None
    for _ in range(3):
        homography, _ = cv2.findHomography(src, dst, 0)
        if homography is None:
            break
        predicted = apply_homography(homography, src)
        step = apply_homography(homography, src + [LAMP_PITCH, 0.0]) - predicted
        step2 = apply_homography(homography, src + [0.0, LAMP_PITCH]) - predicted
        pitch = np.minimum(np.linalg.norm(step, axis=1), np.linalg.norm(step2, axis=1))
        dst = _refine_centres(grey, predicted, pitch)
    if homography is None:
        raise TimingError("timing-light lattice found but its homography is degenerate; give the panel corners")
    homography, _ = cv2.findHomography(src, dst, 0)
    residual = float(np.sqrt(((apply_homography(homography, src) - dst) ** 2).sum(axis=1).mean()))
    return PanelLocation.from_homography(homography, residual)


def panel_mask(shape: tuple[int, int], panel: PanelLocation, *, margin: float = 0.5) -> np.ndarray:
    """Pixels on the panel, with a margin: blob detection ignores them.

    Parameters
    ----------
    shape : tuple (H, W)
        Image shape.
    panel : PanelLocation
    margin : float
        Margin around the board, in lamp pitches (board units / ``LAMP_PITCH``);
        a further 2 pixels are added.

    Returns
    -------
    ndarray of shape (H, W), bool
        True on the board and its margin.
    """
    pad = margin * LAMP_PITCH
    outline = np.array(
        [[-pad, -pad], [BOARD_WIDTH + pad, -pad], [BOARD_WIDTH + pad, BOARD_HEIGHT + pad], [-pad, BOARD_HEIGHT + pad]]
    )
    polygon = apply_homography(panel.homography, outline)
    mask = np.zeros(shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, np.rint(polygon).astype(np.int32), 1)
    mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    return mask.astype(bool)
