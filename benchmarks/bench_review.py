"""cine3d review: how long a frame takes to show, and the README's screenshot.

    python -m benchmarks.bench_review --trial DIR [--frames 40] [--browser] [--screenshot docs/review.png]
    python -m benchmarks.bench_review --video FILE [FILE ...] [--frames 40]

``DIR`` is a ``cine3d process`` (or ``cine3d demo``) output folder, e.g. the
full-size demo (1280×1024 MJPEG): ``python -m tracker.cli demo --out DIR``.
Its outputs are copied to a temporary folder first (the videos stay where
they are) with a copy of the corrections file, so nothing of the run changes. Without ``--trial`` the full-size
demo is rendered and processed into a temporary folder (minutes).

It reports, per camera, for ``--frames`` frames in random order and for
``--frames`` steps to the next frame (median and 95th percentile, ms):

- ``decode``: :meth:`FrameSource.frame` alone (exact random access);
- ``served``: the page's two requests for a frame, ``/api/frame`` (lossless
  PNG) and ``/api/overlay``, over HTTP from this process;
- the bare sequential decode per frame (``VideoReader.frames``) as the
  reference, and each figure's ratio to it;
- with ``--browser``: in Debian's chromium, from a key press to the frame
  drawn in every camera's view (request, PNG decode, drawing).

``--video`` times the exact random access alone (``decode``) on any video
files, e.g. FFV1 or H.264 re-encodings of the demo's.

``--screenshot PATH`` saves the page (a target selected, its epipolar line,
a prediction shown dashed) as a palette PNG for the README.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

from tracker.review.frames import FrameSource
from tracker.review.record import read_run_record
from tracker.review.run import open_review
from tracker.video import VideoReader

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHOWN = ("window.review.views.every(v => v.frame === null || (v.image && Number(v.image.dataset.frame) === v.frame "
         "&& v.overlay && v.overlay.frame === v.frame))")


def _ms(values) -> str:
    values = sorted(values)
    return f"median {1000 * statistics.median(values):6.1f} ms, p95 {1000 * values[int(0.95 * (len(values) - 1))]:6.1f} ms"


def _sequential_per_frame(path: Path, limit: int = 200) -> float:
    with VideoReader(path) as video:
        started = time.perf_counter()
        count = 0
        for count, _ in enumerate(video.frames(), start=1):
            if count >= limit:
                break
        return (time.perf_counter() - started) / count


def _timed(call, arguments) -> list[float]:
    out = []
    for argument in arguments:
        started = time.perf_counter()
        call(argument)
        out.append(time.perf_counter() - started)
    return out


def bench_decode(name: str, video: Path, frames: int, rng) -> list[int]:
    """Time FrameSource.frame in random order and stepping; returns the random order used."""
    bare = _sequential_per_frame(video)
    with FrameSource(video, cache_frames=1) as source:
        order = rng.choice(source.n_frames, size=min(frames, source.n_frames), replace=False).tolist()
        print(f"{name}: {source.width}x{source.height}, {source.n_frames} frames, {video.name}")
        print(f"  bare sequential decode: {1000 * bare:.1f} ms/frame")
        for label, arguments in (("random", order), ("step", range(order[0] + 1, order[0] + 1 + frames))):
            arguments = [n for n in arguments if n < source.n_frames]
            decode = _timed(source.frame, arguments)
            print(f"  decode {label:6s}: {_ms(decode)} ({statistics.median(decode) / bare:.1f}x bare)")
    return order


def bench_camera(review, name: str, video: Path, frames: int, rng) -> None:
    bare = _sequential_per_frame(video)
    order = bench_decode(name, video, frames, rng)
    base = review.url.split("/?")[0]
    token = review.app.token

    def served(n):
        for route in ("frame", "overlay"):
            with urllib.request.urlopen(f"{base}/api/{route}?camera={name}&n={n}&token={token}") as response:
                response.read()

    for label, arguments in (("random", order[::-1]), ("step", range(order[-1] + 1, order[-1] + 1 + frames))):
        arguments = [n for n in arguments if n < review.app.sources[name].n_frames]
        times = _timed(served, arguments)
        print(f"  served {label:6s}: {_ms(times)} ({statistics.median(times) / bare:.1f}x bare)")


def bench_browser(review, frames: int, screenshot: Path | None) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 760}, bypass_csp=True)
        page.goto(review.url)
        page.wait_for_function("window.review && window.review.trial && window.review.views.length && " + SHOWN)
        times = []
        for i in range(frames):
            key = "Shift+ArrowRight" if i % 4 == 3 else "ArrowRight"
            started = time.perf_counter()
            page.keyboard.press(key)
            page.wait_for_function(SHOWN, polling="raf")
            times.append(time.perf_counter() - started)
        print(f"browser, key press to every view drawn (1 or 10 frames on): {_ms(times)}")
        if screenshot is not None:
            _screenshot(page, screenshot)
        browser.close()


def _screenshot(page, path: Path) -> None:
    from PIL import Image

    page.locator(".view .title").nth(1).click()
    page.keyboard.press("5")  # the demo's target E, which one camera loses for a moment
    page.keyboard.press("Home")
    page.keyboard.press("g")  # to where E's track in cam2 breaks off
    page.keyboard.press("ArrowRight")  # into the gap: E predicted (dashed), its epipolar line from cam1
    page.wait_for_function(SHOWN)
    spots = []
    for index in range(2):  # zoom on the targets in both views
        x, y = page.evaluate(f"(() => {{ const v = window.review.views[{index}]; const p = v.camera.dense.E[v.frame]; "
                             f"return p && p.u !== null ? v.toCanvas(p.u, p.v) : [v.canvas.width / 2, v.canvas.height / 2]; }})()")
        box = page.locator(".view canvas").nth(index).bounding_box()
        page.mouse.move(box["x"] + x, box["y"] + y)
        for _ in range(4):
            page.mouse.wheel(0, -100)
            page.wait_for_timeout(50)
        spots.append((box["x"] + x, box["y"] + y))
    page.mouse.move(spots[0][0] + 2, spots[0][1] + 2)  # the loupe, on cam1's view of the target
    page.wait_for_timeout(300)
    raw = path.with_suffix(".raw.png")
    page.screenshot(path=str(raw))
    _palette_png(Image.open(raw).convert("RGB"), path)
    raw.unlink()
    print(f"screenshot: {path} ({path.stat().st_size / 1024:.0f} KB)")


def _palette_png(image, path: Path) -> None:
    """``image`` as a small palette PNG: 64 levels of grey for the video, 64 colours for the page's marks."""
    from PIL import Image

    marks = image.quantize(colors=64, method=Image.Quantize.FASTOCTREE).getpalette()[:64 * 3]
    greys = [level for g in np.linspace(0, 255, 64).round().astype(int) for level in (g, g, g)]
    palette = Image.new("P", (1, 1))
    palette.putpalette(marks + greys + [0] * (768 - len(marks) - len(greys)))
    image.quantize(palette=palette, dither=Image.Dither.NONE).save(path, optimize=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trial", type=Path, help="a processed output folder (default: render the full demo)")
    parser.add_argument("--video", type=Path, nargs="+", help="only time the exact random access on these videos")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--browser", action="store_true", help="also time the page in chromium")
    parser.add_argument("--screenshot", type=Path, help="save the page as a PNG here (implies --browser)")
    args = parser.parse_args()
    if args.video:
        rng = np.random.default_rng(0)
        for video in args.video:
            bench_decode(video.stem, video, args.frames, rng)
        return
    with tempfile.TemporaryDirectory(prefix="cine3d-bench-review-") as scratch:
        trial = Path(scratch) / "trial"
        if args.trial is None:
            from tracker.pipeline.demo import DemoOptions, run_demo

            run_demo(DemoOptions(out=trial, size="full", show_progress=True))
        else:
            shutil.copytree(args.trial, trial, ignore=shutil.ignore_patterns("videos"))
        # the copy's own corrections file, so that nothing of the run's is ever touched
        own = read_run_record(trial).corrections
        if own is not None and own.is_file() and not (trial / "corrections.csv").exists():
            shutil.copy(own, trial / "corrections.csv")
        review = open_review(trial, corrections=trial / "corrections.csv")
        threading.Thread(target=review.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        try:
            rng = np.random.default_rng(0)
            for camera in review.app.trial.record.cameras:
                bench_camera(review, camera.name, camera.video, args.frames, rng)
            if args.browser or args.screenshot:
                bench_browser(review, args.frames, args.screenshot)
        finally:
            review.server.shutdown()
            review.close()


if __name__ == "__main__":
    main()
