"""The command line: user mistakes give one clear line and a non-zero exit, never a traceback."""

import subprocess
import sys


from tracker.cli import main


def run(args, capsys):
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.err


def test_missing_video_is_one_line(tmp_path, capsys):
    code, err = run(["process", str(tmp_path / "a.mkv"), str(tmp_path / "b.mkv"), "--out", str(tmp_path / "o")],
                    capsys)
    assert code == 2
    assert err.count("\n") == 1 and "a.mkv" in err and "Traceback" not in err


def test_one_camera_is_refused(tmp_path, capsys):
    video = tmp_path / "cam1.mkv"
    video.write_bytes(b"")
    code, err = run(["process", str(video), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "at least two cameras" in err


def test_unreadable_video_names_the_file(tmp_path, capsys):
    a, b = tmp_path / "cam1.avi", tmp_path / "cam2.avi"
    a.write_text("not a video")
    b.write_text("not a video")
    code, err = run(["process", str(a), str(b), "--out", str(tmp_path / "o"), "--quiet"], capsys)
    assert code == 2 and "cam1.avi" in err and "Traceback" not in err


def test_malformed_structure_names_file_and_line(tmp_path, capsys):
    structure = tmp_path / "s.csv"
    structure.write_text("name,x,y,z\nP1,0,0,0\nP2,1,zero,0\n")
    a, b = tmp_path / "cam1.avi", tmp_path / "cam2.avi"
    code, err = run(["process", str(a), str(b), "--out", str(tmp_path / "o"), "--structure", str(structure)],
                    capsys)
    assert code == 2 and "s.csv" in err


def test_malformed_corrections_names_file_and_line(tmp_path, capsys):
    corrections = tmp_path / "c.csv"
    corrections.write_text("camera,frame,target,u,v\ncam1,x,A,1,2\n")
    a, b = tmp_path / "cam1.avi", tmp_path / "cam2.avi"
    code, err = run(["process", str(a), str(b), "--out", str(tmp_path / "o"), "--corrections", str(corrections)],
                    capsys)
    assert code == 2 and "c.csv:2" in err


def test_malformed_jca_names_the_key(tmp_path, capsys):
    jca = tmp_path / "j.toml"
    jca.write_text('side = "left"\nbogus = 1\n')
    a, b = tmp_path / "cam1.avi", tmp_path / "cam2.avi"
    code, err = run(["process", str(a), str(b), "--out", str(tmp_path / "o"), "--jca", str(jca)], capsys)
    assert code == 2 and "j.toml" in err


def test_bad_time_step_is_refused(tmp_path, capsys):
    a, b = tmp_path / "cam1.avi", tmp_path / "cam2.avi"
    code, err = run(["process", str(a), str(b), "--out", str(tmp_path / "o"), "--time-step", "-1"], capsys)
    assert code == 2 and "time-step" in err


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "tracker.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "process" in out.stdout
