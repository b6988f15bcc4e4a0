"""The timing panel covered right after the clock jump: 3D error against the render's truth.

    python -m benchmarks.bench_covered_panel FOLDER

Renders the small standard trial (MJPG) into FOLDER, blacks out the timing
panel in camera 1's first 8 motion frames (those right after the clock jump
between its calibration and motion segments), re-encodes that video (FFV1)
and processes the pair with the demo's corrections and JCA files. Prints the
covered frames' times and flags and the largest and RMS 3D error against
the truth, cm.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tracker.corrections import read_corrections
from tracker.formats.jca_toml import read_jca_toml
from tracker.render import render_trial, standard_trial
from tracker.pipeline.demo import write_demo_inputs
from tracker.pipeline.options import ProcessOptions
from tracker.pipeline.process import run_process
from tracker.scan import scan_video
from tracker.trial import TrialFolder
from tracker.video import VideoReader, VideoWriter


def _cover_panel(source: Path, target: Path, frames: range, rate_hz: float) -> None:
    corners = scan_video(source, "cam1").panel_corners
    (x0, y0), (x1, y1) = np.floor(corners.min(0)).astype(int) - 3, np.ceil(corners.max(0)).astype(int) + 3
    images = [grey for _, grey in VideoReader(source).frames()]
    for i in frames:
        images[i][max(y0, 0):y1, max(x0, 0):x1] = 0
    with VideoWriter(target, images[0].shape[1], images[0].shape[0], rate_hz, "FFV1") as writer:
        for image in images:
            writer.write(image)


def main(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    truth = render_trial(standard_trial("small", codec="MJPG"), folder / "videos", show_progress=False)
    camera = truth.cameras[0]
    first = int(np.flatnonzero(~camera.calibration)[0])
    covered = range(first, first + 8)
    video = folder / "covered" / truth.video_paths[0].name
    video.parent.mkdir(exist_ok=True)
    _cover_panel(truth.video_paths[0], video, covered, camera.rate_hz)
    corrections, jca = write_demo_inputs(folder, truth)
    options = ProcessOptions(videos=(video, truth.video_paths[1]), out=folder / "out",
                             corrections=read_corrections(corrections), jca=read_jca_toml(jca), show_progress=False)
    result = run_process(options, TrialFolder(folder / "out"))
    order = [truth.target_names.index(n) for n in result.points.names]
    error = np.linalg.norm(result.points.points - truth.target_positions(result.points.times)[:, order], axis=2)
    timeline = result.camera_results[0].motion.timeline
    print(f"covered frames {covered.start}-{covered.stop - 1}: times {timeline.time[list(covered)]}, "
          f"flags {sorted(set(timeline.flag[list(covered)]))}")
    print(f"3D error against truth: max {np.nanmax(error):.4f} cm, RMS {np.sqrt(np.nanmean(error**2)):.4f} cm")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
