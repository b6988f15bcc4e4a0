"""process --lens CAMERA=LENS.json: a distorted trial through its lens files; bad lens input is one line."""

import json

import numpy as np
import pytest

from solver import project
from tracker.cli import main
from tracker.corrections import read_corrections
from tracker.formats.calibration_json import read_calibration_json
from tracker.formats.lens_json import LensFile, read_lens_json, write_lens_json
from tracker.render import render_trial, standard_trial
from tracker.render.board import board_lens_of
from tracker.pipeline.demo import compare_with_truth, write_demo_inputs
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.process import run_process
from tracker.trial import TrialFolder
from tracker.video import VideoWriter


def _run(folder, distortion, with_lenses):
    scene = standard_trial("small", seed=3, distortion=distortion, motion_seconds=0.2)
    truth = render_trial(scene, folder / "videos")
    corrections, _ = write_demo_inputs(folder, truth)
    lenses = ()
    if with_lenses:
        files = []
        for camera in scene.cameras:
            path = folder / f"{camera.name}_lens.json"
            write_lens_json(path, LensFile(lens=board_lens_of(camera.model, camera.width, camera.height)))
            files.append(read_lens_json(path))
        lenses = tuple(files)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=folder / "out", show_progress=False,
                             corrections=read_corrections(corrections), lenses=lenses, workers=0)
    result = run_process(options, TrialFolder(folder / "out"))
    return result, truth, compare_with_truth(result, truth, options.structure)


@pytest.fixture(scope="module")
def distorted(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("distorted"), (-0.2, 0.0), True)


@pytest.fixture(scope="module")
def undistorted(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("undistorted"), None, False)


def test_lens_files_give_the_undistorted_trials_accuracy(distorted, undistorted):
    result, _, comparison = distorted
    assert [fit.model for fit in result.lenses] == ["board", "board"]
    assert comparison.coverage >= 0.99 and comparison.invented == 0
    # the same trial without distortion: 0.024 cm; with the lens files 0.025 cm
    assert comparison.rms_error <= 1.25 * undistorted[2].rms_error


def test_calibration_json_records_the_lens_and_reprojects_onto_observed_pixels(distorted):
    _, truth, _ = distorted
    out = truth.video_paths[0].parent.parent / "out"  # beside the videos' folder (see _run)
    lens = json.loads((out / "calibration.json").read_text())["cameras"]["cam1"]["lens"]
    assert lens["model"] == "board" and lens["board"]["distortion"]["k1"] == -0.2
    assert lens["board"]["file"].endswith("cam1_lens.json")
    assert lens["rms_px_after"] < lens["rms_px_before"]
    calibration = read_calibration_json(out / "calibration.json")
    for section, camera in zip(calibration.cameras, truth.cameras):
        # the review page's and the report's reprojections: onto the raw (distorted) pixels
        landed = project(section.camera, calibration.structure.points)
        assert np.max(np.linalg.norm(landed - camera.control_points_uv, axis=1)) < 0.25


def _tiny_videos(folder, size=(64, 48)):
    paths = []
    for name in ("camA", "camB"):
        path = folder / f"{name}.mkv"
        with VideoWriter(path, *size, 25.0) as writer:
            for _ in range(3):
                writer.write(np.full(size[::-1], 50, dtype=np.uint8))
        paths.append(str(path))
    return paths


def _lens_file(folder, size):
    path = folder / "LENS.json"
    write_lens_json(path, LensFile(lens=board_lens_of(
        standard_trial("small").cameras[0].model, *size)))
    return path


def _refused(capsys, argv, out, start="--lens "):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cine3d: error: " + start)
    assert not out.exists()
    return err[0]


def test_lens_for_a_camera_not_in_the_run(tmp_path, capsys):
    videos, lens = _tiny_videos(tmp_path), _lens_file(tmp_path, (64, 48))
    out = tmp_path / "out"
    line = _refused(capsys, ["process", *videos, "--out", str(out), "--workers", "0", "--lens", f"cam9={lens}"], out)
    assert "no camera 'cam9' in this run (cameras: camA, camB)" in line


def test_lens_of_another_image_size(tmp_path, capsys):
    videos, lens = _tiny_videos(tmp_path), _lens_file(tmp_path, (320, 256))
    out = tmp_path / "out"
    line = _refused(capsys, ["process", *videos, "--out", str(out), "--workers", "0", "--lens", f"2={lens}"], out)
    assert "measured on 320×256 frames, camB's video is 64×48" in line


def test_lens_given_twice_or_malformed(tmp_path, capsys):
    videos, lens = _tiny_videos(tmp_path), _lens_file(tmp_path, (64, 48))
    out = tmp_path / "out"
    twice = ["--lens", f"camA={lens}", "--lens", f"1={lens}"]
    assert "has a lens already" in _refused(capsys, ["process", *videos, "--out", str(out), "--workers", "0", *twice],
                                            out)
    bad = tmp_path / "bad.json"
    bad.write_text(lens.read_text().replace('"k2"', '"k9"'))
    line = _refused(capsys, ["process", *videos, "--out", str(out), "--workers", "0", "--lens", f"camA={bad}"], out,
                    start=str(bad))
    assert "bad.json: distortion must give k1, k2, p1, p2, k3" in line
