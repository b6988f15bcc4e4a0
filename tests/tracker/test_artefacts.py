"""The artefact types' own behaviour: row selection, and fields a file does not hold staying unknown."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.artefacts import Tracks2D


def _tracks() -> Tracks2D:
    return Tracks2D(np.array([0, 0, 1, 1]), np.array([0.0, 0.0, 0.01, 0.01]), np.array(["A", "B", "A", "B"]),
                    np.arange(4.0), np.arange(4.0) + 10, np.array(["detected", "detected", "predicted", "manual"]),
                    static_spots=np.ones((1, 2)), merged=np.array([False, False, True, False]),
                    dropped={"static": 2})


def test_rows_select_every_column_and_keep_the_rest():
    tracks = _tracks()
    a = tracks.for_target("A")
    assert a.frame.tolist() == [0, 1] and a.u.tolist() == [0.0, 2.0] and a.merged.tolist() == [False, True]
    assert a.static_spots.shape == (1, 2) and a.dropped == {"static": 2}
    assert tracks.merged_frames() == {"A": [1]} and tracks.targets == ("A", "B")
    assert len(tracks) == 4 and tracks.uv.shape == (4, 2)


def test_tracks_known_by_their_rows_only_stay_unknown():
    full = _tracks()
    rows = Tracks2D.from_rows(full.frame, full.time, full.target, full.u, full.v, full.source)
    assert rows.static_spots is None and rows.merged is None and rows.dropped is None
    b = rows.for_target("B")
    assert b.merged is None and b.source.tolist() == ["detected", "manual"]
    with pytest.raises(ValueError, match="do not say which rows were merged"):
        rows.merged_frames()


def test_merged_defaults_to_none_merged_for_producers():
    t = Tracks2D(np.array([0]), np.array([0.0]), np.array(["A"]), np.zeros(1), np.zeros(1), np.array(["detected"]))
    assert t.merged.tolist() == [False] and t.dropped == {} and t.static_spots.shape == (0, 2)
