"""The corrections file (SPEC §4): parsing, camera naming, every rejection,
and nothing half-applied."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.corrections import parse_corrections, read_corrections
from tracker.errors import CorrectionsError

EXAMPLE = """camera,frame,target,u,v
cam1,31,A,412.5,233.0
cam2,31,A,150.25,301.75
cam1,57,C,,
2,12,B,1.5,2.5
cam1,3,CP1,100,200
"""


def test_spec_example(tmp_path):
    path = tmp_path / "corrections.csv"
    path.write_text(EXAMPLE)
    corrections = read_corrections(path)
    assert len(corrections) == 5
    assert [row.line for row in corrections.rows] == [2, 3, 4, 5, 6]
    cam1 = corrections.for_camera("cam1", 1)
    assert [(m.frame, m.target) for m in cam1] == [(3, "CP1"), (31, "A"), (57, "C")]
    assert isinstance(cam1[1].uv, np.ndarray) and cam1[1].uv.shape == (2,)
    assert tuple(cam1[1].uv) == (412.5, 233.0)
    assert cam1[2].uv is None
    cam2 = corrections.for_camera("cam2", 2)  # by name and by 1-based position
    assert [(m.frame, m.target, tuple(m.uv)) for m in cam2] == [(12, "B", (1.5, 2.5)), (31, "A", (150.25, 301.75))]
    assert corrections.for_camera("cam3", 3) == []
    assert len(corrections.digest) == 64


def test_digest_follows_content():
    assert parse_corrections(EXAMPLE).digest == parse_corrections(EXAMPLE).digest
    assert parse_corrections(EXAMPLE).digest != parse_corrections(EXAMPLE.replace("412.5", "412.6")).digest


def test_blank_lines_comments_and_whitespace():
    text = "# reviewed by JB\ncamera, frame, target, u, v\n\n cam1 , 4 , A , 1 , 2 \n# hidden:\ncam1,5,A,,\n"
    corrections = parse_corrections(text, "c.csv")
    assert [(r.line, r.camera, r.frame, r.target, r.uv) for r in corrections.rows] == [
        (4, "cam1", 4, "A", (1.0, 2.0)), (6, "cam1", 5, "A", None)]


@pytest.mark.parametrize("row, reason", [
    ("cam1,3.5,A,1,2", "frame is '3.5', not an integer"),
    ("cam1,x,A,1,2", "frame is 'x', not an integer"),
    ("cam1,-1,A,1,2", "frame is -1; frames are numbered from 0"),
    ("cam1,3,A,1,", "only one of u, v is given"),
    ("cam1,3,A,,2", "only one of u, v is given"),
    ("cam1,3,A,one,2", "u is 'one', not a number"),
    ("cam1,3,A,1,inf", "v is inf; pixels must be finite"),
    ("cam1,3,A,1", "4 cells; each row must be camera,frame,target,u,v"),
    ("cam1,3,A,1,2,3", "6 cells"),
    (",3,A,1,2", "empty camera"),
    ("cam1,3,,1,2", "empty target"),
    ("cam1,31,A,1,2", "camera cam1, frame 31, target A is already set on line 2; keep one row"),
])
def test_bad_rows_name_file_line_and_reason(tmp_path, row, reason):
    path = tmp_path / "corr.csv"
    path.write_text("camera,frame,target,u,v\ncam1,31,A,1,2\ncam2,4,B,5,6\n" + row + "\n")
    with pytest.raises(CorrectionsError) as error:
        read_corrections(path)
    message = str(error.value)
    assert message.startswith(f"{path}:4: ")
    assert reason in message
    assert "\n" not in message


def test_wrong_header_and_empty_file():
    with pytest.raises(CorrectionsError, match=r"c.csv:1: header is 'cam,frame,target,u,v'; it must be"):
        parse_corrections("cam,frame,target,u,v\ncam1,1,A,1,2\n", "c.csv")
    with pytest.raises(CorrectionsError, match=r"c.csv:1: the file is empty"):
        parse_corrections("\n\n", "c.csv")


def test_unknown_camera_when_cameras_are_known():
    with pytest.raises(CorrectionsError, match=r"<corrections>:3: camera 'cam9' is not in this trial"):
        parse_corrections("camera,frame,target,u,v\ncam1,1,A,1,2\ncam9,1,A,1,2\n", camera_names=["cam1", "cam2"])
    with pytest.raises(CorrectionsError, match=r":2: camera '3' is not in this trial .*or 1\.\.2"):
        parse_corrections("camera,frame,target,u,v\n3,1,A,1,2\n", camera_names=["cam1", "cam2"])
    # the same point through the camera's name and its position
    corrections = parse_corrections("camera,frame,target,u,v\ncam2,1,A,1,2\n2,1,A,3,4\n")
    with pytest.raises(CorrectionsError, match=r":3: camera cam2, frame 1, target A is already set on line 2"):
        corrections.check_cameras(["cam1", "cam2"])
    corrections.check_cameras(["cam2", "cam1"])  # here "2" is cam1: no clash
    numeric = parse_corrections("camera,frame,target,u,v\n2,1,A,1,2\n")
    with pytest.raises(CorrectionsError, match=r":2: camera '2' is both a camera's name and the position of camera 1"):
        numeric.check_cameras(["2", "1"])
    numeric.check_cameras(["1", "2"])  # name and position agree


def test_missing_file(tmp_path):
    with pytest.raises(CorrectionsError, match="cannot read corrections file .*--corrections"):
        read_corrections(tmp_path / "nope.csv")


@settings(max_examples=30, deadline=None)
@given(
    rows=st.lists(
        st.tuples(st.sampled_from(["cam1", "cam2", "1", "2"]), st.integers(0, 500),
                  st.sampled_from(["A", "B", "C", "CP3"]),
                  st.one_of(st.none(), st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)))),
        max_size=30, unique_by=lambda r: r[:3]),
)
def test_round_trip_property(rows):
    lines = ["camera,frame,target,u,v"]
    for camera, frame, target, uv in rows:
        lines.append(f"{camera},{frame},{target}," + ("," if uv is None else f"{uv[0]!r},{uv[1]!r}"))
    corrections = parse_corrections("\n".join(lines) + "\n")
    got = [(r.camera, r.frame, r.target, r.uv) for r in corrections.rows]
    assert got == [(c, f, t, None if uv is None else (float(uv[0]), float(uv[1]))) for c, f, t, uv in rows]
    for name, index in (("cam1", 1), ("cam2", 2)):
        manual = corrections.for_camera(name, index)
        expected = [r for r in rows if r[0] in (name, str(index))]
        assert len(manual) == len(expected)
        assert [m.frame for m in manual] == sorted(m.frame for m in manual)
        for m in manual:
            assert m.uv is None or np.all(np.isfinite(m.uv))
