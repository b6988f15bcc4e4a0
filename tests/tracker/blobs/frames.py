"""Synthetic frames with known blobs, shared by the blob tests."""

import cv2
import numpy as np

from tracker.render.spots import draw_spots
from tracker.render.busy import step_edge

SHAPE = (256, 320)


def textured_background(shape, rng, level=50.0, texture=3.0, scale=6.0):
    """Dark background: a level, a gentle gradient and Gaussian-smoothed texture (std ``texture``)."""
    h, w = shape
    tex = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), scale)
    tex *= texture / tex.std()
    yy, xx = np.mgrid[0:h, 0:w]
    return (level + tex + 10 * xx / w + 5 * yy / h).astype(np.float32)


def spread_points(n, rng, shape, margin=25, spacing=30, avoid=()):
    h, w = shape
    pts = list(avoid)
    out = []
    while len(out) < n:
        p = rng.uniform([margin, margin], [w - margin, h - margin])
        if all(np.hypot(*(p - q)) > spacing for q in pts):
            pts.append(p)
            out.append(p)
    return np.array(out).reshape(-1, 2)


def render(rng, sigma, n=10, shape=SHAPE, blur_frac=0.0, distractors=2, dmin=3.0, dmax=20.0):
    """A frame with ``n`` targets (truth centroids returned) and static distractor spots."""
    img = textured_background(shape, rng)
    centres = spread_points(n, rng, shape)
    diam = rng.uniform(dmin, dmax, n)
    peak = rng.uniform(60, 180, n)
    if blur_frac:
        ang = rng.uniform(0, np.pi, n)
        length = blur_frac * diam
        s = np.linspace(-0.5, 0.5, 9)
        direction = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        samples = centres[:, None, :] + (length[:, None, None] * s[None, :, None]) * direction[:, None, :]
        draw_spots(img, samples, diam, peak)
        truth = samples.mean(axis=1)
    else:
        draw_spots(img, centres, diam, peak)
        truth = centres
    spots = spread_points(distractors, rng, shape, avoid=list(centres))
    draw_spots(img, spots, 6.0, 150.0)
    img += rng.normal(0, sigma, shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), truth, diam, spots


def varied_frames(rng):
    """Frames that exercise every path of the measurement: one shape, ``SHAPE``."""

    def grey(img, sigma=2.0):
        return np.clip(np.rint(img + rng.normal(0, sigma, SHAPE)), 0, 255).astype(np.uint8)

    frames = [render(rng, 2.0)[0], render(rng, 5.0, blur_frac=0.5)[0]]
    img = np.full(SHAPE, 50.0, np.float32)  # cut by the border, in the corner, and one inside
    draw_spots(img, np.array([[1.0, 100.0], [318.5, 255.0], [0.2, 0.4], [160.0, 128.0]]), 8.0, 120.0)
    frames.append(grey(img))
    img = np.full(SHAPE, 50.0, np.float32)  # close pairs (one under the mask of the test below)
    draw_spots(img, np.array([[150.0, 128.0], [162.0, 128.5], [60.0, 60.0], [68.0, 63.0]]), 8.0, 120.0)
    frames.append(grey(img))
    img = np.full(SHAPE, 60.0, np.float32)  # a saturated flat top (peak 400) and a large faint disc
    draw_spots(img, np.array([[150.3, 120.7], [60.0, 200.0]]), np.array([18.0, 28.0]), np.array([400.0, 40.0]))
    frames.append(grey(img))
    frames.append(grey(textured_background(SHAPE, rng), 5.0))  # no blobs
    img = textured_background(SHAPE, rng)  # crowded: 48 small spots, jittered grid
    yy, xx = np.mgrid[20:256:40, 20:320:40]
    centres = np.stack([xx.ravel(), yy.ravel()], axis=1) + rng.uniform(-8, 8, (xx.size, 2))
    draw_spots(img, centres, rng.uniform(3.0, 9.0, xx.size), rng.uniform(60, 180, xx.size))
    frames.append(grey(img))
    img = step_edge(SHAPE, np.array([150.0, 120.0]), 5.0, 0.7)  # markers next to a bright step (busy seeds)
    draw_spots(img, np.array([[150.0, 120.0], [40.0, 40.0], [60.0, 200.0]]), 7.0, 150.0)
    frames.append(grey(img))
    return frames


def assert_same_blobs(got, expected):
    assert len(got) == len(expected)
    np.testing.assert_allclose(got.uv, expected.uv, rtol=0, atol=1e-9)
    for name in ("diameter", "peak", "elongation", "flux", "contrast"):
        np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=1e-9, atol=0)
    assert got.noise_sigma == expected.noise_sigma


def as_frame(img, rng, sigma=2.0):
    return np.clip(np.rint(img + rng.normal(0, sigma, img.shape)), 0, 255).astype(np.uint8)
