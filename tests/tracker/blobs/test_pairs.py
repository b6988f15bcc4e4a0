"""Close pairs within a frame: both search paths give the definition."""

import numpy as np
import pytest

import tracker.blobs.pairs
from tests.tracker.blobs.frames import assert_same_blobs, varied_frames
from tracker.blobs.detect import detect_blobs_batch
from tracker.blobs.pairs import _pairs_within, _thin


def brute_pairs(points, radius, frame):
    n = len(points)
    return [(i, j) for i in range(n) for j in range(i + 1, n)
            if frame[i] == frame[j] and np.sum((points[i] - points[j]) ** 2) <= radius * radius]


@pytest.mark.parametrize("n", [40, 300], ids=["brute-force", "k-d-tree"])
def test_pairs_within_are_the_close_pairs_of_one_frame(n):
    rng = np.random.default_rng(n)
    points = rng.integers(0, 60, (n, 2)).astype(float)  # integer grid: pairs at exactly the radius (3-4-5)
    frame = np.sort(rng.integers(0, 3, n))
    got = _pairs_within(points, 5.0, frame)
    assert sorted(map(tuple, got)) == brute_pairs(points, 5.0, frame)
    assert ((got[:, 0] < got[:, 1])).all()


def test_thin_keeps_the_brightest_of_close_points_ties_to_the_lower_index():
    points = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 0.0], [10.2, 0.0], [0.2, 0.0]])
    value = np.array([1.0, 3.0, 2.0, 2.0, 3.0])
    frame = np.array([0, 0, 0, 0, 1])  # the last is in another frame: no rival
    np.testing.assert_array_equal(_thin(points, value, 1.0, frame), [1, 2, 4])


def test_pair_search_by_tree_gives_what_brute_force_gives(monkeypatch):
    frames = varied_frames(np.random.default_rng(10))
    brute = detect_blobs_batch(frames)
    monkeypatch.setattr(tracker.blobs.pairs, "_BRUTE_FORCE_POINTS", 4)
    for got, expected in zip(detect_blobs_batch(frames), brute):
        assert_same_blobs(got, expected)
