"""BlobParams: every bad option is rejected on construction."""

import pytest

from tracker.blobs import BlobParams
from tracker.errors import ConfigError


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
