"""A rolling-shutter camera's lights: each lamp decoded at its own rows' time, the readout estimated or given."""

import numpy as np
import pytest

from tests.tracker.lights.scenes import CORNERS, SHAPE, SPOTS, circular_error_ms
from tracker.errors import ConfigError, TimingError
from tracker.lights import LightReader, TimelineOptions, build_timeline, find_panel
from tracker.lights.layout import lamp_fractions, own_lamp_fractions
from tracker.lights.rolling import LampRows, decode_rolling_stack, thousandths_table
from tracker.render.panel import lamp_levels, panel_frames

RATE = 100.3
EXPOSURE = 0.25 / RATE
ROWS = LampRows(np.linspace(40.0, 215.0, 10)[:, None] + np.array([0.0, 2.0, 4.0, 6.0])[None], SHAPE[0])


def test_thousandths_table_is_the_exact_lit_time_of_each_lamps_own_window():
    phases = np.linspace(0.0, 9.99, 37)
    assert np.allclose(thousandths_table(phases, np.zeros(10), 2.5),
                       2.5 * lamp_fractions(3.2 + phases / 1000 - 1.25e-3, 3.2 + phases / 1000 + 1.25e-3)[..., 3])
    delta = 1000.0 * ROWS.offsets_s(0.8 / RATE)[:, 3]
    centre = 3.2 + phases[:, None, None] / 1000 + ROWS.offsets_s(0.8 / RATE)[None]
    exact = own_lamp_fractions(centre - EXPOSURE / 2, centre + EXPOSURE / 2)[..., 3] * 1000 * EXPOSURE
    assert np.allclose(thousandths_table(phases, delta, 1000 * EXPOSURE), exact, atol=1e-9)


def test_noise_free_lamps_decode_to_the_middle_rows_time():
    offsets = ROWS.offsets_s(0.8 / RATE)  # lamp rows 175 px apart: read 5.5 ms apart
    mids = 3.2075 + np.arange(60) / RATE  # phases 7.5 to 5.7 ms: the thousandths column lit (see the dark band below)
    centre = mids[:, None, None] + offsets[None]
    levels = np.minimum(lamp_levels(own_lamp_fractions(centre - EXPOSURE / 2, centre + EXPOSURE / 2)), 255.0)
    readings = decode_rolling_stack(levels, offsets, EXPOSURE)
    times = np.array([r.time for r in readings])
    sure = np.array([r.confidence for r in readings]) >= 0.5
    assert sure.sum() >= 50  # the rest misfit (a coarse digit misplaced at a straddle) and say so
    error = np.abs(circular_error_ms(times[sure], mids[sure]))
    # exact but for the 1 µs phase grid, and a lamp lit ~1 % of its window lost under the detection threshold
    assert np.median(error) < 0.001 and error.max() < 0.03
    # the global decoder reads the same lamps ms off or not at all
    from tracker.lights import decode_level_stack
    global_times = np.array([r.time for r in decode_level_stack(levels)])
    assert np.nanmax(np.abs(circular_error_ms(global_times, mids))) > 0.5


@pytest.fixture(scope="module")
def rolling_video():
    """80 frames of the test panel at 100.3 frames/s, readout 0.8 frame intervals, lamps ±8 % unlike."""
    mids = 3.2080 + np.arange(80) / RATE
    gain = np.random.default_rng(1).uniform(0.92, 1.08, (10, 4))
    frames = list(panel_frames(SHAPE, CORNERS, mids - EXPOSURE / 2, mids + EXPOSURE / 2, noise=2.0, spots=SPOTS,
                               gain=gain, seed=3, readout_s=0.8 / RATE))
    reader = LightReader(find_panel(frames[0]))
    for frame in frames:
        reader.add(frame)
    return reader, mids


def test_lamp_rows_follow_the_panel_down_the_image(rolling_video):
    reader, _ = rolling_video
    rows = reader.lamp_rows()
    assert rows.height == SHAPE[0]
    assert np.all(np.diff(rows.rows, axis=0) > 10.0)  # digit 0 on top, ~19 px a lamp here
    assert 20.0 < rows.rows.min() and rows.rows.max() < 230.0


def test_the_readout_is_estimated_from_the_panel_and_every_frame_timed(rolling_video):
    reader, mids = rolling_video
    timeline = build_timeline(reader.readings(), TimelineOptions(readout_s=None), lamp_rows=reader.lamp_rows())
    assert timeline.readout_source == "estimated" and timeline.image_height == SHAPE[0]
    assert timeline.readout_s == pytest.approx(0.8 / RATE, abs=0.15e-3)
    error = circular_error_ms(timeline.time, mids)
    assert np.all(np.isfinite(error)) and np.sqrt(np.mean(error**2)) < 0.05 and np.abs(error).max() < 0.1
    # as a global shutter none of these frames reads (the "0 of 440 frames")
    with pytest.raises(TimingError, match="readable in only 0 of 80"):
        build_timeline(reader.readings())


def test_a_given_readout_is_used_and_one_of_a_frame_interval_or_more_refused(rolling_video):
    reader, mids = rolling_video
    given = build_timeline(reader.readings(), TimelineOptions(readout_s=0.8 / RATE), lamp_rows=reader.lamp_rows())
    assert given.readout_source == "given" and given.readout_s == 0.8 / RATE
    assert np.sqrt(np.mean(circular_error_ms(given.time, mids) ** 2)) < 0.05
    with pytest.raises(ConfigError, match="frame interval"):
        build_timeline(reader.readings(), TimelineOptions(readout_s=1.05 / RATE), lamp_rows=reader.lamp_rows())
    with pytest.raises(ConfigError, match="lamp rows"):
        build_timeline(reader.readings(), TimelineOptions(readout_s=0.005))
    with pytest.raises(ConfigError, match="readout_s"):
        TimelineOptions(readout_s=-0.001)


def test_a_global_shutter_shows_no_readout_and_keeps_its_times():
    mids = 3.2 + np.arange(50) / 120.0
    frames = list(panel_frames(SHAPE, CORNERS, mids - 2.08e-3 / 2, mids + 2.08e-3 / 2, noise=2.0, spots=SPOTS,
                               gain=np.random.default_rng(2).uniform(0.92, 1.08, (10, 4)), seed=4))
    reader = LightReader(find_panel(frames[0]))
    for frame in frames:
        reader.add(frame)
    estimated = build_timeline(reader.readings(), TimelineOptions(readout_s=None), lamp_rows=reader.lamp_rows())
    plain = build_timeline(reader.readings())
    assert estimated.readout_s == 0.0 and estimated.readout_source == "estimated"
    assert plain.readout_s == 0.0 and plain.readout_source == ""
    np.testing.assert_array_equal(estimated.time, plain.time)
