"""cine3d review from the command line: bad input is one line, a non-zero exit and nothing written."""

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path


from tracker.cli import main
from tracker.review.record import read_run_record


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` with its size and modification time."""
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def run(capsys, *args) -> tuple[int, str]:
    status = main(["review", *map(str, args), "--no-browser"])
    err = capsys.readouterr().err.strip()
    return status, err


def test_the_record_knows_cameras_videos_and_inputs(processed_for_review):
    out, truth = processed_for_review
    record = read_run_record(out)
    assert record.names == ("cam1", "cam2")
    assert [c.video for c in record.cameras] == [Path(p) for p in truth.video_paths]
    assert record.corrections == out / "corrections.csv" and record.jca == out / "jca.toml"


def test_a_folder_that_is_not_an_output_folder(capsys, tmp_path):
    (tmp_path / "x.txt").write_text("hello")
    before = snapshot(tmp_path)
    status, err = run(capsys, tmp_path)
    assert status == 2 and err.count("\n") == 0
    assert "not a cine3d process output folder" in err and "manifest.json" in err
    assert snapshot(tmp_path) == before


def test_a_folder_of_one_camera_track_run(capsys, review_copy):
    folder, _ = review_copy
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["command"], manifest["cameras"] = "track", manifest["cameras"][:1]
    (folder / "manifest.json").write_text(json.dumps(manifest))
    status, err = run(capsys, folder)
    assert status == 2 and "cine3d track with 1 camera(s)" in err


def test_a_missing_folder(capsys, tmp_path):
    status, err = run(capsys, tmp_path / "nowhere")
    assert status == 2 and "no such folder" in err and not (tmp_path / "nowhere").exists()


def _point_manifest_at(folder: Path, camera: str, video: Path) -> None:
    """Make the run's manifest say ``camera``'s video was ``video`` (as if it had been moved or replaced)."""
    manifest = json.loads((folder / "manifest.json").read_text())
    next(c for c in manifest["cameras"] if c["name"] == camera)["video"] = str(video)
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_a_moved_video_names_it_and_says_to_run_again(capsys, review_copy):
    folder, truth = review_copy
    _point_manifest_at(folder, "cam2", folder / "gone" / "cam2.avi")
    before = snapshot(folder)
    status, err = run(capsys, folder)
    assert status == 2 and err.count("\n") == 0
    assert "cam2.avi (camera cam2) is gone" in err and "run cine3d process" in err
    assert snapshot(folder) == before


def test_a_changed_video_names_it(capsys, review_copy, tmp_path):
    folder, truth = review_copy
    other = tmp_path / "cam1.avi"
    other.write_bytes(Path(truth.video_paths[0]).read_bytes()[:-1000])  # the same name, other content
    _point_manifest_at(folder, "cam1", other)
    before = snapshot(folder)
    status, err = run(capsys, folder)
    assert status == 2 and f"{other} (camera cam1) changed since the run" in err
    assert snapshot(folder) == before


def test_a_port_in_use(capsys, review_copy):
    folder, _ = review_copy
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        status, err = run(capsys, folder, "--port", port)
    assert status == 2 and f"127.0.0.1:{port}" in err and "--port" in err


def test_a_port_that_is_not_one(capsys, review_copy):
    folder, _ = review_copy
    status, err = run(capsys, folder, "--port", 70000)
    assert status == 2 and "--port 70000 is not a port" in err


def test_a_corrections_file_that_cannot_be_written(capsys, review_copy, tmp_path):
    folder, _ = review_copy
    before = snapshot(folder)
    status, err = run(capsys, folder, "--corrections", tmp_path / "no folder" / "c.csv")
    assert status == 2 and "not writable" in err and "--corrections" in err
    assert snapshot(folder) == before


def test_a_corrections_file_that_does_not_parse(capsys, review_copy):
    folder, _ = review_copy
    (folder / "corrections.csv").write_text("camera,frame,target,u,v\ncam1,0,A,1\n")
    status, err = run(capsys, folder)
    assert status == 2 and "corrections.csv:2" in err


def test_prints_its_address_and_stops_cleanly_on_ctrl_c(review_copy):
    folder, _ = review_copy
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3])}
    process = subprocess.Popen([sys.executable, "-m", "tracker.cli", "review", str(folder), "--no-browser"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = process.stdout.readline()
        assert line.startswith("review: http://127.0.0.1:") and "/?token=" in line
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=10)
    finally:
        process.kill()
    assert process.returncode == 0 and "Traceback" not in err and out == ""


def test_a_rerun_keeps_the_runs_inputs_and_options(review_copy):
    from tracker.review.record import process_options

    folder, truth = review_copy
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["options"] = {"time_step_s": 0.02, "cutoff_hz": 0, "time_matching": "linear"}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    record = read_run_record(folder)
    options = process_options(record, folder / "corrections.csv")
    assert options.videos == tuple(Path(p) for p in truth.video_paths)
    assert (options.reconstruct.time_step_s, options.reconstruct.cutoff_hz, options.reconstruct.method) == (0.02, 0, "linear")
    rows = [line for line in (folder / "corrections.csv").read_text().splitlines()[1:] if line]
    assert options.jca is not None and len(options.corrections) == len(rows) > 0
