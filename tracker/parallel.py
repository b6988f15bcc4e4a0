"""Worker processes for a run, and what they report back: progress and log records.

A worker is spawned, not forked: a forked worker inherits whatever locks this
process's threads (OpenCV's, BLAS's, a caller's) held at that moment and can
hang on them. Spawning costs each worker about a second of CPU for its
imports, so :func:`worker_pool` starts the workers at once and each imports
the scanning stage while this process is still busy with its own start —
``cine3d process`` opens the pool before it imports the pipeline. This module
itself imports nothing heavy for that reason.

The workers' log records go through a queue to this process's loggers of the
same names, so one stream on stderr carries every camera's messages (above
the progress bar); their progress (frames decoded) comes back on another
queue.

A worker outlives no run: it watches its parent and exits as soon as the
parent is gone (killed, even by SIGKILL, which leaves no chance to stop
anyone), and a run that ends by an exception (Ctrl-C, SIGTERM, an error)
stops its workers at once rather than waiting for their current camera.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import logging.handlers
import multiprocessing
import os
import threading
import time
from typing import Callable, Iterator

__all__ = [
    "WorkerPool",
    "worker_pool",
    "usable_cores",
    "spare_cores",
    "run_soon",
    "report_progress",
    "progress_to",
    "LogRelay",
]

_progress = None  # where report_progress() puts frame counts: a queue, or None


def report_progress(frames: int) -> None:
    """Count ``frames`` more frames done, on whichever queue this process reports to."""
    if _progress is not None:
        _progress.put(frames)


@contextlib.contextmanager
def progress_to(queue) -> Iterator[None]:
    """Within the block, :func:`report_progress` in this process puts its counts on ``queue``."""
    global _progress
    previous, _progress = _progress, queue
    try:
        yield
    finally:
        _progress = previous


class WorkerPool:
    """Spawned worker processes kept for a whole run, and the queue their progress comes back on.

    The cameras' jobs use them first; later stages hand them work too
    (:meth:`submit`), such as drawing the plots.

    Attributes
    ----------
    executor : concurrent.futures.ProcessPoolExecutor
    progress : multiprocessing.Queue
        Frames decoded, as the workers report them.
    size : int
        Worker processes.
    """

    def __init__(self, executor: concurrent.futures.ProcessPoolExecutor, progress, size: int) -> None:
        self.executor = executor
        self.progress = progress
        self.size = size
        # A worker starts (and imports) on its first job: one for each, now.
        self._starting = [executor.submit(int) for _ in range(size)]

        self._submitted = list(self._starting)

    def ready(self) -> bool:
        """True once every worker has started and imported what the cameras' work needs."""
        return all(future.done() for future in self._starting)

    def idle(self) -> bool:
        """True when every job handed to the workers so far is done."""
        self._submitted = [future for future in self._submitted if not future.done()]
        return not self._submitted

    def submit(self, fn: Callable, *args, **kwargs) -> concurrent.futures.Future:
        """Run ``fn(*args, **kwargs)`` in a worker (arguments and result are pickled)."""
        future = self.executor.submit(fn, *args, **kwargs)
        self._submitted.append(future)
        return future


def run_soon(pool: WorkerPool | None, fn: Callable, *args, when_idle: bool = False) -> concurrent.futures.Future:
    """``fn(*args)`` in one of ``pool``'s workers, or here and now: a Future either way.

    Here and now without a pool, or with ``when_idle`` while the workers are
    still busy (with work this process would otherwise wait for).
    """
    if pool is not None and not (when_idle and not pool.idle()):
        return pool.submit(fn, *args)
    future: concurrent.futures.Future = concurrent.futures.Future()
    future.set_result(fn(*args))
    return future


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity, which a container or ``taskset`` narrows.

    ``os.cpu_count`` counts the machine's cores whether or not this process
    may use them; where the platform has no affinity call it is the fallback.
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def spare_cores(n_cameras: int, workers: int | None = None) -> int:
    """Worker processes worth starting for ``n_cameras``.

    Parameters
    ----------
    n_cameras : int
    workers : int, optional
        What the user asked for (``--workers N``); 0 runs everything in this
        process. At most one per camera beyond the first is started: this
        process takes a camera itself. Without it, one per usable core
        beyond this process's.
    """
    wanted = usable_cores() - 1 if workers is None else workers
    return max(min(wanted, n_cameras - 1), 0)


@contextlib.contextmanager
def worker_pool(size: int) -> Iterator[WorkerPool | None]:
    """``size`` worker processes, started now, for the duration of the block; None when ``size`` < 1."""
    if size < 1:
        yield None
        return
    context = multiprocessing.get_context("spawn")
    progress, records = context.Queue(), context.Queue()
    relay = logging.handlers.QueueListener(records, LogRelay())
    relay.start()
    level = logging.getLogger().getEffectiveLevel()
    try:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=size, mp_context=context, initializer=_init_worker,
            initargs=(progress, records, level, os.getpid()),
        ) as executor:
            pool = WorkerPool(executor, progress, size)
            try:
                yield pool
            except BaseException:
                _stop_workers(pool)
                raise
    finally:
        relay.stop()


def _stop_workers(pool: WorkerPool) -> None:
    """End the workers now, whatever they are doing: the run is ending by an exception.

    Workers still starting are left to finish their start (about a second)
    and are then shut down as usual: one stopped half-way through its start
    would print a traceback of its own.
    """
    if not pool.ready():
        return
    pool.executor.shutdown(wait=False, cancel_futures=True)
    for process in list((getattr(pool.executor, "_processes", None) or {}).values()):
        process.terminate()


_WATCH_S = 0.25
"""How often a worker checks that its parent is still there, s."""


def _watch_parent(parent: int) -> None:
    """Exit this worker as soon as process ``parent`` is no longer its parent (it died)."""
    while os.getppid() == parent:
        time.sleep(_WATCH_S)
    os._exit(1)


def _init_worker(progress_queue, log_queue, log_level: int, parent: int) -> None:
    """A worker's set-up: the parent watched, progress and log records sent to it, one OpenCV thread, the imports."""
    global _progress
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="parent-watch").start()
    _progress = progress_queue
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(log_queue)]
    root.setLevel(log_level)
    import cv2

    cv2.setNumThreads(1)  # one process per core already fills the cores
    import tracker.pipeline.cameras  # noqa: F401  (the cameras' work; imported now, not on the first camera)


class LogRelay(logging.Handler):
    """Hands a worker's log record to this process's logger of the same name (and so its handlers)."""

    def emit(self, record: logging.LogRecord) -> None:
        logging.getLogger(record.name).handle(record)
