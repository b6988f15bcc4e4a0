"""Every option and file value checked at the door: one line naming the option or file and line."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tracker.cli import main
from tracker.corrections import parse_corrections
from tracker.errors import ConfigError, CorrectionsError, TimingError
from tracker.corrections import read_corrections
from tracker.pipeline.cameras import run_cameras
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.process import _check_shared_time
from tracker.trial import MemoryTrial


def _run(args, capsys) -> tuple[int, str]:
    code = main(args + ["--quiet"])
    return code, capsys.readouterr().err


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1"])
def test_cutoff_must_be_finite_and_not_negative(short_videos, tmp_path, capsys, value):
    code, err = _run(["process", *short_videos, "--out", str(tmp_path / "o"), f"--cutoff={value}"], capsys)
    assert code == 2 and err.startswith(f"cine3d: error: --cutoff {float(value)}") and err.count("\n") == 1
    assert not (tmp_path / "o" / "manifest.json").exists()


@pytest.mark.parametrize("value, says", [
    ("nan", "give a finite step"),
    ("inf", "give a finite step"),
    ("0", "give a finite step"),
    ("-0.01", "give a finite step"),
    ("5", "as long as the trial or longer (the longest video lasts 0.2 s)"),
    ("1e-7", "time base of 2,000,000 samples over 0.2 s, needing gigabytes of memory; give a step of at least 2e-07 s"),
])
def test_time_step_is_refused_before_any_work(short_videos, tmp_path, capsys, value, says):
    code, err = _run(["process", *short_videos, "--out", str(tmp_path / "o"), f"--time-step={value}"], capsys)
    assert code == 2 and "--time-step" in err and says in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()  # refused before the output folder is made


def test_a_correction_outside_the_image_names_file_and_line(short_videos, tmp_path):
    corrections = tmp_path / "c.csv"
    corrections.write_text("camera,frame,target,u,v\ncam1,3,A,10,10\ncam2,3,A,1e9,5\n")
    options = ProcessOptions(videos=tuple(map(Path, short_videos)), out=tmp_path / "o",
                             corrections=read_corrections(corrections), show_progress=False)
    with pytest.raises(CorrectionsError) as error:
        run_cameras(options, ["cam1", "cam2"], MemoryTrial())  # before any scan
    assert str(error.value) == (f"{corrections}:3: (1e+09, 5) is outside cam2's image "
                                "(64×48 px: u 0–63, v 0–47); fix the pixel or delete the row")


def test_pixels_on_the_image_border_are_accepted():
    rows = parse_corrections("camera,frame,target,u,v\ncam1,0,A,-0.5,47.5\ncam1,0,B,63.5,0\n")
    rows.check_pixels(["cam1"], [(64, 48)])
    with pytest.raises(CorrectionsError, match=r"<corrections>:2: \(-0.6, 47.5\) is outside cam1's image"):
        parse_corrections("camera,frame,target,u,v\ncam1,0,A,-0.6,47.5\n").check_pixels(["cam1"], [(64, 48)])


def test_a_correction_beyond_the_video_names_file_and_line():
    rows = parse_corrections("camera,frame,target,u,v\ncam1,19,A,1,1\n2,20,A,1,1\n", source="c.csv")
    rows.check_frames(["cam1", "cam2"], [20, 30])  # cam2 has frame 20
    with pytest.raises(CorrectionsError, match=r"c.csv:3: frame 20 is beyond cam2's video \(20 frames, 0–19\)"):
        rows.check_frames(["cam1", "cam2"], [20, 20])


@pytest.mark.parametrize("name", ["A\x00", "A\x07B", "\u200bA", "A\x1bB"])
def test_unprintable_target_names_are_refused(name):
    text = 'camera,frame,target,u,v\ncam1,3,"' + name + '",1,2\n'
    with pytest.raises(CorrectionsError, match=r"<corrections>:2: target .* holds an unprintable character"):
        parse_corrections(text)


def _result(times, motion):
    return SimpleNamespace(motion=SimpleNamespace(timeline=SimpleNamespace(time=np.asarray(times, float))),
                           motion_frames=np.asarray(motion, int))


def test_a_camera_without_motion_frames_is_named_with_its_own_span():
    calibration_only = _result([0.0, 0.1, 0.2], [])
    other = _result([5.0, 5.1, 5.2], [0, 1, 2])
    with pytest.raises(TimingError, match=r"\(cam1 no timed motion frames, cam2 5.000–5.200 s\)"):
        _check_shared_time([calibration_only, other], ["cam1", "cam2"])


def test_a_time_step_longer_than_the_shared_time_is_refused():
    a, b = _result(np.arange(0, 1, 0.01), range(100)), _result(np.arange(0.5, 1.5, 0.01), range(100))
    _check_shared_time([a, b], ["cam1", "cam2"], 0.2)
    with pytest.raises(ConfigError, match=r"--time-step 0.3 s leaves fewer than 3 samples in the 0.49 s"):
        _check_shared_time([a, b], ["cam1", "cam2"], 0.3)


class _Started(Exception):
    """Raised where the command would start its workers: every check before it passed."""


@pytest.fixture
def no_workers(monkeypatch):
    """The command's worker pool replaced by a spy that stops the run where the workers would start."""
    import multiprocessing

    from tracker.pipeline import commands

    started = []

    def camera_pool(n_cameras, workers=None):
        started.append(n_cameras)
        raise _Started

    monkeypatch.setattr(commands, "camera_pool", camera_pool)
    yield started
    assert multiprocessing.active_children() == []


@pytest.mark.parametrize("option, name, text, says", [
    ("--structure", "s.csv", "name,x,y,z\nCP1,0,0,0\nCP2,1,zero,0\n", "s.csv:3: y of CP2 is 'zero'"),
    ("--corrections", "c.csv", "camera,frame,target,u,v\ncam1,1,A,1,2\ncam1,x,A,1,2\n", "c.csv:3"),
    ("--corrections", "c.csv", "camera,frame,target,u,v\ncam9,1,A,1,2\n", "cam9"),
    ("--jca", "j.toml", 'side = "left"\nbogus = 1\n', "bogus"),
    ("--lens", "l.json", "{}", "l.json"),
])
def test_a_malformed_file_is_reported_before_any_worker_starts(short_videos, tmp_path, capsys, no_workers, option,
                                                                name, text, says):
    (tmp_path / name).write_text(text)
    value = f"cam1={tmp_path / name}" if option == "--lens" else str(tmp_path / name)
    code, err = _run(["process", *short_videos, "--out", str(tmp_path / "o"), option, value], capsys)
    assert code == 2 and says in err and err.count("\n") == 1
    assert no_workers == [] and not (tmp_path / "o").exists()


def test_a_missing_video_is_reported_before_any_worker_starts(short_videos, tmp_path, capsys, no_workers):
    code, err = _run(["process", short_videos[0], str(tmp_path / "cam3.avi"), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "cam3.avi" in err and no_workers == [] and not (tmp_path / "o").exists()


def test_good_inputs_reach_the_workers_start(short_videos, tmp_path, no_workers):
    structure = tmp_path / "s.csv"
    structure.write_text("name,x,y,z\n" + "".join(f"CP{i},{i},{i * i % 7},{i % 3}\n" for i in range(1, 9)))
    with pytest.raises(_Started):
        main(["process", *short_videos, "--out", str(tmp_path / "o"), "--structure", str(structure), "--quiet"])
    assert no_workers == [2]


@pytest.mark.parametrize("values, says", [
    (["cam3=auto"], "--rolling-shutter cam3=auto: no camera 'cam3' in this run (cameras: cam1, cam2)"),
    (["3=0.005"], "no camera '3' in this run"),
    (["cam1"], "--rolling-shutter cam1: give CAMERA=auto or CAMERA=SECONDS"),
    (["=auto"], "give CAMERA=auto or CAMERA=SECONDS"),
    (["cam1=fast"], "--rolling-shutter cam1=fast: 'fast' is neither auto nor a number of seconds"),
    (["cam1=-0.001"], "a readout of -0.001 s; give the time"),
    (["cam1=nan"], "a readout of nan s"),
    (["cam1=0.01"], "a readout of 10 ms is not shorter than cam1's frame interval, 10 ms (100 frames/s)"),
    (["2=0.5"], "a readout of 500 ms is not shorter than cam2's frame interval"),
    (["cam1=auto", "1=0.004"], "--rolling-shutter 1=0.004: camera cam1 has a shutter given already"),
])
def test_a_bad_rolling_shutter_is_refused_before_any_worker_starts(short_videos, tmp_path, capsys, no_workers,
                                                                  values, says):
    options = [a for v in values for a in ("--rolling-shutter", v)]
    code, err = _run(["process", *short_videos, "--out", str(tmp_path / "o"), *options], capsys)
    assert code == 2 and err.startswith("cine3d: error: --rolling-shutter ") and says in err, err
    assert err.count("\n") == 1 and no_workers == [] and not (tmp_path / "o").exists()


def test_rolling_shutters_by_name_or_position_reach_the_workers_start(short_videos, tmp_path, no_workers):
    from tracker.pipeline.inputs import read_rolling_shutter

    videos = [Path(v) for v in short_videos]
    assert read_rolling_shutter(["2=0.008", "cam1=AUTO"], videos) == ("auto", 0.008)
    assert read_rolling_shutter(["cam2=0"], videos) == (None, 0.0)
    assert read_rolling_shutter(None, videos) == ()
    with pytest.raises(_Started):
        main(["process", *short_videos, "--out", str(tmp_path / "o"), "--rolling-shutter", "cam2=0.0099",
              "--quiet"])
    assert no_workers == [2]


def test_track_refuses_a_bad_rolling_shutter_before_any_work(short_videos, tmp_path, capsys):
    code, err = _run(["track", short_videos[0], "--out", str(tmp_path / "o"), "--rolling-shutter", "cam2=auto"],
                     capsys)
    assert code == 2 and "--rolling-shutter cam2=auto: no camera 'cam2' in this run (cameras: cam1)" in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()
