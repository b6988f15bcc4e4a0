"""The corrections file edited one row at a time: rows, order and comments kept, nothing lost."""

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.corrections import read_corrections
from tracker.errors import CorrectionsError, OutputError
from tracker.review.editing import CorrectionsEditor, EditError, Row, snap_to_blob

CAMERAS = ("cam1", "cam2")
ORIGINAL = """# named once, by hand
camera,frame,target,u,v
cam1,8,A,182.652,178.891

# the next one was hidden on purpose
2,31,C,,
cam1,40,B,10.5,20.25
"""


def editor(path):
    return CorrectionsEditor(path, CAMERAS, [100, 120], [(320, 256), (320, 256)])


@pytest.fixture
def file(tmp_path):
    path = tmp_path / "corrections.csv"
    path.write_text(ORIGINAL)
    return path


def test_placing_a_new_row_appends_it_and_keeps_every_line(file):
    previous = editor(file).set(Row("cam2", 12, "A", (101.25, 55.5)))
    assert previous is None
    assert file.read_text() == ORIGINAL + "cam2,12,A,101.250,55.500\n"
    rows = read_corrections(file, CAMERAS).rows
    assert (rows[-1].camera, rows[-1].frame, rows[-1].target, rows[-1].uv) == ("cam2", 12, "A", (101.25, 55.5))


def test_an_existing_row_is_changed_in_place_even_when_written_by_position(file):
    e = editor(file)
    previous = e.set(Row("cam2", 31, "C", (5.0, 6.0)))
    assert previous == Row("cam2", 31, "C", None)
    lines = file.read_text().splitlines()
    assert lines[5] == "cam2,31,C,5.000,6.000"
    assert lines[:5] == ORIGINAL.splitlines()[:5] and lines[6:] == ORIGINAL.splitlines()[6:]


def test_hide_remove_and_restore_round_trip_to_the_original_bytes(file):
    e = editor(file)
    hidden_before = e.set(Row("cam1", 40, "B", None))
    assert file.read_text().splitlines()[6] == "cam1,40,B,,"
    e.restore("cam1", 40, "B", hidden_before)
    assert file.read_text() == ORIGINAL
    removed = e.remove("cam1", 8, "A")
    assert "cam1,8,A" not in file.read_text()
    e.restore("cam1", 8, "A", removed)  # an undo of a removal puts the row back in its place
    assert file.read_text() == ORIGINAL


def test_the_file_is_created_with_its_header(tmp_path):
    path = tmp_path / "new.csv"
    editor(path).set(Row("cam1", 3, "D", None))
    assert path.read_text() == "camera,frame,target,u,v\ncam1,3,D,,\n"


def test_edits_of_a_hand_edit_made_meanwhile_keep_it(file):
    e = editor(file)
    e.set(Row("cam1", 50, "A", (1.0, 2.0)))
    with open(file, "a") as handle:
        handle.write("cam2,60,F,7,8\n")  # a person edits the file between two clicks
    e.set(Row("cam1", 51, "A", (1.0, 2.0)))
    text = file.read_text()
    assert "cam2,60,F,7,8" in text and "cam1,50,A" in text and "cam1,51,A" in text


def test_two_writers_at_once_lose_nothing(file):
    first, second = editor(file), editor(file)  # two servers, or two tabs' requests

    def place(e, target):
        for frame in range(30):
            e.set(Row("cam1", frame, target, (float(frame), 1.0)))

    threads = [threading.Thread(target=place, args=(e, t)) for e, t in ((first, "E"), (second, "F"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rows = read_corrections(file, CAMERAS).rows
    assert sum(r.target == "E" for r in rows) == 30 and sum(r.target == "F" for r in rows) == 30
    assert file.read_text().startswith(ORIGINAL)


@pytest.mark.parametrize("row, reason", [
    (Row("cam3", 1, "A", None), "not in this trial"),
    (Row("cam1", 100, "A", None), "outside"),
    (Row("cam1", -1, "A", None), "outside"),
    (Row("cam1", 1, "A,B", None), "not a name"),
    (Row("cam1", 1, "#A", None), "not a name"),
    (Row("cam1", 1, "", None), "not a name"),
    (Row("cam1", 1, "A", (float("nan"), 2.0)), "outside"),
    (Row("cam1", 1, "A", (320.0, 2.0)), "outside"),
])
def test_bad_edits_change_nothing(file, row, reason):
    with pytest.raises(EditError, match=reason):
        editor(file).set(row)
    assert file.read_text() == ORIGINAL


def test_an_unparsable_file_is_reported_at_once(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("camera,frame,target,u,v\ncam1,x,A,1,2\n")
    with pytest.raises(CorrectionsError, match="c.csv:2"):
        editor(path)


def test_a_file_in_a_folder_that_cannot_be_written_is_reported_at_once(tmp_path):
    with pytest.raises(OutputError, match="not writable"):
        editor(tmp_path / "no such folder" / "c.csv")
    assert not (tmp_path / "no such folder").exists()


@settings(max_examples=50, deadline=None, derandomize=True)
@given(click=st.tuples(st.floats(0, 100), st.floats(0, 100)), seed=st.integers(0, 2**16))
def test_snap_takes_the_nearest_blob_within_the_radius_only(click, seed):
    rng = np.random.default_rng(seed)
    blobs = rng.uniform(0, 100, size=(12, 2))
    (u, v), snapped = snap_to_blob(click, blobs, radius_px=4.0)
    distances = np.hypot(*(blobs - np.array(click)).T)
    if distances.min() <= 4.0:
        assert snapped and np.allclose((u, v), blobs[np.argmin(distances)])
    else:
        assert not snapped and (u, v) == pytest.approx(click)


def test_snap_without_blobs_keeps_the_click():
    assert snap_to_blob((3.25, 4.5), np.empty((0, 2))) == ((3.25, 4.5), False)
