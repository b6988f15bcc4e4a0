"""The scan cache: addressed by the video's content; anything that does not match or load is a miss."""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tracker.formats import scan_npz
from tracker.artefacts import Scan, SegmentFit, Timeline
from tracker.camera import TrackParams
from tracker.formats.scan_npz import CacheMiss, ScanCache, cache_matches, load_scan, save_scan
from tracker import scan as scan_module
from tracker.pipeline import cameras
from tracker.pipeline.options import ProcessOptions
from tracker.trial import MemoryTrial

KEY = "k" * 64


def _scan(camera: str = "cam1") -> Scan:
    n = 6
    segment = SegmentFit(index=0, first_frame=0, last_frame=n - 1, rate=100.0, offset=1.25, rms_ms=0.01,
                         max_ms=0.02, n_readings=n, n_dropped=0, n_duplicated=0, exposure_s=0.002)
    timeline = Timeline(time=1.25 + np.arange(n) / 100.0, confidence=np.linspace(0.5, 1.0, n),
                        segment=np.zeros(n, int), flag=np.array(["", "misread", "", "", "unreadable", ""]),
                        slot=np.arange(n), reading=np.where(np.arange(n) == 4, np.nan, 1.25 + np.arange(n) / 100),
                        residual_ms=np.full(n, 0.01), segments=(segment,), exposure_s=0.002)
    rng = np.random.default_rng(1)
    return Scan(camera=camera, path="/videos/cam1.avi", shape=(256, 320), panel_corners=rng.uniform(0, 300, (4, 2)),
                timeline=timeline, offsets=np.array([0, 2, 3, 3, 5, 6, 8]), uv=rng.uniform(0, 300, (8, 2)),
                diameter=rng.uniform(3, 9, 8), peak=rng.uniform(20, 200, 8))


def _same(a: Scan, b: Scan) -> bool:
    for f in dataclasses.fields(Scan):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "timeline":
            for g in dataclasses.fields(Timeline):
                u, v = getattr(x, g.name), getattr(y, g.name)
                if isinstance(u, np.ndarray):
                    if u.dtype != v.dtype or not np.array_equal(u, v, equal_nan=u.dtype.kind == "f"):
                        return False
                elif u != v:
                    return False
        elif isinstance(x, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def test_round_trip(tmp_path):
    path = tmp_path / "cam1.scan.npz"
    save_scan(path, _scan(), KEY)
    assert cache_matches(path, camera="cam1", key=KEY)
    assert _same(load_scan(path, camera="cam1", key=KEY), _scan())


@pytest.mark.parametrize("damage, reason", [
    (lambda data: data[: len(data) // 2], "unreadable"),
    (lambda data: b"garbage" * 100, "unreadable"),
    (lambda data: b"", "unreadable"),
])
def test_damaged_caches_are_misses(tmp_path, damage, reason):
    path = tmp_path / "cam1.scan.npz"
    save_scan(path, _scan(), KEY)
    path.write_bytes(damage(path.read_bytes()))
    assert not cache_matches(path, camera="cam1", key=KEY)
    with pytest.raises(CacheMiss, match=reason):
        load_scan(path, camera="cam1", key=KEY)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(position=st.floats(0, 1, exclude_max=True), bit=st.integers(0, 7))
def test_a_bit_flip_anywhere_is_a_miss_or_changes_nothing(tmp_path, position, bit):
    path = tmp_path / "cam1.scan.npz"
    save_scan(path, _scan(), KEY)
    data = bytearray(path.read_bytes())
    data[int(position * len(data))] ^= 1 << bit
    path.write_bytes(bytes(data))
    try:
        loaded = load_scan(path, camera="cam1", key=KEY)
    except CacheMiss:
        return
    assert _same(loaded, _scan())  # a flip in zip bookkeeping that no reader uses


def test_a_pickle_is_never_loaded(tmp_path):
    path = tmp_path / "cam1.scan.npz"
    arrays = {"header": np.array(["x"], dtype=object)}
    np.savez(path, **arrays)
    with pytest.raises(CacheMiss, match="unreadable"):
        load_scan(path, camera="cam1", key=KEY)


def test_another_cameras_version_or_inputs_are_misses(tmp_path, monkeypatch):
    path = tmp_path / "cam1.scan.npz"
    save_scan(path, _scan("cam2"), KEY)
    with pytest.raises(CacheMiss, match="camera 'cam2'"):
        load_scan(path, camera="cam1", key=KEY)
    save_scan(path, _scan(), KEY)
    with pytest.raises(CacheMiss, match="changed"):
        load_scan(path, camera="cam1", key="other")
    monkeypatch.setattr(scan_npz, "_version", lambda: "9.9")
    with pytest.raises(CacheMiss, match="made by cine3d 0.1.0|made by cine3d unknown"):
        load_scan(path, camera="cam1", key=KEY)


def test_a_damaged_cache_is_scanned_again_with_one_info_line(tmp_path, monkeypatch, caplog):
    path = tmp_path / "cam1.scan.npz"
    save_scan(path, _scan(), KEY)
    path.write_bytes(path.read_bytes()[:-40])
    scanned = []
    monkeypatch.setattr(scan_module, "scan_video", lambda *a, **k: scanned.append(a[0]) or _scan())
    job = cameras.ScanJob(camera="cam1", path=Path("/videos/cam1.avi"), cache=ScanCache(path, "cam1", KEY))
    with caplog.at_level(logging.INFO):
        scan = cameras._load_or_scan(job, True, TrackParams())
    assert _same(scan, _scan()) and scanned == [Path("/videos/cam1.avi")]
    lines = [r for r in caplog.records if "again" in r.getMessage()]
    assert len(lines) == 1 and lines[0].levelno == logging.INFO and "unreadable" in lines[0].getMessage()
    assert _same(load_scan(path, camera="cam1", key=KEY), _scan())  # written anew


def test_a_swapped_video_with_its_time_stamp_restored_is_scanned_again(tmp_path, monkeypatch, caplog):
    video = tmp_path / "cam1.avi"
    frames = [bytes([i]) * 5000 for i in range(8)]
    video.write_bytes(b"".join(frames))
    trial = MemoryTrial()
    trial.scan_cache("cam1", video, repr(TrackParams())).save(_scan())
    seen = []
    options = ProcessOptions(videos=(video,), out=tmp_path / "out")

    def run():
        seen.append(cameras.camera_jobs(options, ["cam1"], trial)[0].fresh)

    run()
    stat = video.stat()
    video.write_bytes(b"".join(frames[:3] + [frames[4], frames[3]] + frames[5:]))  # two frames swapped
    os.utime(video, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert video.stat().st_size == stat.st_size and video.stat().st_mtime_ns == stat.st_mtime_ns
    with caplog.at_level(logging.INFO):
        run()
    assert seen == [(True,), (False,)]
    assert sum("does not match" in r.getMessage() for r in caplog.records) == 1
