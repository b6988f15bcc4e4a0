"""Timing lights at full size: accuracy against truth and the per-frame cost.

    python -m benchmarks.bench_lights [--seconds 3] [--standard] [--videos FOLDER]

Part 1 renders, for noise σ = 2 and 5, a 1280×1024 panel-only video in memory
(board where the standard trial's camera 1 has it, ±8 % lamp-to-lamp
brightness, distractor spots, 100.3 frames/s, 2.5 ms exposure; and once more
with the board at 0.35 scale, lamp radius ≈ 3.5 px, and a 0.8 ms exposure) of ``seconds``
seconds with every hazard: the 10 s wrap, one dropped and one duplicated frame,
a clock jump half-way, and corrupted frames (glints on unlit lamps, a shadow
on a lit lamp, a panel showing another time). It reports the error of the
timeline against the exact mid-exposure times (RMS, worst case), whether
every frame got a time and every corrupted frame a flag, and the cost of
finding the panel, of sampling one frame's lamps, of the batched decoding and
of a single ``read_frame_time`` call.

``--standard`` also renders the full-size standard trial (``tracker.render``)
to a temporary folder and times both cameras' videos from their lights,
against the renderer's truth. ``--videos FOLDER`` times only the videos of an
already rendered trial folder (``truth.json`` beside them) — e.g. the standard
trial re-encoded as H.264 or MJPEG, to see what the codec costs.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from tracker.lights import LightReader, find_panel, read_frame_time
from tracker.render.panel import draw_panel, panel_frames
from tracker.lights.timeline import build_timeline

SHAPE = (1024, 1280)
CORNERS = np.array([[70.0, 330.0], [218.0, 346.0], [212.0, 690.0], [64.0, 676.0]])


def hazard_times(seconds: float, rate: float) -> tuple[np.ndarray, int, int]:
    """Mid-exposure times with a drop, a duplicate and a clock jump; (mids, drop_after, duplicate)."""
    n = int(round(seconds * rate))
    half = n // 2
    slots = [k for k in range(half) if k != half // 3]
    slots.insert(slots.index(2 * half // 3) + 1, 2 * half // 3)
    first = 9.2 + np.array(slots) / rate  # crosses the 10 s wrap
    second = 14.4567 + np.arange(n - half) / rate  # the camera stopped; the clock moved on
    mids = np.r_[first, second]
    return mids, half // 3, slots.index(2 * half // 3) + 1


def reading_rms(timeline, mids) -> float:
    """RMS error of the unflagged frames' own readings (before the line fit), ms."""
    good = timeline.flag == ""
    error = (timeline.reading[good] - mids[good]) * 1000.0
    error -= np.round(error / 10000.0) * 10000.0
    return float(np.sqrt(np.mean(error**2)))


def digit(t: float, column: int) -> int:
    return int(np.floor(t * 10**column)) % 10


def run_synthetic(seconds: float, noise: float, *, scale: float = 1.0, exposure: float = 2.5e-3, seed: int = 0) -> dict:
    rate = 100.3
    centre = CORNERS.mean(axis=0)
    corners = centre + (CORNERS - centre) * scale
    mids, drop_after, duplicate = hazard_times(seconds, rate)
    gain = np.random.default_rng(seed + 1).uniform(0.92, 1.08, size=(10, 4))
    rng = np.random.default_rng(seed + 2)
    spots = np.c_[rng.uniform(20, SHAPE[1] - 20, 40), rng.uniform(20, SHAPE[0] - 20, 40)]
    corrupt = {int(i): kind for i, kind in zip(rng.choice(len(mids), 8, replace=False), range(8))}
    corrupt.pop(duplicate, None)
    corrupt.pop(duplicate - 1, None)
    frames = panel_frames(
        SHAPE, corners, mids - exposure / 2, mids + exposure / 2, noise=noise, spots=spots, gain=gain, seed=seed
    )
    reader = None
    previous = None
    sample_s = 0.0
    single = []
    find_s = 0.0
    for index, frame in enumerate(frames):
        if index == duplicate:
            frame = previous.copy()
        previous = frame
        if index in corrupt:
            panel = reader.panel if reader is not None else None
            frame = corrupt_frame(frame, panel, corners, mids[index], exposure, corrupt[index])
        if reader is None:
            start = time.perf_counter()
            reader = LightReader(find_panel(frame))
            find_s = time.perf_counter() - start
        start = time.perf_counter()
        reader.add(frame)
        sample_s += time.perf_counter() - start
        if index < 50:
            start = time.perf_counter()
            read_frame_time(frame, reader.panel)
            single.append(time.perf_counter() - start)
    start = time.perf_counter()
    readings = reader.readings()
    decode_s = time.perf_counter() - start
    start = time.perf_counter()
    timeline = build_timeline(readings)
    timeline_s = time.perf_counter() - start
    error_ms = (timeline.time - mids) * 1000.0
    flagged = np.array([timeline.flag[i] != "" for i in corrupt])
    return {
        "noise": noise,
        "exposure_true_ms": 1000 * exposure,
        "frames": len(mids),
        "timed": int(np.isfinite(timeline.time).sum()),
        "rms_ms": float(np.sqrt(np.mean(error_ms**2))),
        "max_ms": float(np.abs(error_ms).max()),
        "reading_rms_ms": reading_rms(timeline, mids),
        "corrupted": len(corrupt),
        "flagged": int(flagged.sum()),
        "other_flags": int((timeline.flag != "").sum() - flagged.sum()),
        "drop_flag": timeline.flag[drop_after],
        "duplicate_flag": timeline.flag[duplicate],
        "segments": len(timeline.segments),
        "rates": [round(s.rate, 4) for s in timeline.segments],
        "exposure_ms": 1000 * timeline.exposure_s,
        "radius_px": reader.panel.radius,
        "find_ms": 1000 * find_s,
        "sample_us": 1e6 * sample_s / len(mids),
        "decode_us": 1e6 * decode_s / len(mids),
        "read_frame_time_us": 1e6 * float(np.median(single)),
        "timeline_ms": 1000 * timeline_s,
    }


def corrupt_frame(frame, panel, corners, t_mid, exposure, kind):
    """A glint on an unlit lamp, a shadow on the lit seconds lamp, or another time's panel."""
    image = frame.astype(np.float32)
    if kind % 4 == 3 or panel is None:
        draw_panel(image, corners, t_mid + 0.2345 - exposure / 2, t_mid + 0.2345 + exposure / 2)
    else:
        column = kind % 3
        row = (digit(t_mid, column) + 4) % 10 if kind % 4 != 2 else digit(t_mid, 0)
        column = 0 if kind % 4 == 2 else column
        value = 20.0 if kind % 4 == 2 else 255.0
        u, v = panel.centres[row, column]
        r = int(np.ceil(1.3 * panel.radius))
        vv, uu = np.mgrid[int(v) - r : int(v) + r + 2, int(u) - r : int(u) + r + 2]
        inside = (uu - u) ** 2 + (vv - v) ** 2 <= (1.2 * panel.radius) ** 2
        image[vv[inside], uu[inside]] = value
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def time_camera(path, camera) -> dict:
    """Read one video's lights with ``LightReader``, fit its timeline, compare with its truth."""
    from tracker.video import VideoReader

    reader = None
    with VideoReader(path) as video:
        for _, grey in video.frames():
            if reader is None:
                reader = LightReader(find_panel(grey))
            reader.add(grey)
    timeline = build_timeline(reader.readings())
    error_ms = (timeline.time - camera.frame_times) * 1000.0
    error_ms -= np.round(error_ms / 10000.0) * 10000.0  # the first reading's 10 s ambiguity
    good = timeline.flag == ""
    reading_ms = (timeline.reading[good] - camera.frame_times[good]) * 1000.0
    reading_ms -= np.round(reading_ms / 10000.0) * 10000.0
    return {
        "camera": camera.name,
        "frames": len(error_ms),
        "timed": int(np.isfinite(timeline.time).sum()),
        "rms_ms": float(np.sqrt(np.mean(error_ms**2))),
        "max_ms": float(np.abs(error_ms).max()),
        "reading_rms_ms": reading_rms(timeline, camera.frame_times),
        "reading_max_ms": float(np.abs(reading_ms).max()),
        "flags": {str(f): int((timeline.flag == f).sum()) for f in set(timeline.flag) if f},
        "segments": len(timeline.segments),
        "exposure_ms": 1000 * timeline.exposure_s,
        "true_exposure_ms": 1000 * camera.exposure_s,
    }


def run_standard() -> list[dict]:
    from tracker.render import render_trial, standard_trial

    with tempfile.TemporaryDirectory() as folder:
        truth = render_trial(standard_trial("full", frame_faults=True), folder)
        return [time_camera(f"{folder}/{camera.video}", camera) for camera in truth.cameras]


def run_folder(folder) -> list[dict]:
    """Every camera's video of a rendered trial folder (its ``truth.json`` beside them)."""
    from tracker.render import load_truth

    truth = load_truth(folder)
    return [time_camera(f"{folder}/{camera.video}", camera) for camera in truth.cameras]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--standard", action="store_true", help="also time the full-size standard trial")
    parser.add_argument(
        "--videos", metavar="FOLDER", help="only time the videos of a rendered trial folder (e.g. re-encoded as H.264)"
    )
    args = parser.parse_args()
    if args.videos:
        for result in run_folder(args.videos):
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in result.items()))
        return
    configs = [
        dict(noise=2.0),
        dict(noise=5.0),
        dict(noise=5.0, scale=0.35, exposure=0.8e-3),  # small lamps, short exposure
    ]
    for config in configs:
        result = run_synthetic(args.seconds, **config)
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in result.items()))
    if args.standard:
        for result in run_standard():
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in result.items()))


if __name__ == "__main__":
    main()
