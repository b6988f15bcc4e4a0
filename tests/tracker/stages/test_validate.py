"""The report's checks that turn a run's figures into WARNING sentences."""

from __future__ import annotations

import numpy as np

from tracker.stages.validate import gaps, merged_warnings
from tracker.artefacts import Tracks2D


def _tracks(rows, merged):
    frame, target, source = zip(*rows)
    n = len(rows)
    return Tracks2D(
        frame=np.array(frame), time=np.array(frame) / 100.0, target=np.array(target), u=np.zeros(n),
        v=np.zeros(n), source=np.array(source), merged=np.array(merged),
    )


def test_merged_frames_are_reported_per_target_as_runs():
    rows = [(f, "A", "predicted" if 33 <= f <= 43 or f == 57 else "detected") for f in range(30, 60)]
    rows += [(f, "B", "detected") for f in range(30, 60)]
    merged = [r[2] == "predicted" for r in rows]
    (text,) = merged_warnings("cam3", _tracks(rows, merged))
    assert text.startswith("cam3: target A: its image merged with another target's in 12 frame(s) (33-43, 57)")
    assert "not used in 3D" in text


def test_no_warning_without_merged_rows():
    rows = [(f, "A", "predicted") for f in range(10)]  # coasting, but not for a merge
    assert merged_warnings("cam1", _tracks(rows, [False] * 10)) == []


def test_gaps_inside_the_trajectory_only():
    present = np.array([0, 1, 1, 0, 0, 1, 0, 1, 0], bool)
    times = np.arange(9) * 0.01
    assert gaps(times, present) == [(0.03, 0.04, 2), (0.06, 0.06, 1)]
