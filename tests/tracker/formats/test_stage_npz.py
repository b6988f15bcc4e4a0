"""The tracks cache: what loads is what was saved, bit for bit and type for type; anything else is a miss."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from solver.dlt import DLTCamera
from tracker.formats.stage_npz import CameraTracks, StageCache
from tracker.formats.scan_npz import CacheMiss

KEY = "t" * 64


def identical(a, b, where: str = "value") -> None:
    """Assert ``a`` and ``b`` are the same value: types, dtypes, array bytes and flags, float bits, order."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert a.flags.writeable == b.flags.writeable, f"{where}: writeable"
        if a.dtype == object:
            identical(a.tolist(), b.tolist(), where)
        else:
            assert a.tobytes() == b.tobytes(), where
    elif isinstance(a, (float, np.floating)):
        assert math.isnan(a) and math.isnan(b) or a == b and math.copysign(1, a) == math.copysign(1, b), where
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            identical(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            identical(a[k], b[k], f"{where}[{k!r}]")
    elif dataclasses.is_dataclass(a):
        assert list(vars(a)) == list(vars(b)), where
        for k in vars(a):
            identical(getattr(a, k), getattr(b, k), f"{where}.{k}")
    else:
        assert a == b, where


def _value(result) -> CameraTracks:
    return CameraTracks(result.calibration_frames, result.identification, result.fixed, result.motion_frames,
                        result.tracks)


def test_a_cameras_identification_and_tracks_round_trip(standard_processed, tmp_path):
    """Both cameras of a processed render: the loaded value is the saved one in every bit and type."""
    for result in standard_processed.result.camera_results:
        cache = StageCache(tmp_path / f"{result.camera}.tracks.npz", result.camera, KEY)
        value = _value(result)
        cache.save(value)
        assert cache.matches()
        identical(value, cache.load())


def test_the_calibration_and_its_validation_round_trip(standard_processed, tmp_path):
    result = standard_processed.result
    value = (list(result.lenses), result.validation)
    cache = StageCache(tmp_path / "calibration.npz", "calibration", KEY)
    cache.save(value)
    identical(value, cache.load())


def test_the_lens_a_camera_carries_is_given_back_not_stored(standard_processed, tmp_path):
    result = standard_processed.result.camera_results[0]
    lens = object()  # stands for the camera's lens file: only its identity matters
    ident = result.identification
    camera = DLTCamera.__new__(DLTCamera)
    for key, item in vars(ident.camera).items():
        object.__setattr__(camera, key, item)
    object.__setattr__(camera, "distortion", lens)
    value = dataclasses.replace(_value(result), identification=dataclasses.replace(ident, camera=camera))
    cache = StageCache(tmp_path / "cam1.tracks.npz", "cam1", KEY)
    cache.save(value, lens)
    assert cache.load(lens).identification.camera.distortion is lens
    with pytest.raises(CacheMiss, match="lens"):
        cache.load()


def test_misses(standard_processed, tmp_path):
    result = standard_processed.result.camera_results[0]
    path = tmp_path / "cam1.tracks.npz"
    with pytest.raises(CacheMiss, match="no cached cam1 value"):
        StageCache(path, "cam1", KEY).load()
    StageCache(path, "cam1", KEY).save(_value(result))
    for cache, reason in ((StageCache(path, "cam2", KEY), "made for 'cam1'"),
                          (StageCache(path, "cam1", "other"), "changed")):
        assert not cache.matches()
        with pytest.raises(CacheMiss, match=reason):
            cache.load()
    data = bytearray(path.read_bytes())
    path.write_bytes(bytes(data[: len(data) // 2]))  # truncated
    with pytest.raises(CacheMiss, match="unreadable"):
        StageCache(path, "cam1", KEY).load()
    path.write_bytes(pickle.dumps({"header": "x"}))  # a pickle is never loaded
    assert not StageCache(path, "cam1", KEY).matches()
    with pytest.raises(CacheMiss, match="unreadable"):
        StageCache(path, "cam1", KEY).load()
