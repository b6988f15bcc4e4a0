"""Tests of solver.timematch: TMAT01's linear time matching and the cubic method."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.errors import InputError
from solver.timematch import MIN_CUBIC_RUN, common_time_base, time_match


def test_common_time_base_has_no_drift():
    base = common_time_base(0.0, 100.0, 0.01)
    assert base.shape == (10001,)
    np.testing.assert_array_equal(base, np.arange(10001) * 0.01)
    assert base[-1] == 100.0


def test_common_time_base_aligned_to_clock_grid():
    base = common_time_base(1.5753, 1.6012, 0.01, aligned=True)
    np.testing.assert_allclose(base, [1.58, 1.59, 1.60], atol=0, rtol=1e-15)


def test_common_time_base_rejects_bad_step():
    with pytest.raises(InputError, match="step"):
        common_time_base(0.0, 1.0, 0.0)
    with pytest.raises(InputError, match="before start"):
        common_time_base(1.0, 0.0, 0.1)


def test_linear_is_exact_for_linear_motion_unsorted_irregular():
    rng = np.random.default_rng(1)
    times = np.sort(rng.uniform(0.0, 1.0, 60))
    times[0], times[-1] = 0.0, 1.0
    values = np.column_stack((3.0 + 2.0 * times, -1.0 * times))
    order = rng.permutation(times.size)
    base = common_time_base(0.0, 1.0, 0.013)
    out = time_match(times[order], values[order], base, max_gap=1.0)
    np.testing.assert_allclose(out, np.column_stack((3.0 + 2.0 * base, -base)), atol=1e-12)


def test_linear_matches_hand_computed_values():
    times = np.array([0.0, 0.01, 0.02])
    values = np.array([[0.0], [10.0], [40.0]])
    out = time_match(times, values, np.array([0.0025, 0.015, 0.02]), max_gap=0.05)
    np.testing.assert_allclose(out[:, 0], [2.5, 25.0, 40.0])


def test_never_extrapolates():
    times = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    values = times**2
    base = np.array([0.0, 0.05, 0.1, 0.5, 0.55])
    for method in ("linear", "cubic"):
        out = time_match(times, values, base, method=method, max_gap=0.2)
        assert np.isnan(out[[0, 1, 4]]).all()
        np.testing.assert_allclose(out[[2, 3]], [0.01, 0.25], atol=1e-12)


def test_gap_longer_than_max_gap_stays_nan_and_shorter_is_bridged():
    times = np.arange(0, 20) * 0.01
    values = np.sin(times)
    values[5] = np.nan  # one missing frame: 0.02 s gap
    values[10:14] = np.nan  # four missing frames: 0.05 s gap
    base = times + 0.005
    for method in ("linear", "cubic"):
        out = time_match(times, values, base, method=method, max_gap=0.03)
        inside_short = (base > 0.04) & (base < 0.06)
        inside_long = (base > 0.09) & (base < 0.14)
        assert np.isfinite(out[inside_short]).all()
        assert np.isnan(out[inside_long]).all()
        assert np.isfinite(out[(base > 0.14) & (base < 0.19)]).all()


def test_default_max_gap_bridges_one_missing_frame_only():
    times = np.arange(0, 30) * 0.01
    values = times.copy()
    values[5] = np.nan
    values[15:17] = np.nan
    out = time_match(times, values, times)
    assert np.isfinite(out[5])
    assert np.isnan(out[15:17]).all()


def test_columns_with_different_missing_patterns_are_matched_independently():
    times = np.arange(10) * 0.1
    values = np.column_stack((times, 2 * times, -times))
    values[3:7, 1] = np.nan
    out = time_match(times, values, times + 0.05, max_gap=0.15)
    assert np.isnan(out[2:6, 1]).all()
    np.testing.assert_allclose(out[:9, 0], times[:9] + 0.05, atol=1e-12)
    np.testing.assert_allclose(out[:9, 2], -(times[:9] + 0.05), atol=1e-12)
    assert np.isnan(out[9]).all()


def test_duplicate_times_are_averaged_and_nan_times_ignored():
    times = np.array([0.0, 0.1, 0.1, np.nan, 0.2])
    values = np.array([0.0, 1.0, 3.0, 99.0, 4.0])
    out = time_match(times, values, np.array([0.1, 0.15]), max_gap=0.2)
    np.testing.assert_allclose(out, [2.0, 3.0])


def test_cubic_is_exact_for_cubic_motion():
    times = np.arange(0, 12) * 0.01
    values = 5 * times**3 - 2 * times**2 + times
    base = common_time_base(0.0, 0.11, 0.0037)
    out = time_match(times, values, base, method="cubic", max_gap=0.02)
    np.testing.assert_allclose(out, 5 * base**3 - 2 * base**2 + base, atol=1e-13)


def test_short_run_falls_back_to_linear():
    times = np.arange(MIN_CUBIC_RUN - 1) * 0.01
    values = times**2
    base = np.array([0.005, 0.015])
    cubic = time_match(times, values, base, method="cubic", max_gap=0.02)
    linear = time_match(times, values, base, method="linear", max_gap=0.02)
    np.testing.assert_array_equal(cubic, linear)


@pytest.mark.parametrize(
    ("name", "motion"),
    [
        ("sinusoid 3 Hz", lambda t: 50.0 * np.sin(2 * np.pi * 3.0 * t)),
        ("parabola", lambda t: 0.5 * 981.0 * t**2),
    ],
)
def test_cubic_more_accurate_than_linear_under_acceleration(name, motion):
    rate = 100.0
    times = np.arange(0, 101) / rate
    base = common_time_base(0.02, 0.98, 1 / rate) + 0.37 / rate
    truth = motion(base)
    linear = time_match(times, motion(times), base, method="linear", max_gap=1.5 / rate)
    cubic = time_match(times, motion(times), base, method="cubic", max_gap=1.5 / rate)
    err_linear = np.sqrt(np.mean((linear - truth) ** 2))
    err_cubic = np.sqrt(np.mean((cubic - truth) ** 2))
    # measured ratios cubic/linear: sinusoid 7.0e-4, parabola 1.9e-12 (exact); demand 20x
    assert err_cubic < err_linear / 20, (name, err_linear, err_cubic)


def test_rejects_bad_inputs():
    with pytest.raises(InputError, match="method"):
        time_match(np.arange(3.0), np.arange(3.0), np.arange(3.0), method="quintic")
    with pytest.raises(InputError, match="rows like times"):
        time_match(np.arange(3.0), np.zeros((4, 2)), np.arange(3.0))
    with pytest.raises(InputError, match="max_gap"):
        time_match(np.arange(3.0), np.arange(3.0), np.arange(3.0), max_gap=-1.0)
    with pytest.raises(InputError, match="base_times"):
        time_match(np.arange(3.0), np.arange(3.0), np.array([np.nan]))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(["linear", "cubic"]),
    drop=st.floats(0.0, 0.5),
)
def test_property_nan_only_where_rules_say_and_values_bounded(seed, method, drop):
    rng = np.random.default_rng(seed)
    times = np.sort(rng.uniform(0.0, 1.0, 40))
    values = np.column_stack((np.cos(3 * times), times))
    values[rng.random(40) < drop] = np.nan
    base = rng.uniform(-0.1, 1.1, 50)
    max_gap = 0.08
    out = time_match(times, values, base, method=method, max_gap=max_gap)
    ok = np.isfinite(values[:, 0])
    t_ok = times[ok]
    for column in range(2):
        finite = np.isfinite(out[:, column])
        if t_ok.size == 0:
            assert not finite.any()
            continue
        right = np.searchsorted(t_ok, base, side="right")
        left_t = t_ok[np.clip(right - 1, 0, t_ok.size - 1)]
        right_t = t_ok[np.clip(right, 0, t_ok.size - 1)]
        exact = (right > 0) & (left_t == base)
        expected = exact | ((right > 0) & (right < t_ok.size) & (right_t - left_t <= max_gap))
        np.testing.assert_array_equal(finite, expected)
    # the second column is linear in time: both methods reproduce it exactly
    finite = np.isfinite(out[:, 1])
    np.testing.assert_allclose(out[finite, 1], base[finite], atol=1e-9)


# Per-observation times (a rolling shutter: each image row exposed at its own instant).


def _frames_and_rows(rng, n_frames, n_columns, drop):
    """Frame times (M,) of a 100 Hz camera with jitter, row offsets (M, K) s, and a missing mask."""
    frames = np.arange(n_frames) * 0.01 + rng.uniform(-1e-4, 1e-4, n_frames)
    offsets = rng.uniform(-0.004, 0.004, (n_frames, n_columns))  # ±0.4 frame: rows exposed apart
    missing = rng.random((n_frames, n_columns)) < drop
    return frames, offsets, missing


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), method=st.sampled_from(["linear", "cubic"]), drop=st.floats(0.0, 0.3))
def test_property_per_column_times_equal_to_the_rows_give_todays_result(seed, method, drop):
    rng = np.random.default_rng(seed)
    frames, _, missing = _frames_and_rows(rng, 30, 4, drop)
    values = rng.normal(0.0, 50.0, (30, 4))
    values[missing] = np.nan
    base = common_time_base(0.0, 0.3, 0.0073)
    shared = time_match(frames, values, base, method=method)
    per_column = time_match(np.repeat(frames[:, None], 4, axis=1), values, base, method=method)
    np.testing.assert_array_equal(per_column, shared)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), method=st.sampled_from(["linear", "cubic"]), drop=st.floats(0.0, 0.3))
def test_property_linear_motion_at_row_dependent_times_is_recovered_exactly(seed, method, drop):
    rng = np.random.default_rng(seed)
    frames, offsets, missing = _frames_and_rows(rng, 30, 6, drop)
    times = frames[:, None] + offsets
    slope, start = rng.normal(0.0, 500.0, 6), rng.normal(0.0, 100.0, 6)  # px/s, px
    values = start + slope * times
    values[missing] = np.nan
    base = common_time_base(0.0, 0.3, 0.0037)
    out = time_match(times, values, base, method=method, max_gap=1.0)
    truth = start + slope * base[:, None]
    finite = np.isfinite(out)
    np.testing.assert_allclose(out[finite], truth[finite], atol=1e-8)
    # each column is matched over its own span (gaps all bridged here), nothing more
    for k in range(6):
        t = times[~missing[:, k], k]
        if t.size >= 2:
            inside = (base >= t.min()) & (base <= t.max())
            np.testing.assert_array_equal(finite[:, k], inside)


def test_frame_times_would_leave_the_rolling_offset_in():
    # The same linear motion matched at its frame times (the global-shutter
    # model) is wrong by slope × offset; the per-observation times remove it.
    frames = np.arange(20) * 0.01
    times = frames + 0.003  # a target low in the image, exposed 3 ms after the reference row
    values = 200.0 * times
    base = np.array([0.05, 0.105])
    np.testing.assert_allclose(time_match(times[:, None], values[:, None], base)[:, 0], 200.0 * base, atol=1e-10)
    np.testing.assert_allclose(time_match(frames, values, base) - 200.0 * base, 0.6, atol=1e-10)


def test_per_column_times_of_another_shape_are_refused():
    with pytest.raises(InputError, match="shape of values"):
        time_match(np.zeros((3, 1)), np.zeros((3, 2)), np.arange(3.0))
    with pytest.raises(InputError, match=r"\(M,\) or \(M, K\)"):
        time_match(np.zeros((3, 2, 1)), np.zeros((3, 2)), np.arange(3.0))
