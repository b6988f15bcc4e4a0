"""Tests of solver.filtering: zero-lag Butterworth per run, and Winter's residual analysis."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.errors import InputError
from solver.filtering import (
    MIN_FILTER_RUN,
    butterworth_filter,
    contiguous_runs,
    residual_analysis,
    residual_analysis_cutoff,
    single_pass_cutoff,
)

RATE = 100.0


def _steady_gain(frequency_hz, cutoff_hz, **options):
    """Amplitude ratio of a long sinusoid through the filter, measured in its middle."""
    t = np.arange(0, 20, 1 / RATE)
    x = np.sin(2 * np.pi * frequency_hz * t)
    y = butterworth_filter(x, RATE, cutoff_hz, **options)
    middle = slice(500, -500)
    return np.sqrt(2 * np.mean(y[middle] ** 2)), x[middle], y[middle]


def test_winter_correction_factor_for_second_order():
    # Winter: the single pass of a 2nd-order filter run twice is designed at fc / 0.802
    assert single_pass_cutoff(1.0, 10000.0, 2) == pytest.approx(1.0 / 0.802, rel=2e-3)


def test_double_pass_is_minus_3db_at_the_cutoff_with_correction():
    gain, _, _ = _steady_gain(6.0, 6.0)
    assert gain == pytest.approx(1 / np.sqrt(2), abs=2e-3)


def test_without_correction_double_pass_is_minus_6db_at_the_cutoff():
    gain, _, _ = _steady_gain(6.0, 6.0, double_pass_correction=False)
    assert gain == pytest.approx(0.5, abs=2e-3)


def test_zero_lag():
    _, x, y = _steady_gain(2.0, 6.0)
    lags = np.arange(-5, 6)
    corr = [np.dot(np.roll(y, k), x) for k in lags]
    assert lags[int(np.argmax(corr))] == 0
    np.testing.assert_allclose(y / np.max(np.abs(y)), x / np.max(np.abs(x)), atol=2e-3)


def test_constant_passes_unchanged_and_ramp_away_from_the_ends():
    t = np.arange(200) / RATE
    data = np.column_stack((np.full(200, 7.5), 3.0 * t - 1.0))
    out = butterworth_filter(data, RATE, 6.0)
    np.testing.assert_allclose(out[:, 0], 7.5, atol=1e-12)
    # the filter's start-up transient bends a ramp near the ends only (measured 4.6e-3 at the ends)
    np.testing.assert_allclose(out[40:-40, 1], data[40:-40, 1], atol=1e-6)
    np.testing.assert_allclose(out[:, 1], data[:, 1], atol=1e-2)


def test_gaps_stay_gaps_and_runs_are_filtered_independently():
    rng = np.random.default_rng(3)
    x = rng.normal(0, 1, 120)
    with_gap = x.copy()
    with_gap[50:55] = np.nan
    out = butterworth_filter(with_gap, RATE, 8.0)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(with_gap))
    np.testing.assert_allclose(out[:50], butterworth_filter(x[:50], RATE, 8.0), atol=1e-12)
    np.testing.assert_allclose(out[55:], butterworth_filter(x[55:], RATE, 8.0), atol=1e-12)


def test_short_runs_use_short_padding_and_tiniest_are_left_unfiltered():
    rng = np.random.default_rng(4)
    x = rng.normal(0, 1, 40)
    x[5] = np.nan  # run [0, 5): 5 samples, below the default padlen of 9
    x[8] = np.nan  # run [6, 8): 2 samples, too short
    out, unfiltered = butterworth_filter(x, RATE, 10.0, return_unfiltered=True)
    np.testing.assert_array_equal(unfiltered, np.isin(np.arange(40), [6, 7]))
    np.testing.assert_array_equal(out[6:8], x[6:8])
    assert not np.allclose(out[:5], x[:5])
    assert np.isfinite(out[:5]).all()
    assert MIN_FILTER_RUN == 3


def test_columns_with_different_gaps():
    rng = np.random.default_rng(5)
    data = rng.normal(0, 1, (80, 3))
    data[10:20, 1] = np.nan
    out = butterworth_filter(data, RATE, 5.0)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(data))
    np.testing.assert_allclose(out[:, 0], butterworth_filter(data[:, 0], RATE, 5.0), atol=1e-12)


@pytest.mark.parametrize("cutoff", [0.0, -1.0, 50.0, 60.0, np.nan])
def test_invalid_cutoff_names_the_allowed_range(cutoff):
    with pytest.raises(InputError, match=r"outside \(0, 50\) Hz"):
        butterworth_filter(np.zeros(50), RATE, cutoff)


def test_rejects_inf_and_bad_shapes():
    with pytest.raises(InputError, match="inf"):
        butterworth_filter(np.array([0.0, np.inf, 1.0]), RATE, 5.0)
    with pytest.raises(InputError, match="shape"):
        butterworth_filter(np.zeros((3, 3, 3)), RATE, 5.0)


def test_contiguous_runs():
    runs = contiguous_runs(np.array([True, True, False, True, False, False, True]))
    np.testing.assert_array_equal(runs, [[0, 2], [3, 4], [6, 7]])
    assert contiguous_runs(np.zeros(4, dtype=bool)).shape == (0, 2)


def _band_limited(seed, t):
    """Sum of sinusoids from 0.7 to 4.8 Hz: bandwidth 5 Hz."""
    rng = np.random.default_rng(seed)
    freqs = np.array([0.7, 1.3, 2.1, 3.4, 4.8])
    amps = rng.uniform(1.0, 3.0, freqs.size)
    phases = rng.uniform(0, 2 * np.pi, freqs.size)
    return (amps[:, None] * np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None])).sum(axis=0)


@pytest.mark.parametrize("sigma", [0.05, 0.5])
def test_residual_analysis_on_known_bandwidth(sigma):
    t = np.arange(0, 5, 1 / RATE)
    truth = _band_limited(10, t)
    noisy = truth + np.random.default_rng(11).normal(0, sigma, t.size)
    analysis = residual_analysis(noisy, RATE, cutoffs=np.linspace(0.5, 45.0, 90))
    # the intercept of the noise line estimates the noise RMS
    assert analysis.intercept == pytest.approx(sigma, rel=0.15)
    # the cutoff is above the 4.8 Hz signal content and well below Nyquist
    assert 5.0 < analysis.cutoff < 15.0
    filtered = butterworth_filter(noisy, RATE, analysis.cutoff)
    rms_raw = np.sqrt(np.mean((noisy - truth) ** 2))
    rms_filtered = np.sqrt(np.mean((filtered - truth) ** 2))
    assert rms_filtered < 0.8 * rms_raw


def test_residual_analysis_cutoff_matches_the_analysis():
    t = np.arange(0, 3, 1 / RATE)
    noisy = _band_limited(12, t) + np.random.default_rng(13).normal(0, 0.2, t.size)
    grid = np.linspace(0.5, 45.0, 60)
    assert residual_analysis_cutoff(noisy, RATE, cutoffs=grid) == residual_analysis(noisy, RATE, cutoffs=grid).cutoff


def test_residual_analysis_rejects_short_data():
    with pytest.raises(InputError, match="at least 30"):
        residual_analysis_cutoff(np.zeros(10), RATE)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cutoff=st.floats(0.5, 45.0), n_gaps=st.integers(0, 4))
def test_property_nan_in_nan_out_and_finite_elsewhere(seed, cutoff, n_gaps):
    rng = np.random.default_rng(seed)
    data = rng.normal(0, 1, (60, 2))
    for start in rng.integers(0, 60, n_gaps):
        data[start:start + rng.integers(1, 6), :] = np.nan
    out = butterworth_filter(data, RATE, cutoff)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(data))


def test_residual_analysis_of_columns_equals_each_column_alone():
    rng = np.random.default_rng(7)
    t = np.arange(400) / 100.0
    data = np.column_stack([np.sin(2 * np.pi * f * t) for f in (1.0, 2.5, 4.0)])
    data += rng.normal(0, 0.05, data.shape)
    together = residual_analysis(data, 100.0)
    for k in range(3):
        alone = residual_analysis(data[:, k], 100.0)
        assert together.cutoff[k] == pytest.approx(alone.cutoff, rel=1e-12)
        np.testing.assert_allclose(together.residuals[:, k], alone.residuals, rtol=1e-12)


def _filtered_column_by_column(data, rate_hz, cutoff_hz):
    """The filter as scipy gives it run by run of one column at a time (the reference the batch must equal)."""
    from scipy.signal import sosfiltfilt

    from solver.filtering import _default_padlen, _design

    sos = _design(rate_hz, cutoff_hz, 2, True, "reference")
    default = _default_padlen(sos)
    out = data.copy()
    for k in range(data.shape[1]):
        for start, stop in contiguous_runs(np.isfinite(data[:, k])):
            n = stop - start
            if n >= MIN_FILTER_RUN:
                out[start:stop, k] = sosfiltfilt(sos, data[start:stop, k], padlen=default if n > default else n - 1)
    return out


def _gappy(seed, shape=(300, 7)):
    """Noisy curves with NaN gaps of every kind: long and short runs, runs of 1–12 samples, a whole-NaN edge."""
    rng = np.random.default_rng(seed)
    t = np.arange(shape[0]) / RATE
    data = np.column_stack([np.sin(2 * np.pi * rng.uniform(0.5, 5) * t + rng.uniform(0, 6))
                            for _ in range(shape[1])]) * rng.uniform(1, 50, shape[1])
    data += rng.normal(0, 0.2, shape)
    for k in range(shape[1]):
        for _ in range(rng.integers(0, 8)):
            start = rng.integers(0, shape[0])
            data[start:start + rng.integers(1, 25), k] = np.nan
    data[:rng.integers(1, 12), 0] = np.nan
    data[[40, 42, 44, 47, 51, 56, 62, 69, 77, 86, 96], 1] = np.nan  # runs of 1, 1, 2, ... 9 samples
    return data


@pytest.mark.parametrize("seed", range(6))
def test_every_run_filtered_at_once_is_bit_for_bit_scipy_run_by_run(seed):
    data = _gappy(seed)
    for cutoff in (0.9, 6.0, 31.0, 45.0):
        batched = butterworth_filter(data, RATE, cutoff)
        reference = _filtered_column_by_column(data, RATE, cutoff)
        assert batched.tobytes() == reference.tobytes()


@pytest.mark.parametrize("seed", range(4))
def test_residual_analysis_is_bit_for_bit_the_column_by_column_filters(seed):
    """The cut-offs chosen and the residuals are those of filtering each coordinate alone, to the bit."""
    data = _gappy(seed, (400, 9))
    trial = np.linspace(0.02, 0.9, 45) * RATE / 2
    got = residual_analysis(data, RATE, cutoffs=trial)
    finite = np.isfinite(data)
    residuals = np.empty((trial.size, data.shape[1]))
    for i, f in enumerate(trial):  # the analysis as it was written, with the reference filter
        difference = np.where(finite, data - _filtered_column_by_column(data, RATE, f), 0.0)
        residuals[i] = np.sqrt((difference**2).sum(axis=0) / finite.sum(axis=0))
    assert got.residuals.tobytes() == residuals.tobytes()
    in_tail = (trial >= 0.4 * RATE / 2) & (trial <= 0.8 * RATE / 2)
    slope, intercept = np.polyfit(trial[in_tail], residuals[in_tail], 1)
    assert got.intercept.tobytes() == intercept.tobytes()
    from solver.filtering import _first_crossing

    chosen = np.array([_first_crossing(trial, residuals[:, k], intercept[k]) for k in range(data.shape[1])])
    assert got.cutoff.tobytes() == chosen.tobytes()
