"""Decoding lamp levels into a frame's time, against the exact fractions of the layout."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.tracker.lights.scenes import circular_error_ms, noise_free_levels
from tracker.errors import InputError
from tracker.lights import LampCalibration, decode_level_stack, decode_levels
from tracker.lights.decode import _decode_stack, _lit_fractions
from tracker.lights.layout import lamp_fractions
from tracker.lights.thousandths import read_thousandths, thousandths_run


@settings(max_examples=150, deadline=None)
@given(
    st.floats(min_value=0.0, max_value=9.999, allow_nan=False),
    # From 1.45 ms no thousandths lamp saturates, so one frame needs no
    # learned full level (shorter: see the learned-calibration test below).
    st.floats(min_value=1.45e-3, max_value=8.9e-3, allow_nan=False),
)
def test_decode_noise_free_levels_is_exact(t_mid, exposure):
    # Exact, except that a lamp lit for under 1 % of the exposure is below the
    # detection threshold and reads as unlit: at most 1 % of the exposure.
    reading = decode_levels(noise_free_levels(t_mid, exposure), exposure_s=exposure)
    assert abs(circular_error_ms(reading.time, t_mid)) < 1e-6 + 10.0 * exposure
    assert reading.confidence > 0.95


@settings(max_examples=60, deadline=None)
@given(
    st.floats(min_value=0.0, max_value=9.999, allow_nan=False),
    # From 3 ms at least three lamps are lit above the detection threshold.
    st.floats(min_value=3.0e-3, max_value=8.9e-3, allow_nan=False),
)
def test_decode_estimates_exposure_from_interior_lamps(t_mid, exposure):
    # An end lamp lit for under 1 % of the exposure is below the detection
    # threshold; with both ends lost the estimate is still within 2 %.
    reading = decode_levels(noise_free_levels(t_mid, exposure))
    assert reading.exposure_estimate_s == pytest.approx(exposure, rel=0.02)
    assert abs(circular_error_ms(reading.time, t_mid)) < 10.0 * exposure  # 1 % of it


@pytest.mark.parametrize(
    "t_start, exposure, stray_row",
    [
        (1.23320, 2.5e-3, 8),  # lamps 3-5 lit, 3 and 5 in part; residue apart from the run
        (1.23320, 2.5e-3, 6),  # residue just past the partly lit end lamp
        (1.23395, 2.09e-3, None),  # real faint ends: lamp 3 lit 0.05 ms, lamp 6 0.04 ms
    ],
)
def test_faint_compression_residue_is_not_taken_for_light(t_start, exposure, stray_row):
    # H.264 leaves unlit lamps a few grey levels (here 4, 1.5 % of full) of a
    # neighbouring frame's light. A lamp that faint counts only just beyond an
    # end lamp lit the whole millisecond, where real faint ends are.
    t_mid = t_start + exposure / 2
    levels = noise_free_levels(t_mid, exposure)
    if stray_row is not None:
        levels[stray_row, 3] += 4.0
    reading = decode_levels(levels, exposure_s=exposure)
    assert abs(circular_error_ms(reading.time, t_mid)) < 1e-6
    assert reading.confidence > 0.95


def test_decode_stack_gives_each_frame_its_known_time_in_a_frozen_result():
    # Five frames of 2.5 ms exposure through carries and the 10 s wrap.
    mids = np.array([1.2345, 3.0999, 4.99995, 9.9995, 0.0007])
    exposure = 2.5e-3
    levels = np.stack([noise_free_levels(t, exposure) for t in mids])
    out = _decode_stack(levels, exposure, None)
    assert out.time.shape == out.confidence.shape == out.misfit.shape == (5,)
    assert out.fractions.shape == (5, 10, 4) and len(out.reason) == 5
    np.testing.assert_allclose(circular_error_ms(out.time, mids), 0.0, atol=1e-6)
    np.testing.assert_allclose(out.exposure_s, exposure)
    assert np.all(out.confidence > 0.95) and out.reason == [""] * 5
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.time = None
    # The public decoder gives the same, one LightReading per frame.
    readings = decode_level_stack(levels, exposure_s=exposure)
    assert [r.time for r in readings] == out.time.tolist()


def test_calibrated_fractions_are_the_exact_fractions():
    # Lamps unlit at 70, lit fully 260 above it (unclipped, as a calibrated
    # camera sees them): every fraction is the layout's, the saturated coarse
    # lamps by complement. 2.5 ms from 7.6541 s: no lamp lit under 1 %.
    t0, t1 = 7.6541, 7.6566
    truth = lamp_fractions(t0, t1)
    levels = np.minimum(70.0 + 260.0 * truth, 255.0)[None]
    calibration = LampCalibration(np.full((10, 4), 70.0), np.full((10, 4), 260.0), t1 - t0)
    fractions = _lit_fractions(levels, calibration)
    np.testing.assert_allclose(fractions[0], truth, atol=1e-12)


def test_read_thousandths_of_a_known_run():
    # [1.2332, 1.2357] s: thousandths lamps 3 (0.8 ms), 4 (1 ms) and 5 (0.7 ms).
    fractions = lamp_fractions(1.2332, 1.2357)[None, :, 3]
    run = read_thousandths(fractions, np.array([np.nan]))
    assert run.n_lit.tolist() == [3] and run.n_starts.tolist() == [1]
    assert run.estimate_ms[0] == pytest.approx(2.5)  # 1 / the interior lamp's fraction
    assert run.used_ms[0] == pytest.approx(2.5) and not run.guessed[0]
    assert run.phase_ms[0] == pytest.approx(4.45)  # mid-exposure 1.23445 s


def test_residue_apart_from_the_run_is_left_out_of_it():
    fractions = lamp_fractions(1.2332, 1.2357)[None, :, 3].copy()
    fractions[0, 8] = 0.015  # 1.5 % of full: compression residue
    run = thousandths_run(fractions, np.array([2.5]))
    assert np.nonzero(run[0])[0].tolist() == [3, 4, 5]
    # A lamp as bright as light counts wherever it is: the run is not one run then.
    fractions[0, 8] = 0.2
    assert np.nonzero(thousandths_run(fractions, np.array([2.5]))[0])[0].tolist() == [3, 4, 5, 8]


def test_two_lamps_and_no_exposure_known_is_at_most_half_trusted():
    # 1.5 ms lighting only two thousandths lamps: the exposure is a bound.
    reading = decode_levels(noise_free_levels(4.5672, 1.5e-3))
    assert reading.confidence <= 0.5
    assert "exposure unknown" in reading.reason
    known = decode_levels(noise_free_levels(4.5672, 1.5e-3), exposure_s=1.5e-3)
    assert abs(circular_error_ms(known.time, 4.5672)) < 1e-6 and known.confidence > 0.95


def test_dark_and_broken_thousandths_say_why():
    dark = noise_free_levels(2.3456, 4e-3)
    dark[:, 3] = 70.0
    split = noise_free_levels(2.3456, 4e-3)
    split[0, 3] = 200.0  # a lamp apart from the run 3-7 lit too
    readings = decode_level_stack(np.stack([dark, split]))
    assert all(np.isnan(r.time) and r.confidence == 0.0 for r in readings)
    assert [r.reason for r in readings] == ["thousandths column dark", "thousandths lamps lit are not consecutive"]


def test_decoders_reject_wrong_shapes_and_pass_empty_stacks():
    with pytest.raises(InputError, match=r"\(F, 10, 4\)"):
        decode_level_stack(np.zeros((3, 4, 10)))
    with pytest.raises(InputError, match=r"\(10, 4\)"):
        decode_levels(np.zeros(40))
    assert decode_level_stack(np.zeros((0, 10, 4))) == []
