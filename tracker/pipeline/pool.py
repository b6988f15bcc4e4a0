"""The worker pool of a run: how many workers its cameras are worth, and what they preload.

Light on purpose: a command opens the pool as soon as its inputs are
checked (:mod:`tracker.pipeline.inputs`), before it imports the pipeline,
so that the workers import the cameras' work while this process does.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

from tracker.parallel import WorkerPool, spare_cores, worker_pool

__all__ = ["CAMERA_WORK", "camera_pool"]

CAMERA_WORK = ("tracker.pipeline.cameras", "tracker.scan", "tracker.identify.identify", "tracker.tracking.linker")
"""The modules of the cameras' jobs, which every worker imports as it starts (named, not imported, here):
the jobs' module imports the scan, the identification search and the linker only where a job needs them."""


def camera_pool(n_cameras: int, workers: int | None = None) -> AbstractContextManager[WorkerPool | None]:
    """Worker processes for a run of ``n_cameras`` (:func:`tracker.parallel.spare_cores`), started now.

    Parameters
    ----------
    n_cameras : int
    workers : int, optional
        What the user asked for (``--workers N``); 0: none, everything runs here.
    """
    return worker_pool(spare_cores(n_cameras, workers), preload=CAMERA_WORK)
