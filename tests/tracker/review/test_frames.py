"""Frames on demand are bit-identical to the sequential decode, for every codec read."""

import subprocess

import numpy as np
import pytest

from tracker.errors import VideoError
from tracker.review.frames import FrameSource
from tracker.video import VideoWriter, read_all_frames

FRAMES, HEIGHT, WIDTH = 48, 96, 128


def _images(seed: int) -> np.ndarray:
    """Noise with a moving bright square: every frame differs from its neighbours."""
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 80, size=(FRAMES, HEIGHT, WIDTH), dtype=np.uint8)
    for n in range(FRAMES):
        images[n, 30:42, 2 * n:2 * n + 12] = 240
    return images


def _write_cv2(path, codec, images):
    with VideoWriter(path, WIDTH, HEIGHT, 100.0, codec) as writer:
        for image in images:
            writer.write(image)


def _write_h264(path, images, x264_params):
    """H.264 with short GOPs and B-frames (packets out of display order), through the bundled ffmpeg."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    command = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "gray",
               "-s", f"{WIDTH}x{HEIGHT}", "-r", "100", "-i", "-", "-c:v", "libx264", "-preset", "veryfast",
               "-crf", "20", "-x264-params", x264_params, "-pix_fmt", "yuv420p", str(path)]
    subprocess.run(command, input=images.tobytes(), check=True)


@pytest.fixture(scope="module", params=["MJPG", "FFV1", "H264-closed-gop", "H264-open-gop"])
def video(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("frames")
    images = _images(11)
    if request.param == "MJPG":
        path = folder / "v.avi"
        _write_cv2(path, "MJPG", images)
    elif request.param == "FFV1":
        path = folder / "v.mkv"
        _write_cv2(path, "FFV1", images)
    else:
        path = folder / "v.mp4"
        gop = "open-gop=1" if request.param.endswith("open-gop") else "open-gop=0"
        _write_h264(path, images, f"keyint=10:min-keyint=10:scenecut=0:bframes=3:{gop}")
    return path, read_all_frames(path)


def test_any_order_gives_the_sequential_frames(video):
    path, sequential = video
    rng = np.random.default_rng(5)
    order = list(rng.permutation(FRAMES)) + list(range(FRAMES - 1, -1, -1)) + [0, FRAMES - 1, 17, 18, 19, 3]
    with FrameSource(path, cache_frames=4) as source:
        assert source.n_frames == len(sequential) == FRAMES
        for n in order:
            assert np.array_equal(source.frame(int(n)), sequential[n]), f"frame {n}"


def test_stepping_forward_decodes_each_frame_once(video):
    path, sequential = video
    with FrameSource(path, cache_frames=2) as source:
        source.frame(20)
        before = source.decoded
        for n in range(21, 30):
            assert np.array_equal(source.frame(n), sequential[n])
        assert source.decoded - before == 9


def test_keyframes_are_used_instead_of_decoding_from_the_start(video, tmp_path):
    path, sequential = video
    with FrameSource(path, cache_frames=1) as source:
        source.frame(FRAMES - 1)
        # at most one keyframe interval (10 for the H.264 files) decoded to reach the last frame
        assert source.decoded <= 12
        assert np.array_equal(source.frame(FRAMES - 1), sequential[-1])


def test_out_of_range_frame_is_refused(video):
    path, _ = video
    with FrameSource(path) as source:
        with pytest.raises(IndexError):
            source.frame(FRAMES)
        with pytest.raises(IndexError):
            source.frame(-1)


def test_a_file_that_is_not_a_video_is_a_video_error(tmp_path):
    bad = tmp_path / "bad.avi"
    bad.write_text("not a video")
    with pytest.raises(VideoError, match="bad.avi"):
        FrameSource(bad)
