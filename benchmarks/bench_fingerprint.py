"""What the content fingerprint of a video costs against decoding it, as a ratio.

    python -m benchmarks.bench_fingerprint VIDEO [VIDEO ...]

For each video: the time of :func:`tracker.provenance.file_fingerprint`
(BLAKE2b over every byte) and of decoding every frame with
:class:`tracker.video.VideoReader`, measured one after the other in one run.
"""

from __future__ import annotations

import sys
import time

from tracker.provenance import file_fingerprint
from tracker.video import VideoReader


def main(paths: list[str]) -> None:
    for path in paths:
        start = time.perf_counter()
        file_fingerprint(path)
        hashed = time.perf_counter()
        with VideoReader(path) as reader:
            frames = sum(1 for _ in reader.frames())
        decoded = time.perf_counter()
        print(f"{path}: {frames} frames; fingerprint / decoding = {(hashed - start) / (decoded - hashed):.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
