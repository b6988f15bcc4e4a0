"""The scan's decoding thread: the same frames and the same scan with it as without, errors raised, no thread left."""

from __future__ import annotations

import contextlib
import threading

import cv2
import numpy as np
import pytest

import tracker.scan as scan_module
from tracker.errors import VideoError
from tracker.scan import _decoded, scan_video
from tracker.video import VideoReader

from tests.tracker.test_video import COUNT, _write


@contextlib.contextmanager
def _cv_threads(n: int):
    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def _decoding_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "decode-ahead"]


@pytest.mark.parametrize("codec", ["FFV1", "MJPG"])
def test_decoding_ahead_gives_the_reader_s_frames_in_order(tmp_path, codec):
    path = tmp_path / "cam1.mkv"
    _write(path, codec)
    with VideoReader(path) as reader:
        plain = list(reader.frames(missing_ok=True))
    with _cv_threads(2), VideoReader(path) as reader, contextlib.closing(_decoded(reader)) as decoded:
        ahead = list(decoded)
    assert [i for i, _ in ahead] == [i for i, _ in plain] == list(range(COUNT))
    assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(ahead, plain))
    assert not _decoding_threads()


def test_an_error_of_the_reader_comes_after_the_frames_before_it(tmp_path):
    path = tmp_path / "cam1.mkv"
    _write(path, "MJPG")
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.5)])

    def decode(frames) -> tuple[int, str]:
        count = 0
        with pytest.raises(VideoError, match="decoding failed at frame") as error:
            for _ in frames:
                count += 1
        return count, str(error.value)

    with VideoReader(path) as reader:
        plain = decode(reader.frames(missing_ok=True))
    with _cv_threads(2), VideoReader(path) as reader, contextlib.closing(_decoded(reader)) as decoded:
        ahead = decode(decoded)
    assert ahead == plain and 0 < plain[0] < COUNT
    assert not _decoding_threads()


def test_a_scan_that_stops_early_ends_its_decoding_thread(tmp_path):
    path = tmp_path / "cam1.mkv"
    _write(path, "MJPG")
    with _cv_threads(2), VideoReader(path) as reader, contextlib.closing(_decoded(reader)) as decoded:
        assert next(decoded)[0] == 0
        assert len(_decoding_threads()) == 1
    assert not _decoding_threads()


def test_the_scan_is_the_same_with_its_decoding_thread_and_without(standard_render, monkeypatch):
    video = standard_render.video_paths[0]
    threads = []
    decode_into = scan_module._decode_into
    monkeypatch.setattr(scan_module, "_decode_into", lambda *a: (threads.append(1), decode_into(*a)))
    with _cv_threads(1):
        alone = scan_video(video, "cam1")
    assert not threads
    with _cv_threads(2):
        ahead = scan_video(video, "cam1")
    assert threads == [1]
    for name in ("offsets", "uv", "diameter", "peak", "panel_corners"):
        np.testing.assert_array_equal(getattr(ahead, name), getattr(alone, name))
    np.testing.assert_array_equal(ahead.timeline.time, alone.timeline.time)
    np.testing.assert_array_equal(ahead.timeline.flag, alone.timeline.flag)
    assert ahead.n_frames == alone.n_frames > 40
