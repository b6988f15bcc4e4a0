"""cine3d review's server without a browser: tokens, routes, frames, geometry, edits, re-runs."""

import json
import threading
import urllib.error
import urllib.request

import numpy as np
import pytest

from tracker.formats.timestamps_csv import read_timestamps_csv
from tracker.formats.tracks2d_csv import read_tracks2d_csv
from tracker.review.model import parse_warning
from tracker.review.run import open_review
from tracker.video import read_all_frames


@pytest.fixture
def served(review_copy):
    folder, truth = review_copy
    review = open_review(folder)
    thread = threading.Thread(target=review.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield review, folder, truth
    review.server.shutdown()
    review.close()


def request(review, path, body=None, token=True, headers=None):
    """(status, parsed JSON or bytes) of a request to the served page."""
    base = review.url.split("/?")[0]
    url = base + path
    if token:
        url += ("&" if "?" in path else "?") + "token=" + review.app.token
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    req = urllib.request.Request(url, data=data, headers=headers or {}, method="POST" if data is not None else "GET")
    try:
        with urllib.request.urlopen(req) as response:
            status, raw, kind = response.status, response.read(), response.headers["Content-Type"]
    except urllib.error.HTTPError as error:
        status, raw, kind = error.code, error.read(), error.headers["Content-Type"]
    return status, json.loads(raw) if kind == "application/json" else raw


def test_the_address_is_loopback_with_a_long_random_token(served):
    review, _, _ = served
    assert review.url.startswith("http://127.0.0.1:") and "/?token=" in review.url
    assert len(review.app.token) >= 32
    assert review.server.server_address[0] == "127.0.0.1"


@pytest.mark.parametrize("path", ["/", "/api/trial", "/api/frame?camera=cam1&n=0", "/static/app.js", "/nothing"])
def test_without_the_token_every_request_is_refused(served, path):
    review, _, _ = served
    assert request(review, path, token=False)[0] == 403
    assert request(review, path + ("&" if "?" in path else "?") + "token=wrong", token=False)[0] == 403
    assert request(review, "/api/edit", body={"op": "hide"}, token=False)[0] == 403


def test_a_foreign_host_name_is_refused_even_with_the_token(served):
    review, _, _ = served
    assert request(review, "/api/trial", headers={"Host": "evil.example:80"})[0] == 403


def test_the_token_header_works_like_the_query(served):
    review, _, _ = served
    assert request(review, "/api/corrections", token=False, headers={"X-Review-Token": review.app.token})[0] == 200


@pytest.mark.parametrize("path", ["/etc/passwd", "/static/../server.py", "/static/index.html", "/api", "/api/frames"])
def test_anything_the_page_does_not_need_is_404(served, path):
    assert request(served[0], path)[0] == 404


def test_the_page_and_its_files_come_from_the_package(served):
    review, _, _ = served
    status, page = request(review, "/")
    assert status == 200 and b"app.js?token=" + review.app.token.encode() in page
    assert b"http" not in page.replace(b"http-equiv", b"")  # nothing fetched from elsewhere
    status, script = request(review, "/static/app.js")
    assert status == 200 and b"fetch(" in script and b"https://" not in script


def test_the_trial_summary_matches_the_output_files(served):
    review, folder, truth = served
    status, trial = request(review, "/api/trial")
    assert status == 200
    stamps = read_timestamps_csv(folder / "timestamps.csv")
    tracks = read_tracks2d_csv(folder / "tracks2d.csv")
    for camera, cam_truth in zip(trial["cameras"], truth.cameras):
        assert camera["n_frames"] == len(cam_truth.calibration)
        assert np.allclose([t for t in camera["times"]], stamps[camera["name"]].time, atol=1e-6)
        mine = tracks[camera["name"]].for_target("E")
        assert camera["tracks"]["E"]["frame"] == mine.frame.tolist()
        assert camera["tracks"]["E"]["source"] == mine.source.tolist()
    assert trial["targets"] == sorted(truth.target_names)
    assert trial["corrections_file"] == str(folder / "corrections.csv")


def test_a_frame_is_the_sequential_decode_byte_for_byte(served):
    review, _, truth = served
    frames = read_all_frames(truth.video_paths[1])
    for n in (len(frames) - 1, 3, 30):
        status, raw = request(review, f"/api/frame?camera=cam2&n={n}")
        assert status == 200
        assert np.array_equal(np.frombuffer(raw, np.uint8).reshape(frames[n].shape), frames[n])


@pytest.mark.parametrize("query", ["camera=cam9&n=1", "camera=cam1&n=-1", "camera=cam1&n=100000", "camera=cam1&n=x",
                                   "camera=cam1"])
def test_a_malformed_frame_request_is_400(served, query):
    assert request(served[0], f"/api/frame?{query}")[0] == 400


def test_overlay_blobs_are_the_scan_and_reprojections_land_on_the_truth(served):
    review, folder, truth = served
    scan = review.app.trial.scans["cam1"]
    camera = truth.cameras[0]
    n = int(np.flatnonzero(~camera.calibration & camera.visible.all(axis=1))[5])
    status, overlay = request(review, f"/api/overlay?camera=cam1&n={n}")
    assert status == 200
    assert np.allclose([b[:2] for b in overlay["blobs"]], scan.frame_uv(n), atol=1e-3)
    for p, name in enumerate(truth.target_names):
        r = overlay["reprojected"][name]
        assert np.hypot(r["u"] - camera.target_uv[n, p, 0], r["v"] - camera.target_uv[n, p, 1]) < 1.0


def test_epipolar_line_of_a_control_point_passes_through_it_in_the_other_camera(served):
    review, _, _ = served
    trial = request(review, "/api/trial")[1]
    cam1, cam2 = trial["cameras"]
    for name in ("CP1", "CP6", "CP10"):
        u, v = cam1["control_points"][name]["u"]
        lines = request(review, f"/api/epipolar?camera=cam1&u={u}&v={v}")[1]
        a, b, c = lines["cam2"]
        u2, v2 = cam2["control_points"][name]["u"]
        assert abs(a * u2 + b * v2 + c) < 0.5  # px: the two cameras' control points, calibrated


def test_place_snaps_to_a_blob_unless_told_not_to_and_writes_the_row(served):
    review, folder, _ = served
    scan = review.app.trial.scans["cam1"]
    n = 20
    blob = scan.frame_uv(n)[0]
    status, result = request(review, "/api/edit", {"client": "t1", "op": "place", "camera": "cam1", "frame": n,
                                                   "target": "B", "u": blob[0] + 1.5, "v": blob[1] - 1.0})
    assert status == 200 and result["snapped"]
    assert (result["row"]["u"], result["row"]["v"]) == pytest.approx(tuple(blob))
    assert f"cam1,{n},B,{blob[0]:.3f},{blob[1]:.3f}" in (folder / "corrections.csv").read_text().splitlines()
    status, result = request(review, "/api/edit", {"client": "t1", "op": "place", "camera": "cam1", "frame": n,
                                                   "target": "B", "u": 100.25, "v": 50.75, "snap": False})
    assert not result["snapped"] and f"cam1,{n},B,100.250,50.750" in (folder / "corrections.csv").read_text()


@pytest.mark.parametrize("body", [
    b"not json", b"[1, 2]", {"op": "place", "camera": "cam1", "frame": 3, "target": "A", "u": 1, "v": 2},
    {"client": "x", "op": "teleport", "camera": "cam1", "frame": 3, "target": "A"},
    {"client": "x", "op": "place", "camera": "cam1", "frame": "3", "target": "A", "u": 1, "v": 2},
    {"client": "x", "op": "place", "camera": "cam1", "frame": 3, "target": "A", "u": "left", "v": 2},
    {"client": "x", "op": "place", "camera": "cam1", "frame": 3, "target": "A", "u": 1e9, "v": 2},
    {"client": "x", "op": "hide", "camera": "cam1", "frame": 3, "target": "A\nB"},
    {"client": "x", "op": "hide", "camera": "cam7", "frame": 3, "target": "A"},
])
def test_malformed_edits_are_400_and_change_nothing(served, body):
    review, folder, _ = served
    before = (folder / "corrections.csv").read_bytes()
    assert request(review, "/api/edit", body)[0] == 400
    assert (folder / "corrections.csv").read_bytes() == before


def test_remove_deletes_the_row_and_undo_puts_it_back(served):
    review, folder, _ = served
    path = folder / "corrections.csv"
    original = path.read_text()
    first = original.splitlines()[1]  # the run's own row naming a target
    camera, frame, target = first.split(",")[:3]
    status, result = request(review, "/api/edit", {"client": "t", "op": "remove", "camera": camera,
                                                   "frame": int(frame), "target": target})
    assert status == 200 and first not in path.read_text().splitlines()
    assert len(result["corrections"]) == len(original.splitlines()) - 2
    request(review, "/api/undo", {"client": "t"})
    assert path.read_text() == original  # back in its place


def test_each_tab_undoes_its_own_edits_only(served):
    review, folder, _ = served
    path = folder / "corrections.csv"
    original = path.read_text()
    request(review, "/api/edit", {"client": "tab1", "op": "hide", "camera": "cam1", "frame": 30, "target": "C"})
    request(review, "/api/edit", {"client": "tab2", "op": "hide", "camera": "cam2", "frame": 31, "target": "D"})
    status, result = request(review, "/api/undo", {"client": "tab1"})
    assert status == 200 and result["undone"] == {"camera": "cam1", "frame": 30, "target": "C"}
    assert path.read_text() == original + "cam2,31,D,,\n"
    request(review, "/api/undo", {"client": "tab2"})
    assert path.read_text() == original
    assert request(review, "/api/undo", {"client": "tab2"})[1]["undone"] is None


def test_warning_lines_point_at_camera_target_frames_and_times():
    w = parse_warning("WARNING name: cam2: target C: its image merged with another target's in 14 frame(s) "
                      "(33-43, 57, 60-61); its position there is the tracker's prediction, not used in 3D",
                      ["cam1", "cam2"])
    assert (w.camera, w.target, w.frames, w.times) == ("cam2", "C", [*range(33, 44), 57, 60, 61], None)
    w = parse_warning("WARNING reconstruct: target E: 3D missing for 6 sample(s), 4.220–4.270 s (fewer than two "
                      "cameras saw it)", ["cam1", "cam2"])
    assert (w.camera, w.target, w.frames, w.times) == (None, "E", [], (4.22, 4.27))
    w = parse_warning("WARNING scan: cam1: timing lights doubtful in 2 of 50 frames of /v/cam1.avi (2 misread; "
                      "frames 4, 9); their times come from the camera's fitted rate", ["cam1", "cam2"])
    assert (w.camera, w.target, w.frames) == ("cam1", None, [4, 9])
