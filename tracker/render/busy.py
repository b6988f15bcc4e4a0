"""Busy backgrounds for blob tests and benchmarks: a bright step, a brick wall, fuzzy pom-poms.

Exact synthetic truth for what makes centroids hard in a lab (issue: markers
on a dark shoe next to bare skin, beads in front of posters and brick,
pom-poms with fibres lit from one side). Pixel convention as
:mod:`tracker.render.spots` (SPEC §2).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.special import erfc

__all__ = ["step_edge", "brick_crop", "pompom"]


def step_edge(
    shape: tuple[int, int], centre: np.ndarray, distance: float, angle: float,
    dark: float = 40.0, bright: float = 150.0, blur: float = 1.0,
) -> np.ndarray:
    """A dark region and a bright one (bare skin by a dark shoe): a straight step blurred by ``blur`` px (σ).

    The step runs ``distance`` px from ``centre`` (u, v) px, across the
    direction ``angle`` (rad, from +u towards +v), the ``bright`` side
    beyond it. Returns an (H, W) float32 image of grey levels.
    """
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    beyond = (xx - centre[0]) * np.cos(angle) + (yy - centre[1]) * np.sin(angle) - distance
    return (dark + (bright - dark) * 0.5 * erfc(-beyond / (np.sqrt(2) * blur))).astype(np.float32)


def brick_crop(rng: np.random.Generator, size: int = 128, std: float = 12.0, level: float = 40.0) -> np.ndarray:
    """A random ``size`` × ``size`` crop of scikit-image's brick photograph, float32.

    Scaled to mean ``level`` and standard deviation ``std`` grey levels.
    """
    from skimage.data import brick

    texture = brick().astype(np.float32)
    y, x = rng.integers(0, texture.shape[0] - size, 2)
    crop = texture[y : y + size, x : x + size]
    return (level + (crop - crop.mean()) / crop.std() * std).astype(np.float32)


def pompom(
    image: np.ndarray, centre: np.ndarray, radius: float, peak: float, rng: np.random.Generator,
    light_deg: float | None = None, fibres: float = 0.35, ragged: float = 0.12, ss: int = 4,
) -> None:
    """Add a fuzzy pom-pom to ``image`` (H, W) float32 in place, its ball centred on ``centre`` (u, v) px.

    A ragged outline (harmonics 2–9, ``ragged`` × ``radius`` px; no first
    harmonic, which would move the ball), radial fibre texture (90 strands of
    relative contrast ``fibres``) and, with ``light_deg``, light from that
    direction (0.2–1 × ``peak`` across the ball; None: even light). Pixel
    values are means over an ``ss`` × ``ss`` grid, blurred by a 0.6 px lens.
    The ball must lie inside the image.
    """
    reach = int(np.ceil(radius * (1 + 2 * ragged) + 3))
    c0 = np.rint(centre).astype(int)
    off = (np.arange(-reach * ss, (reach + 1) * ss) + 0.5) / ss - 0.5
    gy, gx = np.meshgrid(off + c0[1], off + c0[0], indexing="ij")
    r, phi = np.hypot(gx - centre[0], gy - centre[1]), np.arctan2(gy - centre[1], gx - centre[0])
    k = np.arange(2, 10)[:, None, None]
    wobble = rng.normal(0, 1, 8)[:, None, None] / k * np.cos(k * phi + rng.uniform(0, 2 * np.pi, 8)[:, None, None])
    outline = radius * (1 + ragged * wobble.sum(axis=0) / 1.2)
    strands = rng.normal(0, 1, 90)[((phi + np.pi) / (2 * np.pi) * 90).astype(int) % 90]
    inner = np.minimum(r / radius, 1)
    shade = 1.0 if light_deg is None else 0.6 + 0.4 * np.cos(phi - np.deg2rad(light_deg)) * inner
    ball = 0.5 * (1 - np.tanh((r - outline) / (0.175 * radius)))  # a soft edge, 0.35 radius wide
    value = np.clip(peak * ball * shade * (1 + fibres * strands * inner), 0, None)
    n = 2 * reach + 1
    pixels = cv2.GaussianBlur(value.reshape(n, ss, n, ss).mean(axis=(1, 3)).astype(np.float32), (0, 0), 0.6)
    image[c0[1] - reach : c0[1] + reach + 1, c0[0] - reach : c0[0] + reach + 1] += pixels
