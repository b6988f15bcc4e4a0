"""The final fits: frames without a reading placed from their neighbours; duplicates tell by image."""

import numpy as np
import pytest

from tracker.errors import TimingError
from tracker.lights.assemble import _place_unaccepted, level_change, typical_change


def test_frames_without_a_reading_take_their_slot_from_their_neighbours():
    # Frames 0-9 in segment 0 (slots 0-9, frame 6 two slots on: a drop
    # before it), frames 10-14 in segment 1; frames 3, 5, 8 and 10 have no
    # accepted reading, 14 neither (extrapolated).
    accepted = np.array([1, 1, 1, 0, 1, 0, 1, 1, 0, 1, 0, 1, 1, 1, 0], bool)
    segment_of = np.array([0] * 10 + [1] * 5)
    slot = np.array([0, 1, 2, -1, 4, -1, 7, 8, -1, 10, -1, 1, 2, 3, -1])
    conf = np.ones(15)
    untimed = _place_unaccepted(accepted, segment_of, slot, conf)
    assert slot[[3, 8]].tolist() == [3, 9] and conf[3] == 0.5 and conf[8] == 0.5  # exact: gap = frames
    assert slot[5] == 6 and conf[5] == 0.3  # slots 4 to 7 over two frames: interpolated, 4 + round(1.5)
    assert slot[14] == 4 and conf[14] == 0.2  # after the last accepted frame: extrapolated
    # Frame 10 lies between the last frame of segment 0 and the first of
    # segment 1: its clock is not known.
    assert untimed.tolist() == [f == 10 for f in range(15)] and conf[10] == 0.0
    assert slot[accepted].tolist() == [0, 1, 2, 4, 7, 8, 10, 1, 2, 3]  # accepted ones untouched


def test_nothing_accepted_raises():
    with pytest.raises(TimingError, match="fits a frame grid"):
        _place_unaccepted(np.zeros(3, bool), np.full(3, -1), np.full(3, -1), np.ones(3))


def test_level_change_is_zero_for_a_repeated_image_and_noise_sized_otherwise():
    rng = np.random.default_rng(2)
    levels = 100.0 + rng.normal(0.0, 1.0, (200, 10, 4))
    assert level_change(levels[0], levels[0]) == 0.0
    # Two independent exposures differ by √2 σ per lamp; the robust size measures it.
    assert typical_change(levels) == pytest.approx(np.sqrt(2.0), rel=0.1)
    # A few lamps changing state do not move it.
    lit = levels[1].copy()
    lit[[2, 5], 3] += 150.0
    assert level_change(levels[0], lit) == pytest.approx(level_change(levels[0], levels[1]), rel=0.2)
