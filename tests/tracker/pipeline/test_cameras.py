"""The cameras' jobs: each video's scan asked for its camera's shutter, and cached under it."""

from pathlib import Path

from tracker.camera import TrackParams
from tracker.pipeline.cameras import camera_jobs, scan_options
from tracker.pipeline.options import ProcessOptions
from tracker.trial import TrialFolder


def test_each_scan_is_asked_for_its_cameras_shutter_and_keyed_by_it(short_videos, tmp_path):
    # A global shutter's key is the detection options' alone: caches made before rolling shutters stay valid.
    assert scan_options(TrackParams()) == repr(TrackParams())
    videos = tuple(map(Path, short_videos))
    trial = TrialFolder(tmp_path / "out")
    plain = camera_jobs(ProcessOptions(videos=videos, out=tmp_path / "out"), ["cam1", "cam2"], trial)
    rolling = camera_jobs(ProcessOptions(videos=videos, out=tmp_path / "out", rolling_shutter=("auto", 0.008)),
                          ["cam1", "cam2"], trial)
    assert [j.motion.readout_s for j in plain] == [0.0, 0.0]
    assert [j.motion.readout_s for j in rolling] == [None, 0.008]
    # a scan read for another shutter is not the global one's cache (the two videos here are alike)
    assert all(p.motion.cache.key != r.motion.cache.key for p, r in zip(plain, rolling))
    assert rolling[0].motion.cache.key != rolling[1].motion.cache.key
