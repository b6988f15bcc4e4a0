"""Timing lights of rolling-shutter cameras: readout estimated from the panel, frame times against truth.

    python -m benchmarks.bench_rolling_lights [--size small|full] [--readouts 0 0.5 0.8] [--seconds S]
                                              [--rates 100 120]

Renders the standard trial (``tracker.render.standard_trial``, lossless
FFV1) once per readout (in frame intervals; 0 is the global-shutter
control), decodes each camera's video with ``VideoReader``, samples its
lamps with ``LightReader`` and fits its timeline three ways: as a global
shutter (today's model), with the readout estimated from the panel
(``TimelineOptions(readout_s=None)``) and with the true readout given. Per
camera and way: frames timed (a finite time), frames read (no flag), the
RMS and worst error of every frame's time against the renderer's truth
(the middle image row's mid-exposure), and the estimated readout and
exposure against the true ones.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from tracker.errors import Cine3dError
from tracker.lights import LightReader, TimelineOptions, build_timeline, find_panel
from tracker.render import render_trial, standard_trial
from tracker.video import VideoReader


def _reader(path) -> LightReader:
    reader = None
    with VideoReader(path) as video:
        for _, grey in video.frames():
            reader = reader or LightReader(find_panel(grey))
            reader.add(grey)
    return reader


def _row(name: str, way: str, timeline, truth_times, seconds: float) -> str:
    error = (np.mod(timeline.time - truth_times + 5.0, 10.0) - 5.0) * 1000.0
    timed = np.isfinite(error)
    rms = float(np.sqrt(np.mean(error[timed] ** 2))) if timed.any() else float("nan")
    worst = float(np.abs(error[timed]).max()) if timed.any() else float("nan")
    return (f"| {name} | {way} | {int(timed.sum())} / {len(error)} | {int((timeline.flag == '').sum())} | "
            f"{rms:.4f} / {worst:.4f} | {1000 * timeline.readout_s:.3f} | {1000 * timeline.exposure_s:.3f} | "
            f"{seconds:.2f} |")


def run(size: str, readouts, seconds, rates) -> None:
    print("| camera, readout (frames) | lights read as | frames timed | unflagged | RMS / worst error (ms) "
          "| readout (ms) | exposure (ms) | fit (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for fraction in readouts:
        scene = standard_trial(size, readout_frames=fraction, motion_seconds=seconds, rates_hz=rates)
        with tempfile.TemporaryDirectory() as folder:
            truth = render_trial(scene, folder)
            for camera, path in zip(truth.cameras, truth.video_paths):
                reader = _reader(path)
                name = f"{camera.name} ({camera.rate_hz:g} f/s, true {1000 * camera.readout_s:.3f} ms), {fraction:g}"
                ways = [("global shutter", TimelineOptions()), ("readout estimated", TimelineOptions(readout_s=None))]
                if camera.readout_s:
                    ways.append(("readout given", TimelineOptions(readout_s=camera.readout_s)))
                for way, options in ways:
                    start = time.process_time()
                    try:
                        timeline = build_timeline(reader.readings(), options, lamp_rows=reader.lamp_rows())
                    except Cine3dError as error:
                        print(f"| {name} | {way} | 0 / {camera.n_frames} | — | {error} | | | |")
                        continue
                    print(_row(name, way, timeline, camera.frame_times, time.process_time() - start))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="small", choices=("small", "full"))
    parser.add_argument("--readouts", type=float, nargs="+", default=[0.0, 0.5, 0.8])
    parser.add_argument("--seconds", type=float, default=None, help="motion length, s (default by size)")
    parser.add_argument("--rates", type=float, nargs=2, default=[100.0, 120.0])
    args = parser.parse_args(argv)
    run(args.size, args.readouts, args.seconds, tuple(args.rates))


if __name__ == "__main__":
    main()
