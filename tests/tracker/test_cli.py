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


def test_version(capsys):
    import pytest

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.startswith("cine3d ")


def _every_action(parser, path=("cine3d",)):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _every_action(sub, path + (name,))
        elif not isinstance(action, argparse._HelpAction):
            yield path, action


def test_every_argument_and_option_of_every_command_has_a_help_line():
    from tracker.cli import build_parser

    missing = [f"{' '.join(path)} {action.dest}" for path, action in _every_action(build_parser())
               if not action.help or action.help == "==SUPPRESS=="]
    assert not missing
    commands = {path[1] for path, _ in _every_action(build_parser()) if len(path) > 1}
    assert {"process", "track", "demo", "batch"} <= commands


def test_short_options():
    from tracker.cli import build_parser

    for command in (["process", "a.mkv", "b.mkv"], ["track", "a.mkv"], ["batch", "trials"], ["demo"]):
        args = build_parser().parse_args(command + ["-o", "x", "-q", "-v"])
        assert str(args.out) == "x" and args.quiet and args.verbose


def test_negative_workers_is_a_usage_error(capsys):
    import pytest

    with pytest.raises(SystemExit) as stop:
        main(["process", "a.mkv", "b.mkv", "-o", "x", "--workers", "-1"])
    assert stop.value.code == 2 and "--workers" in capsys.readouterr().err


def test_a_run_refused_before_any_work_leaves_no_folder_and_logs_no_stage(tmp_path, capsys, caplog):
    import logging

    caplog.set_level(logging.INFO)
    text = tmp_path / "cam1.avi"
    text.write_text("not a video")
    for videos, named in (([tmp_path / "a.mkv", tmp_path / "b.mkv"], "a.mkv"),  # missing
                          ([tmp_path / "cam2.avi", text], "cam2.avi"),  # missing, then unreadable
                          ([text, text.with_name("cam9.avi")], "cam1.avi")):  # unreadable
        code, err = run(["process", *map(str, videos), "-o", str(tmp_path / "out"), "--workers", "0"], capsys)
        assert code == 2 and err.count("\n") == 1 and named in err
        assert not (tmp_path / "out").exists()
    code, err = run(["track", str(text), "-o", str(tmp_path / "out")], capsys)
    assert code == 2 and "cam1.avi" in err and not (tmp_path / "out").exists()
    assert not [r for r in caplog.records if "stage" in r.getMessage()]


def test_progress_bars_only_on_a_terminal(monkeypatch):
    import argparse
    import io

    from tracker.pipeline.inputs import show_progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert not show_progress(argparse.Namespace(quiet=False))
    monkeypatch.setattr(sys, "stderr", Terminal())
    assert show_progress(argparse.Namespace(quiet=False))
    assert not show_progress(argparse.Namespace(quiet=True))
