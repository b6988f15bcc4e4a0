"""Decode one video to grey as cine3d reads it, and nothing else: the floor of ``bench_process``.

    python -m benchmarks.bare_decode VIDEO

Run from the shell, one process per video, so that Python's start and the
imports are in its time as they are in ``cine3d process``'s. Prints the
number of frames decoded.
"""

import sys

import cv2

from tracker.video import VideoReader

cv2.setNumThreads(1)  # as cine3d's workers: one process per core already fills the cores
with VideoReader(sys.argv[1]) as reader:
    print(sum(1 for _ in reader.frames()))
