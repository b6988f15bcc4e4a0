"""The report stage: StageReport, timed_stage and report.txt's layout."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tracker.errors import OutputError
from tracker.report.report import Report, StageReport, format_figure, render_report, timed_stage, write_report


def test_timed_stage_measures_and_adds():
    report = Report()
    with timed_stage("scan", report) as stage:
        time.sleep(0.05)
        stage.figure("frames", 1200)
    assert report.stages == [stage]
    assert 0.05 <= stage.seconds < 1.0
    assert report.seconds == pytest.approx(stage.seconds)


def test_timed_stage_records_a_failure():
    report = Report()
    with pytest.raises(ValueError):
        with timed_stage("calibrate", report):
            raise ValueError("bad structure")
    (stage,) = report.stages
    assert stage.notes == ["stopped by ValueError: bad structure"] and stage.seconds >= 0


def test_one_warning_line_per_doubtful_thing():
    scan = StageReport("scan", 1.5, {"frames": 100}, ["cam2: lights unreadable in 12 frames\n(frames 3-14)"])
    recon = StageReport("reconstruct", 0.25, {"rms_px": 0.0412345, "gaps_s": [0.05, float("nan")]},
                        ["target C outside the control volume by 4.2 cm", "gap of 0.30 s in target A"],
                        ["linear time matching"])
    text = render_report([scan, recon], header={"videos": ["cam1.avi", "cam2.avi"]})
    lines = text.splitlines()
    warnings = [line for line in lines if line.startswith("WARNING")]
    assert warnings == [
        "WARNING scan: cam2: lights unreadable in 12 frames (frames 3-14)",
        "WARNING reconstruct: target C outside the control volume by 4.2 cm",
        "WARNING reconstruct: gap of 0.30 s in target A",
    ]
    assert lines[0] == "cine3d report" and lines[1] == "=" * 13
    assert "videos: cam1.avi, cam2.avi" in lines
    assert "2 stages in 1.75 s; 3 warnings" in lines
    assert "[reconstruct] 0.25 s" in lines
    assert "  rms_px: 0.04123" in lines
    assert "  gaps_s: 0.05, n/a" in lines
    assert "  note: linear time matching" in lines
    assert text.endswith("\n") and not text.endswith("\n\n")


def test_no_warnings_no_warning_lines():
    text = render_report([StageReport("scan", 1.0, {"frames": 3})])
    assert "WARNING" not in text and "1 stage in 1.00 s; 0 warnings" in text


def test_format_figure():
    assert format_figure(3) == "3"
    assert format_figure(np.float64(0.123456)) == "0.1235"
    assert format_figure(float("inf")) == "n/a"
    assert format_figure(True) == "yes"
    assert format_figure("two\nlines") == "two lines"
    assert format_figure(np.arange(20.0)) == "20 values, min 0, mean 9.5, max 19"
    assert format_figure([np.nan] * 13) == "13 values"


def test_report_merges_stage_of_same_name():
    report = Report()
    report.add(StageReport("scan", 1.0, {"a": 1}, ["w1"]))
    report.add(StageReport("scan", 2.0, {"b": 2}, ["w2"]))
    assert len(report.stages) == 1 and report.stages[0].seconds == 3.0
    assert report.warnings == ["scan: w1", "scan: w2"]
    assert report.stage("scan").figures == {"a": 1, "b": 2}
    assert report.stage("new").name == "new" and len(report.stages) == 2


def test_write_report(tmp_path):
    report = Report(stages=[StageReport("scan", 1.0, warnings=["something odd"])])
    write_report(tmp_path / "report.txt", report)
    assert "WARNING scan: something odd" in (tmp_path / "report.txt").read_text()
    with pytest.raises(OutputError):
        write_report(tmp_path / "missing" / "report.txt", report)
