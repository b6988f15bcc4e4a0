"""detect_blobs against exact synthetic truth (spots drawn with draw_spots)."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from tracker.blobs import BlobParams, Blobs, detect_blobs, detect_blobs_batch
from tracker.errors import ConfigError, InputError
from tracker.lights import PanelLocation, panel_mask
from tracker.render.busy import brick_crop, pompom, step_edge
from tracker.render.spots import draw_spots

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


def score(sigma, frames, seed, **kw):
    rng = np.random.default_rng(seed)
    errors, found, total, false = [], 0, 0, 0
    for _ in range(frames):
        img, truth, _, spots = render(rng, sigma, **kw)
        blobs = detect_blobs(img)
        d, _ = cKDTree(blobs.uv).query(truth) if len(blobs) else (np.full(len(truth), np.inf), None)
        hit = d < 1.5
        found += hit.sum()
        total += truth.shape[0]
        errors.append(d[hit])
        if len(blobs):
            d_all, _ = cKDTree(np.vstack([truth, spots])).query(blobs.uv)
            false += int((d_all > 3.0).sum())
    e = np.concatenate(errors)
    return float(np.sqrt(np.mean(e**2))), found / total, false / frames


@pytest.mark.parametrize("sigma, bound", [(2.0, 0.1), (5.0, 0.25)])
def test_accuracy_completeness_and_false_detections(sigma, bound):
    rms, found, false_per_frame = score(sigma, frames=12, seed=11)
    assert rms <= bound
    assert found >= 0.995
    assert false_per_frame <= 0.1


def test_motion_blurred_targets_centroid_is_mean_of_exposure():
    rms, found, false_per_frame = score(2.0, frames=8, seed=12, blur_frac=0.5)
    assert rms <= 0.15
    assert found >= 0.995
    assert false_per_frame <= 0.1


def test_elongation_measures_the_streak():
    img = np.full(SHAPE, 40, np.float32)
    s = np.linspace(-0.5, 0.5, 15)
    streak = np.array([160.0, 128.0]) + (24 * s)[:, None] * np.array([1.0, 0.0])
    draw_spots(img, np.vstack([streak[None], np.tile([[60.0, 60.0]], (15, 1))[None]]), 6.0, 150.0)
    blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert len(blobs) == 2
    still = np.argmin(np.hypot(*(blobs.uv - [60, 60]).T))
    moving = 1 - still
    assert blobs.elongation[still] < 1.1
    assert blobs.elongation[moving] > 2.5
    np.testing.assert_allclose(blobs.uv[moving], [160.0, 128.0], atol=0.05)


@settings(max_examples=30, deadline=None)
@given(
    u=st.floats(40, 280),
    v=st.floats(40, 216),
    diameter=st.floats(3.0, 16.0),
    profile=st.sampled_from(["disc", "gaussian"]),
)
def test_noise_free_spot_is_found_where_it_was_drawn(u, v, diameter, profile):
    img = np.full(SHAPE, 40.0, np.float32)
    draw_spots(img, np.array([[u, v]]), diameter, 120.0, profile=profile)
    blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert len(blobs) == 1
    assert np.hypot(*(blobs.uv[0] - [u, v])) < 0.05
    assert abs(blobs.diameter[0] - diameter) < 0.2 * diameter + 1.0


def test_saturated_flat_top_is_one_blob_at_its_centre():
    img = np.full(SHAPE, 60.0, np.float32)
    draw_spots(img, np.array([[150.3, 120.7]]), 18.0, 400.0)  # clipped to 255: a plateau
    img += np.random.default_rng(3).normal(0, 2.0, SHAPE)
    blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert len(blobs) == 1
    assert np.hypot(*(blobs.uv[0] - [150.3, 120.7])) < 0.1


def test_close_pair_stays_two_blobs():
    img = np.full(SHAPE, 50.0, np.float32)
    truth = np.array([[150.0, 128.0], [162.0, 128.5]])
    draw_spots(img, truth, 8.0, 120.0)
    img += np.random.default_rng(4).normal(0, 2.0, SHAPE)
    blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert len(blobs) == 2
    d, _ = cKDTree(blobs.uv).query(truth)
    assert d.max() < 0.3


def test_mask_hides_what_is_under_it():
    img = np.full(SHAPE, 50.0, np.float32)
    draw_spots(img, np.array([[60.0, 60.0], [200.0, 150.0]]), 7.0, 120.0)
    grey = np.clip(np.rint(img + np.random.default_rng(5).normal(0, 2.0, SHAPE)), 0, 255).astype(np.uint8)
    mask = np.zeros(SHAPE, bool)
    mask[40:80, 40:80] = True
    blobs = detect_blobs(grey, mask=mask)
    assert len(blobs) == 1
    assert np.hypot(*(blobs.uv[0] - [200.0, 150.0])) < 0.1


def test_pure_noise_gives_no_blobs():
    rng = np.random.default_rng(6)
    for sigma in (2.0, 5.0):
        img = textured_background(SHAPE, rng) + rng.normal(0, sigma, SHAPE)
        blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        assert len(blobs) == 0
        assert blobs.noise_sigma == pytest.approx(np.hypot(sigma, 3.0), rel=0.35)


def test_blob_cut_by_the_border_does_not_break_detection():
    img = np.full(SHAPE, 50.0, np.float32)
    draw_spots(img, np.array([[1.0, 100.0], [318.5, 255.0], [160.0, 128.0]]), 8.0, 120.0)
    blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert isinstance(blobs, Blobs)
    assert np.all((blobs.uv >= -0.5) & (blobs.uv <= np.array(SHAPE[::-1]) - 0.5))
    assert np.min(np.hypot(*(blobs.uv - [160.0, 128.0]).T)) < 0.05


def test_gaussian_refinement_agrees_on_a_gaussian_spot():
    img = np.full(SHAPE, 40.0, np.float32)
    draw_spots(img, np.array([[100.37, 80.81]]), 6.0, 150.0, profile="gaussian")
    grey = np.clip(np.rint(img + np.random.default_rng(7).normal(0, 2.0, SHAPE)), 0, 255).astype(np.uint8)
    blobs = detect_blobs(grey, BlobParams(refine="gaussian"))
    assert len(blobs) == 1
    assert np.hypot(*(blobs.uv[0] - [100.37, 80.81])) < 0.1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"min_diameter_px": 0},
        {"max_diameter_px": -1},
        {"min_diameter_px": 10, "max_diameter_px": 5},
        {"threshold_sigma": float("nan")},
        {"max_elongation": 0.5},
        {"background_cells": 4},
        {"background_cell_px": 2},
        {"refine": "fourier"},
        {"max_iterations": 2.5},
        {"follow_steps": 1},
    ],
)
def test_bad_params_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        BlobParams(**kwargs)


@pytest.mark.parametrize(
    "grey, mask",
    [
        (np.zeros((20, 20), np.float32), None),
        (np.zeros((20, 20, 3), np.uint8), None),
        (np.zeros((4, 20), np.uint8), None),
        (np.zeros((20, 20), np.uint8), np.zeros((10, 10), bool)),
    ],
)
def test_bad_inputs_are_rejected(grey, mask):
    with pytest.raises(InputError):
        detect_blobs(grey, mask=mask)


@pytest.mark.parametrize("sigma, bound", [(2.0, 0.1), (5.0, 0.25)])
def test_standard_render_meets_the_goals(sigma, bound):
    """The project's own small render (texture std 8, 5 px targets, panel masked) against its truth."""
    from tracker.render.standard import standard_trial
    from tracker.render.trial import render_camera

    scene = standard_trial("small", noise_sigma=sigma)
    cam = scene.cameras[0]
    mask = panel_mask((cam.height, cam.width), PanelLocation.from_corners(cam.panel_corners))
    errors, found, total, false, n = [], 0, 0, 0, 0
    for fr in render_camera(scene, 0):
        if fr.calibration:
            continue
        blobs = detect_blobs(fr.image, mask=mask)
        truth = fr.target_uv[fr.visible]
        d, _ = cKDTree(blobs.uv).query(truth)
        found += int((d < 1.5).sum())
        total += len(truth)
        errors.append(d[d < 1.5])
        d_all, _ = cKDTree(np.vstack([truth, cam.distractors[:, :2]])).query(blobs.uv)
        false += int((d_all > 3.0).sum())
        n += 1
        if n == 20:
            break
    e = np.concatenate(errors)
    assert np.sqrt(np.mean(e**2)) <= bound
    assert found / total >= 0.995
    assert false / n <= 0.1


def test_seeds_match_a_brute_force_local_maximum_search():
    """Sparse seed search == the definition: no brighter foreground neighbour, first of a plateau wins."""
    from tracker.blobs.measure import _seeds

    rng = np.random.default_rng(8)
    half = rng.integers(0, 6, (24, 30)).astype(np.uint8) * 40  # many plateaus, values at the border
    foreground = (rng.random(half.shape) < 0.6).astype(np.uint8) & (half > 0)
    frame, seeds, value = _seeds(half[None], foreground[None])
    assert not frame.any()
    expected = []
    h, w = half.shape
    for r in range(h):
        for c in range(w):
            if not foreground[r, c]:
                continue
            ok = True
            for k, (dr, dc) in enumerate([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and foreground[rr, cc]:
                    nb = half[rr, cc]
                    ok &= bool(half[r, c] > nb) if k < 4 else bool(half[r, c] >= nb)
            if ok:
                expected.append((r, c))
    np.testing.assert_array_equal(seeds, np.array(expected).reshape(-1, 2))
    np.testing.assert_array_equal(value, half[seeds[:, 0], seeds[:, 1]])


def test_one_masked_pixel_of_four_masks_the_half_pixel():
    from tracker.blobs.measure import _halve_mask

    mask = np.zeros((16, 16), bool)
    mask[5, 7] = True
    expected = np.zeros((8, 8), bool)
    expected[2, 3] = True
    np.testing.assert_array_equal(_halve_mask(mask) > 0, expected)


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


@pytest.mark.parametrize(
    "params",
    [BlobParams(), BlobParams(refine="gaussian"), BlobParams(max_iterations=1), BlobParams(max_iterations=8)],
    ids=["centroid", "gaussian", "one-iteration", "eight-iterations"],
)
@pytest.mark.parametrize("masked", [False, True])
def test_batch_gives_each_frame_what_it_gives_alone(params, masked):
    frames = varied_frames(np.random.default_rng(9))
    mask = None
    if masked:
        mask = np.zeros(SHAPE, bool)
        mask[40:80, 40:80] = True  # over one of a close pair
        mask[200:, 280:] = True  # over the corner spot
        yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
        mask |= np.abs(np.hypot(xx - 160, yy - 128) - 14.5) < 7.5  # all the background ring of one spot
    alone = [detect_blobs(f, params, mask) for f in frames]
    assert sum(len(b) for b in alone) > 60
    assert min(len(b) for b in alone) == 0
    in_order = detect_blobs_batch(frames, params, mask)
    reversed_array = detect_blobs_batch(np.stack(frames[::-1]), params, mask)[::-1]
    for batch in (in_order, reversed_array):
        assert len(batch) == len(frames)
        for got, expected in zip(batch, alone):
            assert_same_blobs(got, expected)


def test_pair_search_by_tree_gives_what_brute_force_gives(monkeypatch):
    import tracker.blobs.measure

    frames = varied_frames(np.random.default_rng(10))
    brute = detect_blobs_batch(frames)
    monkeypatch.setattr(tracker.blobs.measure, "_BRUTE_FORCE_POINTS", 4)
    for got, expected in zip(detect_blobs_batch(frames), brute):
        assert_same_blobs(got, expected)


def test_batch_of_no_frames_is_empty():
    assert detect_blobs_batch([]) == []


@pytest.mark.parametrize(
    "frames, mask, names",
    [
        ([np.zeros((20, 20), np.uint8), np.zeros((20, 24), np.uint8)], None, "frame 1"),
        ([np.zeros((20, 20), np.uint8), np.zeros((20, 20, 3), np.uint8)], None, "frame 1"),
        ([np.zeros((20, 20), np.float32)], None, "frame 0"),
        (np.zeros((2, 4, 20), np.uint8), None, "frame 0"),
        ([np.zeros((20, 20), np.uint8)] * 2, np.zeros((10, 10), bool), "mask"),
    ],
)
def test_bad_batches_are_rejected(frames, mask, names):
    with pytest.raises(InputError, match=names):
        detect_blobs_batch(frames, mask=mask)


def as_frame(img, rng, sigma=2.0):
    return np.clip(np.rint(img + rng.normal(0, sigma, img.shape)), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("dark, bright, peak", [(40.0, 150.0, 150.0), (150.0, 40.0, 100.0)],
                         ids=["on-the-dark-side", "on-the-bright-side"])
def test_a_marker_5_px_from_a_bright_edge_is_measured_on_its_own(dark, bright, peak):
    """A 7 px marker whose centre is 5 px from a 110-grey-level step, at 16 orientations of the edge."""
    rng = np.random.default_rng(4)
    errors, others = [], 0
    for angle in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        centre = np.array([64.3, 63.7]) + rng.uniform(-0.5, 0.5, 2)
        img = step_edge((128, 128), centre, 5.0, angle, dark, bright)
        draw_spots(img, centre[None], 7.0, peak)
        blobs = detect_blobs(as_frame(img, rng))
        d = np.hypot(*(blobs.uv - centre).T)
        errors.append(d.min())
        others += int((d > 3).sum())
    assert max(errors) <= 0.3
    assert others <= 2  # the edge itself is not a row of blobs (at most where it meets the frame's corner)


def test_markers_on_a_brick_wall_are_found_to_a_fraction_of_a_pixel():
    rng = np.random.default_rng(5)
    errors = []
    for _ in range(10):
        img = brick_crop(rng)
        centre = np.array([64.0, 64.0]) + rng.uniform(-0.5, 0.5, 2)
        draw_spots(img, centre[None], 7.0, 150.0)
        blobs = detect_blobs(as_frame(img, rng))
        errors.append(np.hypot(*(blobs.uv - centre).T).min())
    assert np.sqrt(np.mean(np.square(errors))) <= 0.3
    assert max(errors) < 1.5  # every one found


@pytest.mark.parametrize("light_deg", [None, 90.0], ids=["even-light", "lit-from-one-side"])
@pytest.mark.parametrize("background", ["flat", "edge"])
def test_fuzzy_pompoms_give_one_centroid_each_with_a_steady_size(light_deg, background):
    """Pom-poms (9 px) with fibres, new strands every frame, on a flat background or 7 px from a step."""
    rng = np.random.default_rng(6)
    errors, diameters = [], []
    for _ in range(16):
        centre = np.array([64.3, 63.6]) + rng.uniform(-0.5, 0.5, 2)
        if background == "flat":
            img = np.full((128, 128), 40.0, np.float32)
        else:
            img = step_edge((128, 128), centre, 7.0, rng.uniform(0, 2 * np.pi))
        pompom(img, centre, 4.5, 160.0, rng, light_deg)
        blobs = detect_blobs(as_frame(img, rng))
        d = np.hypot(*(blobs.uv - centre).T)
        assert (d < 6).sum() == 1  # one blob per pom-pom
        errors.append(d.min())
        diameters.append(blobs.diameter[d.argmin()])
    assert np.std(diameters) / np.mean(diameters) < 0.1
    # Light from one side moves the intensity centroid towards it (about 1 px here); even light does not.
    assert max(errors) < (0.35 if light_deg is None else 1.5)


@settings(max_examples=12, deadline=None)
@given(
    n=st.integers(1, 3),
    k=st.integers(3, 11),
    s=st.integers(1, 5),
    seed=st.integers(0, 2**16),
)
def test_window_openings_are_the_largest_line_openings_of_each_window_alone(n, k, s, seed):
    """open_windows == per window, per segment: erosion (outside and invalid pixels +inf) then dilation
    (outside and invalid -inf), the largest of the four; brute force."""
    from tracker.blobs.busy import _lines, open_windows

    rng = np.random.default_rng(seed)
    windows = rng.integers(0, 256, (n, k, k)).astype(np.uint8)
    invalid = rng.random((n, k, k)) < 0.2
    got = open_windows(windows, invalid, s)
    for w, bad, out in zip(windows, invalid, got):
        best = np.zeros((k, k), int)
        for line in _lines(s):
            offsets = np.argwhere(line) - s
            eroded = np.full((k, k), 255)
            for r in range(k):
                for c in range(k):
                    vals = [int(w[r + dr, c + dc]) for dr, dc in offsets
                            if 0 <= r + dr < k and 0 <= c + dc < k and not bad[r + dr, c + dc]]
                    eroded[r, c] = min(vals, default=255)
            eroded[bad] = 0
            opened = np.zeros((k, k), int)
            for r in range(k):
                for c in range(k):
                    vals = [int(eroded[r - dr, c - dc]) for dr, dc in offsets if 0 <= r - dr < k and 0 <= c - dc < k]
                    opened[r, c] = max(vals, default=0)
            best = np.maximum(best, opened)
        np.testing.assert_array_equal(out[~bad], best[~bad])


def test_without_follow_steps_a_marker_by_an_edge_is_pulled_towards_it():
    """The switch does what it says: the ring plane alone puts the 5 px case off by more than a pixel."""
    rng = np.random.default_rng(4)
    centre = np.array([64.3, 63.7])
    img = step_edge((128, 128), centre, 5.0, 0.3)
    draw_spots(img, centre[None], 7.0, 150.0)
    frame = as_frame(img, rng)
    on = detect_blobs(frame)
    off = detect_blobs(frame, BlobParams(follow_steps=False))
    assert np.hypot(*(on.uv - centre).T).min() <= 0.3
    assert np.hypot(*(off.uv - centre).T).min() > 1.0
