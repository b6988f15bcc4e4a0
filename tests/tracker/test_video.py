"""Tests of tracker.video: streaming grey frames and a VideoError for every broken file."""

from __future__ import annotations

import inspect

import cv2
import numpy as np
import pytest

from tracker.errors import VideoError
from tracker.video import VideoReader, VideoWriter, read_all_frames

WIDTH, HEIGHT, COUNT = 96, 64, 24


def _frames(seed: int = 0) -> list[np.ndarray]:
    """Noisy frames with a moving bright square: each frame differs."""
    rng = np.random.default_rng(seed)
    frames = []
    for index in range(COUNT):
        frame = rng.integers(0, 200, (HEIGHT, WIDTH), dtype=np.uint8)
        frame[10:20, 2 * index + 5 : 2 * index + 15] = 255
        frames.append(frame)
    return frames


def _write(path, codec: str = "FFV1", frames=None) -> list[np.ndarray]:
    frames = _frames() if frames is None else frames
    with VideoWriter(path, WIDTH, HEIGHT, 100.0, codec) as writer:
        for frame in frames:
            writer.write(frame)
    return frames


def test_ffv1_round_trip_is_lossless_and_streamed(tmp_path):
    path = tmp_path / "cam1.mkv"
    frames = _write(path)
    with VideoReader(path) as video:
        assert (video.info.width, video.info.height, video.info.frame_count_hint) == (WIDTH, HEIGHT, COUNT)
        assert video.info.fps_hint == pytest.approx(100.0)
        stream = video.frames()
        assert inspect.isgenerator(stream)
        seen = 0
        for (index, grey), original in zip(stream, frames):
            assert index == seen and grey.dtype == np.uint8 and grey.shape == (HEIGHT, WIDTH)
            np.testing.assert_array_equal(grey, original)
            seen += 1
        assert seen == COUNT
        # A second pass decodes again from the start.
        np.testing.assert_array_equal(next(iter(video.frames()))[1], frames[0])


def test_grey_videos_are_read_without_conversion(tmp_path):
    path = tmp_path / "cam1.mkv"
    _write(path)
    assert VideoReader(path).info.pixel_format == "Y800"
    direct = read_all_frames(path)
    with VideoReader(path, luma_direct=False) as video:
        via_bgr = np.stack([grey for _, grey in video.frames()])
    np.testing.assert_array_equal(direct, via_bgr)


def test_mjpg_round_trip_is_close(tmp_path):
    path = tmp_path / "cam1.mkv"
    frames = _write(path, "MJPG", [np.full((HEIGHT, WIDTH), 10 * i, np.uint8) for i in range(COUNT)])
    decoded = read_all_frames(path)
    assert decoded.shape == (COUNT, HEIGHT, WIDTH)
    assert np.abs(decoded.astype(int) - np.stack(frames)).max() <= 3


@pytest.mark.parametrize("codec, name", [("MJPG", "cam1.avi"), ("mp4v", "cam1.mp4")])
def test_fast_grey_reading_matches_bgr_to_grey(tmp_path, codec, name):
    # MJPG is decoded by libjpeg straight to grey, mp4v (limited-range YUV)
    # read by its stretched luma plane: both must give what BGR -> grey gives.
    path = tmp_path / name
    _write(path, codec)
    fast = read_all_frames(path).astype(int)
    with VideoReader(path, luma_direct=False) as video:
        via_bgr = np.stack([grey for _, grey in video.frames()]).astype(int)
    assert fast.shape == via_bgr.shape == (COUNT, HEIGHT, WIDTH)
    assert np.abs(fast - via_bgr).max() <= 2
    assert np.abs(fast - via_bgr).mean() < 1.0
    assert fast.min() < 10 and fast.max() > 245  # full range, not 16-235


def _square_frames(level: int = 60) -> list[np.ndarray]:
    """Flat grey frames with a white 10×10 square moving 2 px a frame: each frame's index is where its square is."""
    frames = []
    for index in range(COUNT):
        frame = np.full((HEIGHT, WIDTH), level, np.uint8)
        frame[20:30, 2 * index + 5 : 2 * index + 15] = 255
        frames.append(frame)
    return frames


def _square_column(grey: np.ndarray) -> float:
    """Column of the bright square's centre, px (weighted by brightness above the background)."""
    weight = np.clip(grey.astype(float) - 128, 0, None).sum(axis=0)
    return float((weight * np.arange(grey.shape[1])).sum() / weight.sum())


def test_ffvhuff_round_trip_is_lossless_and_grey(tmp_path):
    """FFVHUFF (through imageio-ffmpeg's ffmpeg, a ``test`` extra) decodes to the very frames written."""
    path = tmp_path / "huff.mkv"
    frames = _write(path, "FFVHUFF")
    assert VideoReader(path).info.pixel_format == "Y800"
    np.testing.assert_array_equal(read_all_frames(path), np.stack(frames))


def test_h264_frames_decode_in_order_within_a_grey_level(tmp_path):
    """H.264 (yuv420p, CRF 18): flat frames within 1 grey level, a moving square where it was, in file order."""
    flat = [np.full((HEIGHT, WIDTH), 8 * i, np.uint8) for i in range(COUNT)]
    _write(tmp_path / "flat.mkv", "H264", flat)
    decoded = read_all_frames(tmp_path / "flat.mkv").astype(int)
    assert decoded.shape == (COUNT, HEIGHT, WIDTH)
    assert np.abs(decoded - np.stack(flat)).max() <= 1
    # The raw luma plane of limited-range H.264: 16 + 219/255 of the grey level, rounded.
    with VideoReader(tmp_path / "flat.mkv", luma_direct=True) as video:
        luma = np.stack([grey for _, grey in video.frames()]).astype(float)
    assert np.abs(luma - (16 + np.stack(flat).astype(float) * 219 / 255)).max() <= 0.5 + 1e-9

    squares = _square_frames()
    _write(tmp_path / "square.mkv", "H264", squares)
    with VideoReader(tmp_path / "square.mkv") as video:
        got = list(video.frames())
    assert [index for index, _ in got] == list(range(COUNT))
    for (index, grey), written in zip(got, squares):
        assert abs(_square_column(grey) - _square_column(written)) < 0.25, index
        assert np.abs(grey.astype(int) - written)[:, :2].max() <= 2  # the background, away from the square


def test_ffmpeg_codecs_without_imageio_ffmpeg_say_how_to_install_it(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_imageio_ffmpeg(name, *args, **kwargs):
        if name.split(".")[0] == "imageio_ffmpeg":
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_imageio_ffmpeg)
    for codec in ("H264", "FFVHUFF"):
        with pytest.raises(VideoError, match=rf"cam1.mkv: codec {codec} needs the imageio-ffmpeg package"):
            VideoWriter(tmp_path / "cam1.mkv", WIDTH, HEIGHT, 100.0, codec)
    assert not (tmp_path / "cam1.mkv").exists()


def test_missing_path_and_directory(tmp_path):
    with pytest.raises(VideoError, match="missing.mkv: video not found"):
        VideoReader(tmp_path / "missing.mkv")
    with pytest.raises(VideoError, match="not a file"):
        VideoReader(tmp_path)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.mkv"
    path.write_bytes(b"")
    with pytest.raises(VideoError, match="empty.mkv: empty file"):
        VideoReader(path)


def test_text_file_named_avi(tmp_path):
    path = tmp_path / "notes.avi"
    path.write_text("this is not a video\n" * 200)
    with pytest.raises(VideoError, match="notes.avi: OpenCV's FFmpeg backend cannot open it"):
        VideoReader(path)


@pytest.mark.parametrize("codec", ["FFV1", "MJPG"])
@pytest.mark.parametrize("keep", [0.3, 0.75])
def test_truncated_file_names_the_frame(tmp_path, codec, keep):
    path = tmp_path / "cam1.mkv"
    _write(path, codec)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    decoded = 0
    with pytest.raises(VideoError, match=r"cam1.mkv: decoding failed at frame (\d+) of 24") as error:
        for _index, _grey in VideoReader(path).frames():
            decoded += 1
    assert f"frame {decoded} of" in str(error.value)
    assert 0 < decoded < COUNT


def test_corrupt_bytes_in_an_ffv1_file(tmp_path):
    path = tmp_path / "cam1.mkv"
    _write(path)
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(1)
    start = len(data) // 2
    data[start : start + 3000] = rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))
    with pytest.raises(VideoError, match=r"cam1.mkv: decoding failed at frame \d+ of 24"):
        for _ in VideoReader(path).frames():
            pass


def test_corrupt_header_cannot_be_opened(tmp_path):
    path = tmp_path / "cam1.mkv"
    _write(path)
    data = bytearray(path.read_bytes())
    data[:64] = bytes(64)
    path.write_bytes(bytes(data))
    with pytest.raises(VideoError, match="cam1.mkv"):
        for _ in VideoReader(path).frames():
            pass


def test_closed_reader_and_writer_errors(tmp_path):
    path = tmp_path / "cam1.mkv"
    _write(path)
    video = VideoReader(path)
    video.close()
    with pytest.raises(VideoError, match="closed"):
        next(video.frames())
    with pytest.raises(VideoError, match="unknown codec"):
        VideoWriter(tmp_path / "x.mkv", WIDTH, HEIGHT, 100.0, "DIVX3")
    with VideoWriter(tmp_path / "y.mkv", WIDTH, HEIGHT, 100.0) as writer:
        with pytest.raises(VideoError, match="frame 0 is"):
            writer.write(np.zeros((HEIGHT, WIDTH), np.float32))


def test_limited_range_stretch_is_exact_for_every_level():
    from tracker.video import _stretch_limited

    luma = np.tile(np.arange(256, dtype=np.uint8), (3, 2))
    expected = np.clip(np.rint((np.arange(256) - 16) * 255 / 219), 0, 255)
    np.testing.assert_array_equal(_stretch_limited(luma), np.tile(expected, (3, 2)))


def _jpeg_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of each frame's JPEG in an MJPG file: SOI to EOI."""
    spans, at = [], 0
    while (start := data.find(b"\xff\xd8\xff", at)) >= 0:
        end = data.find(b"\xff\xd9", start) + 2
        spans.append((start, end))
        at = end
    return spans


def _damage_mjpg(path, undecodable=(), resized=()) -> list[np.ndarray]:
    """An MJPG video whose frames ``undecodable`` lost their JPEG start and ``resized`` are 16×16, same file size."""
    frames = _write(path, "MJPG")
    data = bytearray(path.read_bytes())
    spans = _jpeg_spans(bytes(data))
    assert len(spans) == COUNT
    for index in undecodable:
        start, _ = spans[index]
        data[start : start + 4] = bytes(4)
    for index in resized:
        start, end = spans[index]
        small = cv2.imencode(".jpg", np.full((16, 16), 128, np.uint8))[1].tobytes()
        assert len(small) <= end - start
        data[start:end] = small + bytes(end - start - len(small))
    size = path.stat().st_size
    path.write_bytes(bytes(data))
    assert path.stat().st_size == size
    return frames


def test_undecodable_and_resized_frames_are_missing_frames(tmp_path):
    path = tmp_path / "cam1.mkv"
    _damage_mjpg(path, undecodable=[5], resized=[9])
    clean = tmp_path / "clean.mkv"
    _write(clean, "MJPG")
    reader = VideoReader(path)
    got = list(reader.frames(missing_ok=True))
    assert [i for i, _ in got] == list(range(COUNT))
    assert [i for i, g in got if g is None] == [5, 9]
    assert reader.damaged == {5: "does not decode", 9: "is 16x16 px"}
    reference = [g for _, g in VideoReader(clean).frames()]
    for i, grey in got:
        if grey is not None:
            np.testing.assert_array_equal(grey, reference[i])  # the rest decodes as if nothing happened
    _damage_mjpg(tmp_path / "resized.mkv", resized=[9])
    with pytest.raises(VideoError, match="frame 9 is 16x16 px"):  # without missing_ok: refused
        list(VideoReader(tmp_path / "resized.mkv").frames())


def test_a_video_mostly_damaged_is_refused(tmp_path):
    path = tmp_path / "cam1.mkv"
    _damage_mjpg(path, undecodable=range(0, COUNT, 2), resized=[1])
    with pytest.raises(VideoError, match=r"cam1.mkv: 13 of 24 frames cannot be decoded or have another size"):
        list(VideoReader(path).frames(missing_ok=True))
