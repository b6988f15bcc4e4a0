"""calibration.json records each camera's lens model and reads it back into the same projection."""

import numpy as np
import pytest

from solver import THESIS_STRUCTURE, LensDistortion, fit_lens, project
from solver.dlt import DLTCamera
from tracker.errors import ConfigError
from tracker.formats.calibration_json import (Calibration, CameraCalibration, calibration_from_json,
                                              calibration_to_json)
from tracker.stages.validate import lens_figures


def _fit(k1: float, seed: int):
    rng = np.random.default_rng(seed)
    matrix = np.array([[2300.0, 0.0, 640.0, 0.0], [0.0, 2300.0, 512.0, 0.0], [0.0, 0.0, 1.0, 300.0]])
    ideal = DLTCamera.from_matrix(matrix)
    lens = LensDistortion((640.0, 512.0), 2300.0, k1=k1) if k1 else None
    true = DLTCamera.from_coefficients(ideal.coefficients, distortion=lens)
    uv = project(true, THESIS_STRUCTURE.points - THESIS_STRUCTURE.points.mean(axis=0)) + rng.normal(0, 0.02, (12, 2))
    return fit_lens(THESIS_STRUCTURE.points - THESIS_STRUCTURE.points.mean(axis=0), uv), uv


def _calibration(fits):
    sections = [CameraCalibration(name=f"cam{i + 1}", camera=fit.camera, image_points=uv, lens=lens_figures(fit))
                for i, (fit, uv) in enumerate(fits)]
    return Calibration(structure=THESIS_STRUCTURE, cameras=tuple(sections))


def test_lens_round_trip_projects_the_same_pixels():
    fits = [_fit(-0.2, 1), _fit(0.0, 2)]
    assert fits[0][0].terms and not fits[1][0].terms
    text = calibration_to_json(_calibration(fits))
    back = calibration_from_json(text)
    points = np.random.default_rng(3).uniform(-15, 15, (50, 3))
    for (fit, _), section in zip(fits, back.cameras):
        np.testing.assert_allclose(project(section.camera, points), project(fit.camera, points), atol=1e-9)
        assert section.lens["model"] == fit.model
        assert section.lens["rms_px_before"] == pytest.approx(fit.rms_before_px, abs=1e-4)
        assert set(section.lens["leave_out_rms_px"]) >= {"DLT", "DLT+k1"}
    assert back.cameras[1].camera.distortion is None
    assert back.cameras[0].camera.distortion.k1 == fits[0][0].camera.distortion.k1


def test_bad_lens_section_is_named():
    text = calibration_to_json(_calibration([_fit(-0.2, 1), _fit(0.0, 2)]))
    with pytest.raises(ConfigError, match="cam1 lens: unknown term"):
        calibration_from_json(text.replace('"k1":', '"k9":', 1))
    with pytest.raises(ConfigError, match="cam1 lens lacks 'scale_px'"):
        calibration_from_json(text.replace('"scale_px":', '"scale":', 1))
