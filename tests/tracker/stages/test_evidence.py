"""Calibration videos matched to cameras by the timing panel's place in the image."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tracker.errors import ConfigError
from tracker.stages.evidence import check_calibration_order

SQUARE = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 180.0], [0.0, 180.0]])


def _scan(x, y, shape=(256, 320)):
    return SimpleNamespace(panel_corners=SQUARE + [x, y], shape=shape)


MOTION = [_scan(120, 30), _scan(20, 50), _scan(200, 60)]
NAMES = ["cam1", "cam2", "cam3"]
PATHS = [Path(f"cal{i}.avi") for i in (1, 2, 3)]


def test_the_given_order_passes_when_the_panel_agrees_or_moved_a_little():
    check_calibration_order(MOTION, [_scan(121, 31), _scan(19, 52), _scan(203, 58)], NAMES, PATHS)
    check_calibration_order(MOTION, [_scan(125, 30), _scan(25, 50), _scan(205, 60)], NAMES, PATHS)


def test_swapped_calibration_videos_are_refused_naming_the_video():
    swapped = [_scan(20, 50), _scan(120, 31), _scan(200, 60)]
    with pytest.raises(ConfigError, match=r"--calibration-videos: cal1.avi shows the timing panel where cam2's "
                                          r"motion video does \(0.0 px from it, 102.0 px from cam1's\)"):
        check_calibration_order(MOTION, swapped, NAMES, PATHS)


def test_frames_of_another_size_are_evidence_too():
    sizes = [_scan(120, 30, (512, 640)), _scan(20, 50), _scan(200, 60)]
    motion = [_scan(120, 30), _scan(20, 50, (512, 640)), _scan(200, 60)]
    with pytest.raises(ConfigError, match="cal1.avi"):
        check_calibration_order(motion, sizes, NAMES, PATHS)
