"""Finding the timing-light panel and reading a frame's time, against exact truth."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.errors import TimingError
from tracker.lights import (
    LightReader,
    PanelLocation,
    decode_levels,
    find_panel,
    learn_lamp_calibration,
    panel_mask,
    read_frame_time,
    redecode,
    sample_lamp_levels,
)
from tracker.lights.layout import board_to_image, lamp_centres_board, lamp_fractions
from tracker.render.panel import draw_panel, lamp_levels, panel_frames

SHAPE = (256, 320)
# The board in perspective: a trapezoid, tilted a little.
CORNERS = np.array([[120.0, 30.0], [185.0, 42.0], [182.0, 228.0], [117.0, 215.0]])
SPOTS = [(40, 40), (60, 200), (250, 100), (270, 220), (205, 130), (100, 120)]


def true_centres(corners):
    homography = board_to_image(corners)
    board = lamp_centres_board()
    h = board @ homography[:, :2].T + homography[:, 2]
    return h[..., :2] / h[..., 2:]


def render(t_mid, exposure, *, corners=CORNERS, noise=2.0, seed=0, shape=SHAPE):
    t_mid = np.atleast_1d(t_mid)
    return list(
        panel_frames(
            shape, corners, t_mid - exposure / 2, t_mid + exposure / 2, noise=noise, spots=SPOTS, seed=seed
        )
    )


def circular_error_ms(time, truth):
    return (np.mod(np.asarray(time) - np.asarray(truth) + 5.0, 10.0) - 5.0) * 1000.0


@pytest.fixture(scope="module")
def panel():
    return find_panel(render(1.2345, 0.004, seed=1)[0])


def test_find_panel_in_perspective_among_bright_spots(panel):
    np.testing.assert_allclose(panel.centres, true_centres(CORNERS), atol=0.3)
    np.testing.assert_allclose(panel.corners, CORNERS, atol=0.6)
    # lamp radius 10 of 330 board units over ~180 px of board height
    assert 4.5 < panel.radius < 5.5
    assert panel.residual_px < 0.3


@pytest.mark.parametrize("scale", [0.45, 1.25])
def test_find_panel_small_and_large(scale):
    centre = np.array([150.0, 128.0])
    corners = (CORNERS - centre) * scale + centre
    frame = render(3.21, 0.005, corners=corners, noise=3.0, seed=2)[0]
    found = find_panel(frame)
    pitch = 30.0 * scale * 186.0 / 330.0
    np.testing.assert_allclose(found.centres, true_centres(corners), atol=0.08 * pitch + 0.1)


def test_find_panel_with_the_camera_rolled_20_degrees():
    # Camera rolled 20 degrees: digit 0 is still the end nearer the image top.
    angle = np.radians(20.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = np.array([150.0, 128.0])
    corners = (CORNERS - centre) @ rotation.T * 0.9 + centre
    found = find_panel(render(7.777, 0.004, corners=corners, seed=3)[0])
    np.testing.assert_allclose(found.centres, true_centres(corners), atol=0.4)


def test_find_panel_raises_naming_what_it_saw_when_there_is_none():
    frame = next(panel_frames(SHAPE, CORNERS + 5000.0, [0.0], [0.004], spots=SPOTS))
    with pytest.raises(TimingError, match=r"no 4 x 10 timing-light lamp grid .*disc-like spots"):
        find_panel(frame)


def test_from_corners_matches_the_drawn_panel(panel):
    given = PanelLocation.from_corners(CORNERS)
    np.testing.assert_allclose(given.centres, true_centres(CORNERS), atol=1e-9)
    np.testing.assert_allclose(given.centres, panel.centres, atol=0.3)


def test_panel_mask_covers_board_and_margin_only(panel):
    mask = panel_mask(SHAPE, panel)
    centres = np.rint(panel.centres.reshape(-1, 2)).astype(int)
    assert mask[centres[:, 1], centres[:, 0]].all()
    corners = np.rint(CORNERS).astype(int)
    assert mask[corners[:, 1], corners[:, 0]].all()
    for u, v in SPOTS:
        assert not mask[v, u]
    board_area = 0.5 * abs(
        np.dot(CORNERS[:, 0], np.roll(CORNERS[:, 1], 1)) - np.dot(CORNERS[:, 1], np.roll(CORNERS[:, 0], 1))
    )
    assert board_area < mask.sum() < 1.6 * board_area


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


def noise_free_levels(t_mid, exposure):
    fractions = lamp_fractions(t_mid - exposure / 2, t_mid + exposure / 2)
    return np.minimum(lamp_levels(fractions), 255.0)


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


def test_h264_video_reads_every_frame(tmp_path):
    # x264 CRF 18 `veryfast`, yuv420p, as many lab cameras write: just-lit
    # lamps read ~244-250, not 255, and unlit thousandths lamps keep a few
    # grey levels of their neighbouring frames' light. Before the reader
    # allowed for them, ~40 % of these frames were low-confidence or unreadable.
    pytest.importorskip("imageio_ffmpeg")
    from tracker.lights.timeline import build_timeline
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
