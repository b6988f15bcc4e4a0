"""What a re-run changed, from two snapshots of the outputs."""

import numpy as np

from tracker.artefacts import Points3D, Tracks2D
from tracker.review.changes import Snapshot, compare, moved_samples, renamed


def tracks(rows):
    """Camera -> its rows, of ``(camera, frame, target, u, v, source)`` tuples."""
    out = {}
    for camera in dict.fromkeys(r[0] for r in rows):
        frame, target, u, v, source = (np.array(c) for c in zip(*(r[1:] for r in rows if r[0] == camera)))
        out[camera] = Tracks2D.from_rows(frame, np.zeros(len(frame)), target, u, v, source)
    return out


def points(names, xyz):
    xyz = np.asarray(xyz, float)
    t = np.arange(xyz.shape[0]) * 0.01
    return Points3D(times=t, names=tuple(names), points=xyz, residual=np.zeros(xyz.shape[:2]),
                    n_cameras=np.full(xyz.shape[:2], 2), filtered=xyz, cutoff_hz=None)


def test_swapped_names_are_reported_as_renames():
    before = tracks([("cam1", f, "A", 10.0 + f, 5.0, "detected") for f in range(5)]
                    + [("cam1", f, "B", 50.0, 5.0 + f, "detected") for f in range(5)])
    after = tracks([("cam1", f, "B", 10.0 + f, 5.0, "detected") for f in range(5)]
                   + [("cam1", f, "A", 50.0, 5.0 + f, "detected") for f in range(5)])
    assert renamed(before, after) == [{"camera": "cam1", "from": "B", "to": "A"}, {"camera": "cam1", "from": "A", "to": "B"}]
    assert renamed(before, before) == []


def test_moved_samples_counts_changed_appeared_and_gone():
    a = points(["E"], [[[0, 0, 0]], [[np.nan] * 3], [[1, 1, 1]], [[2, 2, 2]]])
    b = points(["E"], [[[0, 0, 0]], [[5, 5, 5]], [[1, 1, 1.5]], [[np.nan] * 3]])
    assert moved_samples(a, b) == {"E": {"before": 3, "after": 3, "changed": 3}}


def test_compare_lists_warnings_gone_and_new():
    t = tracks([("cam1", 0, "A", 1.0, 1.0, "detected")])
    p = points(["A"], [[[0, 0, 0]]])
    out = compare(Snapshot(("old", "kept"), t, p), Snapshot(("kept", "new"), t, p))
    assert out["warnings_gone"] == ["old"] and out["warnings_new"] == ["new"]
    assert out["points"] == {"A": {"before": 1, "after": 1, "changed": 0}}
