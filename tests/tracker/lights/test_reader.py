"""Reading a frame's time from its pixels: sampling the lamps, one frame and a video."""

import numpy as np
import pytest

from tests.tracker.lights.scenes import CORNERS, SHAPE, SPOTS, circular_error_ms, render
from tracker.lights import LightReader, build_timeline, find_panel, read_frame_time, sample_lamp_levels
from tracker.lights.layout import lamp_fractions
from tracker.render.panel import draw_panel, lamp_levels, panel_frames


@pytest.mark.parametrize(
    "t_mid",
    [
        1.2345,  # plain
        3.0115,  # exposure straddles a hundredths change (3.0095-3.0135)
        3.1000,  # straddles a tenths change
        4.9999,  # straddles the seconds change
        9.9990,  # straddles the 10 s wrap (clock back to 0)
        0.0011,  # just after the wrap
    ],
)
def test_read_frame_time_through_carries_and_wrap(panel, t_mid):
    exposure = 0.004
    frame = render(t_mid, exposure, noise=5.0, seed=4)[0]
    reading = read_frame_time(frame, panel)
    assert reading.confidence > 0.8, reading.reason
    assert abs(circular_error_ms(reading.time, t_mid % 10.0)) < 0.1
    assert reading.exposure_estimate_s == pytest.approx(exposure, rel=0.03)
    # lamps lit for most of the exposure saturate, as real ones do
    truth = lamp_fractions(t_mid - exposure / 2, t_mid + exposure / 2)
    assert np.all(reading.levels[truth > 0.8] >= 250)


def test_straddle_shows_two_partly_lit_lamps(panel):
    frame = render(3.1003, 0.004, seed=5)[0]  # exposure 3.0983-3.1023 s
    reading = read_frame_time(frame, panel)
    lit = reading.fractions > 0.05
    assert lit[:, 1].sum() == 2 and lit[:, 2].sum() == 2  # tenths and hundredths straddle
    np.testing.assert_allclose(reading.fractions[[0, 1], 1], [1.7 / 4, 2.3 / 4], atol=0.03)
    assert lit[:, 3].sum() == 5  # one more than the 4 whole ms the exposure spans


def test_glint_on_a_lamp_gives_low_confidence_and_names_the_column(panel):
    t_mid = 2.3456
    image = render(t_mid, 0.004, seed=6)[0].astype(np.float32)
    # a reflection saturates an unlit tenths lamp (digit 7)
    u, v = panel.centres[7, 1]
    vv, uu = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    image[(uu - u) ** 2 + (vv - v) ** 2 <= panel.radius**2] = 255.0
    reading = read_frame_time(image, panel)
    assert reading.confidence < 0.5
    assert "tenths" in reading.reason


def test_h264_video_reads_every_frame(tmp_path):
    # x264 CRF 18 `veryfast`, yuv420p, as many lab cameras write: just-lit
    # lamps read ~244-250, not 255, and unlit thousandths lamps keep a few
    # grey levels of their neighbouring frames' light; neither may cost a frame.
    pytest.importorskip("imageio_ffmpeg")
    from tracker.video import VideoReader, VideoWriter

    rate, exposure = 120.0, 2.5e-3
    mids = 3.2 + np.arange(150) / rate
    gain = np.random.default_rng(1).uniform(0.92, 1.08, size=(10, 4))
    frames = panel_frames(
        SHAPE, CORNERS, mids - exposure / 2, mids + exposure / 2, noise=2.0, spots=SPOTS, gain=gain, seed=9
    )
    path = tmp_path / "cam.mkv"
    with VideoWriter(path, SHAPE[1], SHAPE[0], rate, codec="H264") as writer:
        for frame in frames:
            writer.write(frame)
    reader = None
    with VideoReader(path) as video:
        for _, grey in video.frames():
            if reader is None:
                reader = LightReader(find_panel(grey))
            reader.add(grey)
    timeline = build_timeline(reader.readings())
    assert np.all(timeline.flag == "")
    error_ms = circular_error_ms(timeline.reading, mids)
    assert np.sqrt(np.mean(error_ms**2)) < 0.1 and np.abs(error_ms).max() < 0.2


def test_reader_batch_equals_single_frame_reads(panel):
    mids = 8.1 + np.arange(6) / 100.0
    frames = render(mids, 0.005, seed=8)
    reader = LightReader(panel)
    for frame in frames:
        reader.add(frame)
    batch = reader.readings()
    single = [read_frame_time(f, panel) for f in frames]
    np.testing.assert_allclose([r.time for r in batch], [r.time for r in single], atol=1e-12)
    np.testing.assert_array_equal(sample_lamp_levels(frames[0], panel), single[0].levels)


def test_draw_then_sample_levels_match_the_model(panel):
    image = np.full(SHAPE, 60.0, np.float32)
    t0, t1 = 6.5432, 6.5472
    draw_panel(image, CORNERS, t0, t1)
    levels = sample_lamp_levels(np.clip(image, 0, 255), panel)
    np.testing.assert_allclose(levels, np.minimum(lamp_levels(lamp_fractions(t0, t1)), 255.0), atol=2.0)
