"""N cameras end to end: a small four-camera render processed, every camera in every output.

Cameras 1 and 2 of :func:`tracker.render.multi_camera_trial` are the
standard two-camera trial: reconstructing from their named tracks alone
gives the two-camera 3D of the same render to compare with
(``benchmarks/bench_ncams.py`` compares whole runs).
"""

import csv
import dataclasses
import json

import numpy as np
import pytest

from tracker.cli import main
from tracker.corrections import read_corrections
from tracker.render import Occlusion, multi_camera_trial, render_trial
from tracker.pipeline.demo import compare_with_truth, write_demo_inputs
from tracker.stages.naming import rename_tracks
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.process import run_process
from tracker.stages.reconstruct import reconstruct
from tracker.trial import TrialFolder

CAMERAS = ("cam1", "cam2", "cam3", "cam4")
#: Target A is hidden from every camera but cam1 until this long after the motion starts, s.
ALONE = ("A", 0.07)


def _rows(path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(output folder, ProcessResult, options, truth) of the four-camera render."""
    folder = tmp_path_factory.mktemp("ncams")
    scene = multi_camera_trial(4, "small", seed=6, motion_seconds=0.2)
    t0 = scene.cameras[0].motion_start_s
    hidden = (Occlusion(ALONE[0], t0 - 1.0, t0 + ALONE[1]),)
    cameras = scene.cameras[:1] + tuple(dataclasses.replace(c, occlusions=c.occlusions + hidden) for c in scene.cameras[1:])
    truth = render_trial(dataclasses.replace(scene, cameras=cameras), folder / "videos")
    corrections, _ = write_demo_inputs(folder, truth)
    out = folder / "out"
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out, workers=0,
                             corrections=read_corrections(corrections), show_progress=False)
    return out, run_process(options, TrialFolder(out)), options, truth


def test_every_camera_is_in_every_output(run):
    out, result, _, _ = run
    assert result.cameras == CAMERAS
    assert set(result.naming.cameras_per_target.values()) == {4}
    for name in ("timestamps.csv", "tracks2d.csv"):
        assert sorted({row["camera"] for row in _rows(out / name)}) == list(CAMERAS), name
    named = {(row["camera"], row["target"]) for row in _rows(out / "tracks2d.csv")}
    assert {(c, t) for c in CAMERAS for t in "ABCDEF"} <= named
    assert sorted(json.loads((out / "calibration.json").read_text())["cameras"]) == list(CAMERAS)
    points = _rows(out / "points3d.csv")
    assert max(int(row["n_cameras"]) for row in points) == 4
    assert {c for row in points for c in row["dropped"].split(";") if c} <= set(CAMERAS)
    report = (out / "report.txt").read_text()
    assert "cameras: " + ", ".join(CAMERAS) in report
    for section in ("[scan]", "[calibrate]", "[track]", "pixel_noise_px:"):
        block = report.split(section, 1)[1].split("\n\n", 1)[0]
        assert all(f"  {c}:" in block for c in CAMERAS), section


def test_four_cameras_are_no_less_accurate_than_two(run):
    _, result, options, truth = run
    four = compare_with_truth(result, truth, options.structure)
    named = [rename_tracks(r.tracks, result.naming.mapping[i]) for i, r in enumerate(result.camera_results)]
    two = dataclasses.replace(result, points=reconstruct(result.dlt[:2], named[:2], options.reconstruct))
    two = compare_with_truth(two, dataclasses.replace(truth, cameras=truth.cameras[:2]), options.structure)
    assert four.rms_error <= two.rms_error < 0.05
    assert four.coverage >= 0.99 and two.coverage >= 0.99
    assert four.invented == two.invented == 0
    assert (result.points.n_cameras >= 3).mean() > 0.8  # the other cameras' rays are used, not only counted


def test_a_target_one_camera_sees_has_no_3d_there(run):
    _, result, _, truth = run
    points = result.points
    motion = truth.cameras[0].frame_times[~truth.cameras[0].calibration]
    a = points.names.index(ALONE[0])
    reach = 2.5 / 100.0  # time matching bridges gaps of up to 2.5 frames of the slowest camera
    alone = points.times < motion[0] + ALONE[1] - reach
    assert alone.sum() >= 3
    assert np.isnan(points.points[alone, a]).all() and (points.n_cameras[alone, a] == 1).all()
    assert np.isfinite(points.points[points.times > motion[0] + ALONE[1] + reach, a]).all()


@pytest.mark.parametrize("count", ["1", "7"])
def test_demo_refuses_fewer_than_two_or_more_than_six_cameras(count, tmp_path, capsys):
    assert main(["demo", "--cameras", count, "--size", "small", "-q", "-o", str(tmp_path / "demo")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--cameras" in err and "2 to 6" in err and count in err
    assert not (tmp_path / "demo").exists()
