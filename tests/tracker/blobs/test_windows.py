"""Batches of windows: gathered pixels, validity and the moment sums."""

import numpy as np

from tracker.blobs.windows import _moment_basis, _product, _Windows


def gathered(rng):
    frames = [rng.integers(0, 256, (20, 30)).astype(np.uint8) for _ in range(2)]
    above = (rng.random((2, 10, 15)) < 0.3).astype(np.uint8) * 7
    mask = rng.random((20, 30)) < 0.1
    frame = np.array([0, 0, 1, 1])
    base = np.array([[0, 0], [15, 10], [29, 19], [3, 17]])  # (u, v): corners, inside, an edge
    return frames, above, mask, frame, base, _Windows.gather(frames, above, mask, frame, base, 3)


def test_windows_hold_their_frames_pixels_and_know_which_are_valid():
    frames, above, mask, frame, base, win = gathered(np.random.default_rng(0))
    for n in range(len(frame)):
        for i, dv in enumerate(range(-3, 4)):
            for j, du in enumerate(range(-3, 4)):
                u, v = base[n, 0] + du, base[n, 1] + dv
                inside = 0 <= u < 30 and 0 <= v < 20
                assert win.valid[n, i, j] == (inside and not mask[v, u])
                if inside:
                    assert win.value[n, i, j] == frames[frame[n]][v, u]
                    assert win.fg[n, i, j] == (above[frame[n], v // 2, u // 2] > 0)


def test_moments_are_the_weighted_sums_of_the_offsets():
    rng = np.random.default_rng(1)
    *_, win = gathered(rng)
    weight = rng.random(win.value.shape).astype(np.float32)
    dv, du = np.mgrid[-3:4, -3:4].astype(float)
    terms = [np.ones_like(du), du, dv, du * du, du * dv, dv * dv]
    expected = np.stack([(weight * t).sum(axis=(1, 2)) for t in terms], axis=1)
    np.testing.assert_allclose(win.moments(weight), expected, rtol=1e-12)
    np.testing.assert_allclose(win.moments(weight, order=1), expected[:, :3], rtol=1e-12)


def test_distance_is_from_a_subpixel_centre():
    *_, win = gathered(np.random.default_rng(2))
    centre = win.base + [[0.25, -0.5]]
    d = win.distance(centre)
    np.testing.assert_allclose(d[:, 3, 3], np.hypot(0.25, 0.5), rtol=1e-6)
    np.testing.assert_allclose(d[:, 0, 6], np.hypot(3 - 0.25, -3 + 0.5), rtol=1e-6)  # dv = -3, du = +3


def test_product_in_row_blocks_is_the_product():
    rng = np.random.default_rng(3)
    basis = _moment_basis(10, np.float64)  # 441 × 6: blocks of 99 rows
    a = rng.random((1000, basis.shape[0]))
    np.testing.assert_allclose(_product(a, basis), a @ basis, rtol=1e-13)
