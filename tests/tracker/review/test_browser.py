"""cine3d review in a real browser (Debian's chromium through Playwright).

Skipped when Playwright or ``/usr/bin/chromium`` is missing (``.ci/run``
installs both). The page is driven as a person would: keys, clicks on the
image; the checks are on the files the server writes.
"""

import csv
import io
import threading
from pathlib import Path

import numpy as np
import pytest

from solver.dlt import project
from tracker.formats.calibration_json import read_calibration_json
from tracker.formats.points3d_csv import read_points3d_csv
from tracker.formats.tracks2d_csv import read_tracks2d_csv
from tracker.review.run import open_review

sync_api = pytest.importorskip("playwright.sync_api")
CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip("no /usr/bin/chromium (apt-get install -y chromium)", allow_module_level=True)

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHOWN = "window.review.views.every(v => v.frame === null || (v.image && v.overlay && v.overlay.frame === v.frame))"
LOADED = "window.review && window.review.trial && window.review.views.length && " + SHOWN


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield browser
        browser.close()


@pytest.fixture
def page(browser, review_copy):
    folder, truth = review_copy
    review = open_review(folder)
    threading.Thread(target=review.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    # The page's own Content-Security-Policy forbids eval; Playwright's waiting helpers need it.
    context = browser.new_context(viewport={"width": 1200, "height": 720}, bypass_csp=True)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(review.url)
    page.wait_for_function(LOADED, timeout=10_000)
    yield page, review, folder, truth
    context.close()
    review.server.shutdown()
    review.close()
    assert errors == []


def wait_shown(page, frame):
    page.wait_for_function(f"window.review.frame === {frame} && " + SHOWN, timeout=5_000)


def rows(folder):
    return list(csv.reader(io.StringIO((folder / "corrections.csv").read_text())))


def test_the_page_opens_with_the_token_and_refuses_without(page, browser):
    page, review, _, _ = page
    assert page.title() == "cine3d review"
    assert page.locator(".view").count() == 2
    other = browser.new_page()
    response = other.goto(review.url.split("?")[0])
    assert response.status == 403 and "token" in other.content()
    other.close()


def place_predicted(page, truth):
    """Make cam2 lead, select E, jump to its first prediction and click its true position there."""
    page.locator(".view .title").nth(1).click()
    page.keyboard.press("5")  # targets A..F: E
    assert page.evaluate("window.review.selected") == "E"
    page.keyboard.press("g")  # next gap or prediction of the selected target in the lead camera
    trial = page.evaluate("window.review.trial.cameras[1].tracks.E")
    frame = trial["frame"][trial["source"].index("predicted")]
    wait_shown(page, frame)
    p = truth.target_names.index("E")
    u, v = truth.cameras[1].target_uv[frame, p]
    x, y = page.evaluate(f"window.review.views[1].toCanvas({u}, {v})")
    # Shift: exactly here, no snapping to a blob
    page.locator(".view canvas").nth(1).click(position={"x": x, "y": y}, modifiers=["Shift"])
    page.wait_for_function("document.getElementById('status').textContent.includes('E at')")
    scale = page.evaluate("window.review.views[1].scale")
    return frame, (u, v), scale


def test_step_to_a_prediction_click_it_into_place(page):
    page, review, folder, truth = page
    before = rows(folder)
    frame, (u, v), scale = place_predicted(page, truth)
    added = [r for r in rows(folder) if r not in before]
    assert len(added) == 1 and added[0][:3] == ["cam2", str(frame), "E"]
    # a click lands on a screen pixel: within half of one of them of the true position
    assert abs(float(added[0][3]) - u) <= 0.5 / scale + 1e-3 and abs(float(added[0][4]) - v) <= 0.5 / scale + 1e-3


def test_mark_not_visible_then_undo(page):
    page, review, folder, truth = page
    original = (folder / "corrections.csv").read_text()
    page.keyboard.press("3")  # C
    page.keyboard.press("ArrowRight")
    frame = page.evaluate("window.review.frame")
    wait_shown(page, frame)
    page.keyboard.press("h")
    page.wait_for_function("document.getElementById('status').textContent.includes('not visible')")
    assert ["cam1", str(frame), "C", "", ""] in rows(folder)
    page.keyboard.press("Control+z")
    page.wait_for_function("document.getElementById('status').textContent.startsWith('undone')")
    assert (folder / "corrections.csv").read_text() == original


def test_rerun_puts_the_corrected_target_into_3d(page, tmp_path):
    page, review, folder, truth = page
    before = read_points3d_csv(folder / "points3d.csv")
    frame, (u, v), _ = place_predicted(page, truth)
    page.keyboard.press("r")
    page.wait_for_function("document.getElementById('status').textContent.startsWith('re-run in')", timeout=60_000)
    status = page.locator("#status").text_content()
    assert "3D samples changed: E" in status
    tracks = read_tracks2d_csv(folder / "tracks2d.csv")["cam2"]
    row = (tracks.frame == frame) & (tracks.target == "E")
    assert tracks.source[row].tolist() == ["manual"]
    after = read_points3d_csv(folder / "points3d.csv")
    e = after.names.index("E")
    had, has = np.isfinite(before.points[:, e, 0]), np.isfinite(after.points[:, e, 0])
    assert (has >= had).all() and has.sum() > had.sum()
    # the new samples are beside the corrected frame, and their 3D point projects where the click put E
    frame_time = tracks.time[row][0]
    cam2 = read_calibration_json(folder / "calibration.json").camera("cam2").camera
    for i in np.flatnonzero(has & ~had):
        assert abs(after.times[i] - frame_time) < 0.01
        assert np.hypot(*(project(cam2, after.points[i, e]) - np.array([tracks.u[row][0], tracks.v[row][0]]))) < 1.5
    page.wait_for_function(LOADED)
    shot = tmp_path / "review.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 10_000
