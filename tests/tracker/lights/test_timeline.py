"""Per-camera timelines: line fit, segments, wrap, drops, duplicates, misreadings."""

import dataclasses
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.tracker.lights.scenes import CORNERS, SHAPE, SPOTS, assert_times, camera_times, synthetic_readings
from tracker.errors import ConfigError, TimingError
from tracker.lights import LightReader, TimelineOptions, build_timeline, decode_level_stack, find_panel
from tracker.lights.layout import lamp_fractions
from tracker.render.panel import draw_panel, lamp_levels, panel_frames


@settings(max_examples=25, deadline=None)
@given(
    start=st.floats(min_value=0.0, max_value=9.99),
    rate=st.floats(min_value=50.0, max_value=130.0),
    # From 2.1 ms every frame lights three thousandths lamps, so the exposure
    # is measured even when the rate divides the clock and the phase never
    # changes (shorter exposures: test_short_exposure_is_fitted_from_the_grid).
    exposure=st.floats(min_value=2.1e-3, max_value=7.0e-3),
    drop=st.sets(st.integers(5, 55), max_size=3),
    duplicate=st.sets(st.integers(5, 55), max_size=3),
)
def test_timeline_recovers_every_slot_of_a_clean_camera(start, rate, exposure, drop, duplicate):
    duplicate = duplicate - drop
    mids = camera_times(start, rate, 60, drop=drop, duplicate=duplicate)
    timeline = build_timeline(synthetic_readings(mids, exposure, noise=0.5))
    assert np.all(np.isfinite(timeline.time))
    assert_times(timeline.time, mids)
    assert len(timeline.segments) == 1
    assert timeline.segments[0].rate == pytest.approx(rate, rel=1e-4)
    assert timeline.segments[0].n_dropped == len(drop)
    assert timeline.segments[0].n_duplicated == len(duplicate)
    assert set(timeline.flag) <= {"", "dropped-before", "duplicate"}
    # drop flags sit on the frame after each dropped slot
    slots = np.round((mids - start) * rate).astype(int)
    expected_drop = np.r_[False, np.diff(slots) > 1]
    np.testing.assert_array_equal(timeline.flag == "dropped-before", expected_drop)


def test_wrap_is_unwrapped_forward_from_the_first_reading():
    mids = camera_times(9.8, 100.0, 50)  # crosses 10 s at the 21st frame
    timeline = build_timeline(synthetic_readings(mids, 0.004, noise=0.5))
    np.testing.assert_allclose(timeline.time, mids, atol=0.05e-3)
    assert timeline.time[-1] > 10.0
    assert np.all(np.diff(timeline.time) > 0)


def test_clock_jump_starts_a_new_segment():
    first = camera_times(2.5, 100.0, 30)
    second = camera_times(7.3217, 100.0, 30)  # camera stopped; clock moved on 4.5 s
    mids = np.r_[first, second]
    timeline = build_timeline(synthetic_readings(mids, 0.004, noise=0.5))
    assert len(timeline.segments) == 2
    np.testing.assert_array_equal(timeline.segment, np.r_[np.zeros(30), np.ones(30)])
    np.testing.assert_allclose(timeline.time, mids, atol=0.05e-3)
    assert timeline.segments[1].offset == pytest.approx(7.3217, abs=1e-5)


def test_random_misreadings_are_all_flagged():
    rng = np.random.default_rng(11)
    mids = camera_times(4.0, 100.0, 80)
    readings = synthetic_readings(mids, 0.005, noise=0.5)
    bad = rng.choice(np.arange(80), size=8, replace=False)
    wrong = synthetic_readings(rng.uniform(0.0, 10.0, size=8), 0.005, noise=0.5, seed=2)
    for index, reading in zip(bad, wrong):
        readings[index] = reading
    timeline = build_timeline(readings)
    assert np.all(timeline.flag[bad] != "")
    assert np.all(timeline.flag[np.setdiff1d(np.arange(80), bad)] == "")
    # every frame still gets its true time, from the fitted grid
    np.testing.assert_allclose(timeline.time, mids, atol=0.05e-3)


def test_misread_one_slot_off_is_not_taken_for_a_duplicate():
    # A hundredths lamp misread by one digit at 100 frames/s lands on the
    # neighbouring slot; the lamp levels differ from the twin's, so it is flagged.
    mids = camera_times(1.0, 100.0, 40)
    readings = synthetic_readings(mids, 0.004, noise=0.5)
    readings[20] = synthetic_readings(np.array([mids[20] - 0.01]), 0.004, noise=0.5, seed=5)[0]
    timeline = build_timeline(readings)
    assert timeline.flag[20] == "misread"
    assert timeline.flag[21] == ""
    np.testing.assert_allclose(timeline.time, mids, atol=0.05e-3)


def test_short_exposure_is_fitted_from_the_grid():
    # 0.4 ms: never three thousandths lamps, so the exposure comes from the fit.
    mids = camera_times(3.3, 97.3, 60)
    timeline = build_timeline(synthetic_readings(mids, 0.4e-3, noise=0.5))
    assert timeline.exposure_s == pytest.approx(0.4e-3, abs=0.03e-3)
    error_ms = (timeline.time - mids) * 1000
    assert np.sqrt(np.mean(error_ms**2)) < 0.2 and np.abs(error_ms).max() < 0.5


def test_unreadable_lights_raise_a_timing_error():
    dark = decode_level_stack(np.full((30, 10, 4), 40.0))
    with pytest.raises(TimingError, match="readable in only 0 of 30 frames"):
        build_timeline(dark)


def test_unreadable_frames_are_timed_from_their_neighbours():
    mids = camera_times(6.0, 100.0, 40)
    readings = synthetic_readings(mids, 0.004, noise=0.5)
    dark = decode_level_stack(np.full((1, 10, 4), 40.0))[0]
    readings[10] = readings[11] = dark
    timeline = build_timeline(readings)
    assert list(timeline.flag[[10, 11]]) == ["unreadable", "unreadable"]
    np.testing.assert_allclose(timeline.time, mids, atol=0.05e-3)
    assert np.all(timeline.confidence[[10, 11]] <= 0.5)


def compressed_levels(mids, exposure, residue_level, *, seed=0):
    """Lamp levels as an H.264 decoder (x264, yuv420p) leaves them.

    Half the clipped lamps read 244-250 instead of 255 (a lamp just lit is
    coded as a large residual whose quantised DC falls short of white), and
    every frame has one unlit thousandths lamp ``residue_level`` (scalar or
    (F,)) grey levels high, residue of a neighbouring frame that lit it: in
    even frames just past the run's end (partly lit), in odd frames one lamp
    further on. Returns the levels (F, 10, 4) and the row of each frame's
    residue.
    """
    rng = np.random.default_rng(seed)
    fractions = lamp_fractions(mids - exposure / 2, mids + exposure / 2)
    gain = rng.uniform(0.92, 1.08, size=(10, 4))
    levels = lamp_levels(fractions, gain) + rng.normal(0.0, 0.5, fractions.shape)
    short = (levels >= 255.0) & (rng.random(levels.shape) < 0.5)
    levels = np.where(short, rng.uniform(244.0, 250.0, levels.shape), np.minimum(levels, 255.0))
    lit = fractions[:, :, 3] > 0
    end = np.argmax(lit & ~np.roll(lit, -1, axis=1), axis=1)
    residue = (end + 1 + np.arange(len(mids)) % 2) % 10
    levels[np.arange(len(mids)), residue, 3] += residue_level
    return levels, residue


# Residue of 4 grey levels (1.5 % of full) as x264 CRF 18 leaves; or, as
# coarser compression does, 12 (4.6 %, above the faint-lamp rule) in every
# third frame: the floor learned over the video takes it.
@pytest.mark.parametrize("coarser", [False, True])
def test_compression_artefacts_cost_no_frame_and_hide_no_misreading(coarser):
    # Seen on H.264 video: fully lit lamps read 248 and were taken as lit 65 %
    # of the exposure; a faint unlit thousandths lamp split or stretched the run.
    rate, exposure = 120.0, 2.5e-3
    mids = camera_times(2.3, rate, 120)
    residue_level = np.where(coarser & (np.arange(mids.size) % 3 == 0), 12.0, 4.0)
    levels, residue = compressed_levels(mids, exposure, residue_level)
    timeline = build_timeline(decode_level_stack(levels))
    assert np.all(timeline.flag == "")
    assert_times(timeline.reading, mids, atol=0.02e-3)
    assert timeline.exposure_s == pytest.approx(exposure, rel=0.01)
    # What is not compression residue is still flagged: a reflection adding
    # 12 % of full brightness to an unlit thousandths lamp, a shadow dimming
    # a lit seconds lamp to 60 %.
    glint, shadow = [30, 71], [52, 95]
    levels[glint, residue[glint], 3] += 30.0
    digit = np.floor(mids[shadow]).astype(int) % 10
    levels[shadow, digit, 0] = 70.0 + 0.6 * 260.0  # lit 60 % as seen by a gain-1 lamp
    timeline = build_timeline(decode_level_stack(levels))
    assert np.all(timeline.flag[glint + shadow] != "")
    assert np.all(np.delete(timeline.flag, glint + shadow) == "")


def test_rendered_video_with_every_hazard():
    """Perspective, distractor spots, noise σ = 5, saturation, lamps ±8 % unlike,
    the 10 s wrap, a dropped and a duplicated frame, a clock jump, glints and a
    wrong panel."""
    rate, exposure = 100.3, 0.0047
    first = camera_times(9.62, rate, 40, drop={20}, duplicate={30})
    second = camera_times(13.1234, rate, 30)  # restarted: 3.1 s later, past the wrap
    mids = np.r_[first, second]
    gain = np.random.default_rng(9).uniform(0.92, 1.08, size=(10, 4))
    frames = list(
        panel_frames(
            SHAPE, CORNERS, mids - exposure / 2, mids + exposure / 2, noise=5.0, spots=SPOTS, gain=gain, seed=3
        )
    )
    duplicate = int(np.nonzero(np.diff(mids) == 0)[0][0]) + 1
    frames[duplicate] = frames[duplicate - 1].copy()  # a repeated frame is the same image
    panel = find_panel(frames[0])
    corrupted = []
    # glints: a reflection saturating an unlit tenths or hundredths lamp; a
    # shadow over the lit seconds lamp
    def digit(index, column):
        return int(np.floor(mids[index] * 10**column)) % 10

    hazards = {
        12: ((digit(12, 1) + 3) % 10, 1, 255.0),
        47: ((digit(47, 2) + 5) % 10, 2, 255.0),
        58: (digit(58, 0), 0, 20.0),
    }
    for index, (row, col, value) in hazards.items():
        image = frames[index].astype(np.float32)
        u, v = panel.centres[row, col]
        vv, uu = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
        image[(uu - u) ** 2 + (vv - v) ** 2 <= (1.2 * panel.radius) ** 2] = value
        frames[index] = image.astype(np.uint8)
        corrupted.append(index)
    # a whole panel showing another time (e.g. a frame from elsewhere)
    image = frames[63].astype(np.float32)
    draw_panel(image, CORNERS, mids[63] + 0.1234 - exposure / 2, mids[63] + 0.1234 + exposure / 2)
    frames[63] = np.clip(image, 0, 255).astype(np.uint8)
    corrupted.append(63)

    reader = LightReader(panel)
    for frame in frames:
        reader.add(frame)
    timeline = build_timeline(reader.readings())

    error_ms = (timeline.time - mids) * 1000.0
    assert np.all(np.isfinite(timeline.time))  # every frame timed
    assert np.sqrt(np.mean(error_ms**2)) <= 0.2
    assert np.abs(error_ms).max() <= 0.5
    assert np.all(timeline.flag[corrupted] != "")  # no misreading unflagged
    assert len(timeline.segments) == 2
    assert timeline.flag[duplicate] == "duplicate"
    assert timeline.flag[20] == "dropped-before"
    assert timeline.exposure_s == pytest.approx(exposure, rel=0.02)
    for segment in timeline.segments:
        assert segment.rate == pytest.approx(rate, rel=2e-4)
        assert segment.rms_ms < 0.1
    assert timeline.time[0] == pytest.approx(9.62, abs=0.2e-3)


@pytest.mark.parametrize("covered", [range(30, 38), range(26, 30), range(29, 31)])
def test_unreadable_frames_at_a_clock_jump_get_no_time(covered):
    """Frames whose lights are covered around a segment break could belong to either clock: no time, never a borrowed one."""
    first = camera_times(2.5, 100.0, 30)
    second = camera_times(7.3217, 100.0, 30)
    mids = np.r_[first, second]
    readings = synthetic_readings(mids, 0.004, noise=0.5)
    dark = decode_level_stack(np.full((1, 10, 4), 40.0))[0]
    for f in covered:
        readings[f] = dark
    timeline = build_timeline(readings)
    untimed = np.zeros(len(mids), bool)
    untimed[list(covered)] = True
    assert np.isnan(timeline.time[untimed]).all() and np.all(timeline.confidence[untimed] == 0)
    assert all(flag == "unreadable" for flag in timeline.flag[untimed])
    np.testing.assert_allclose(timeline.time[~untimed], mids[~untimed], atol=0.05e-3)


def test_default_options_are_valid_and_frozen():
    options = TimelineOptions()
    assert (options.tolerance_s, options.confirm, options.max_dropped) == (0.3e-3, 3, 25)
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.confirm = 5


@pytest.mark.parametrize(
    "field, value",
    [
        ("nominal_fps", 0.0),
        ("nominal_fps", float("nan")),
        ("tolerance_s", -1e-3),
        ("tolerance_s", float("inf")),
        ("min_confidence", 1.5),
        ("min_confidence", "high"),
        ("confirm", 0),
        ("confirm", 2.5),
        ("confirm", True),
        ("max_dropped", -1),
        ("duplicate_ratio", -0.1),
        ("recalibrate", 1),
    ],
)
def test_out_of_range_options_are_refused_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=rf"TimelineOptions\.{field} is {re.escape(repr(value))}; give "):
        TimelineOptions(**{field: value})


def test_nominal_rate_times_a_camera_whose_every_other_frame_is_unreadable():
    # No two consecutive frames read their lights: the rate cannot be
    # measured, and the nominal rate, if given, stands in.
    mids = camera_times(4.2, 100.0, 40)
    readings = synthetic_readings(mids, 0.004, noise=0.5)
    dark = decode_level_stack(np.full((1, 10, 4), 40.0))[0]
    for f in range(1, 40, 2):
        readings[f] = dark
    with pytest.raises(TimingError, match="cannot tell the frame rate"):
        build_timeline(readings)
    timeline = build_timeline(readings, TimelineOptions(nominal_fps=100.0))
    assert_times(timeline.time, mids)
    assert np.all(timeline.flag[1::2] == "unreadable") and np.all(timeline.flag[::2] == "")


def test_a_looser_tolerance_accepts_a_reading_the_default_flags():
    mids = camera_times(6.1, 100.0, 40)
    readings = synthetic_readings(mids, 0.004, noise=0.5)
    shifted = synthetic_readings(mids[[17]] + 0.5e-3, 0.004, noise=0.5)[0]  # read 0.5 ms late
    readings[17] = shifted
    assert build_timeline(readings).flag[17] == "misread"
    loose = build_timeline(readings, TimelineOptions(tolerance_s=1e-3))
    assert loose.flag[17] == "" and loose.residual_ms[17] == pytest.approx(0.5, abs=0.05)
