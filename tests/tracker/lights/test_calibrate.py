"""Learning a camera's lamps: unlit and full levels per lamp, the exposure."""

import numpy as np
import pytest

from tests.tracker.lights.scenes import circular_error_ms, render
from tracker.errors import TimingError
from tracker.lights import LightReader, decode_level_stack, learn_lamp_calibration, redecode
from tracker.lights.layout import lamp_fractions
from tracker.render.panel import LIT_LEVEL, UNLIT_LEVEL, lamp_levels


def test_short_saturating_exposure_is_read_after_learning_the_camera(panel):
    # 1.2 ms: interior thousandths lamps (fraction 0.83) saturate; with the
    # camera's learned full level and exposure they are read by complement.
    exposure = 1.2e-3
    mids = 5.55 + np.arange(40) / 97.3  # the phase in the millisecond varies
    reader = LightReader(panel)
    for frame in render(mids, exposure, noise=3.0, seed=7):
        reader.add(frame)
    first = reader.readings()
    calibration = learn_lamp_calibration(first)
    assert calibration.exposure_s == pytest.approx(exposure, rel=0.03)
    readings = redecode(first, calibration)
    errors = circular_error_ms([r.time for r in readings], mids)
    assert np.all([r.confidence > 0.5 for r in readings])
    assert np.abs(errors).max() < 0.1


def test_learns_each_lamps_unlit_and_full_level_and_the_exposure():
    # Lamps ±8 % unlike (the gain scales unlit glow and lit light alike), at
    # 97.3 frames/s so the thousandths phase moves from frame to frame.
    rng = np.random.default_rng(4)
    exposure = 2.5e-3
    mids = 3.3 + np.arange(300) / 97.3
    gain = rng.uniform(0.92, 1.08, size=(10, 4))
    fractions = lamp_fractions(mids - exposure / 2, mids + exposure / 2)
    levels = np.clip(lamp_levels(fractions, gain) + rng.normal(0.0, 0.3, fractions.shape), 0.0, 255.0)
    calibration = learn_lamp_calibration(decode_level_stack(levels))
    np.testing.assert_allclose(calibration.unlit, UNLIT_LEVEL * gain, atol=0.3)
    assert calibration.exposure_s == pytest.approx(exposure, rel=0.005)
    # Thousandths lamps are interior often enough to measure; the coarse ones
    # saturate and take the proportional value, exact for this gain model.
    np.testing.assert_allclose(calibration.full, (LIT_LEVEL - UNLIT_LEVEL) * gain, rtol=0.01)
    # Noise alone: a few σ, under the per-frame threshold (1 % of full), so it changes nothing.
    assert np.all((calibration.floor > 0.0) & (calibration.floor < 0.01 * calibration.full.min()))
    again = redecode(decode_level_stack(levels), calibration)
    assert np.abs(circular_error_ms([r.time for r in again], mids)).max() < 0.01


def test_nothing_readable_raises_naming_the_frames():
    dark = decode_level_stack(np.full((12, 10, 4), 40.0))
    with pytest.raises(TimingError, match="among 12 frames"):
        learn_lamp_calibration(dark)
