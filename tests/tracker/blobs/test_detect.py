"""detect_blobs and detect_blobs_batch against exact synthetic truth (spots drawn with draw_spots)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from tests.tracker.blobs.frames import SHAPE, assert_same_blobs, render, textured_background, varied_frames
from tracker.blobs import BlobParams
from tracker.blobs.measure import Blobs
from tracker.blobs.detect import detect_blobs, detect_blobs_batch
from tracker.errors import InputError
from tracker.lights import PanelLocation, panel_mask
from tracker.render.spots import draw_spots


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
