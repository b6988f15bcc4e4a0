"""The worker pool: spawned processes that take jobs beside this one, and what they report back.

It knows nothing of what the jobs are. :func:`worker_pool` starts the
workers; :func:`map_jobs` runs a callable over jobs on *lanes* (this process
and each worker), the largest jobs first, and returns the results in job
order; :func:`run_soon` hands one call to a worker. A job counts its
progress with :func:`report_progress` wherever it runs, and the counts reach
one progress bar here.

A worker is spawned, not forked: a forked worker inherits whatever locks this
process's threads (OpenCV's, BLAS's, a caller's) held at that moment and can
hang on them. Spawning costs each worker about a second of CPU for its
imports, so :func:`worker_pool` starts the workers at once and each imports
the modules it is told to preload while this process does its own work.
This module itself imports nothing heavy for that reason.

The workers' log records go through a queue to this process's loggers of the
same names, so one stream on stderr carries every job's messages (above the
progress bar); their progress comes back on another queue.

A worker outlives no run: it watches its parent and exits as soon as the
parent is gone (killed, even by SIGKILL, which leaves no chance to stop
anyone), and a run that ends by an exception (Ctrl-C, SIGTERM, an error)
stops its workers at once rather than waiting for their current job.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import importlib
import logging
import logging.handlers
import multiprocessing
import os
import queue as queue_module
import threading
import time
from typing import Any, Callable, Iterator, Sequence

__all__ = [
    "WorkerPool",
    "worker_pool",
    "map_jobs",
    "usable_cores",
    "spare_cores",
    "run_soon",
    "report_progress",
    "progress_to",
    "LogRelay",
    "NotedCall",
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

    :func:`map_jobs` shares its jobs with them; any caller hands them
    single calls too (:meth:`submit`, :func:`run_soon`).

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
        """True once every worker has started and imported the modules it preloads."""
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


class NotedCall:
    """``fn()``, noting whether it ran in this process: a copy handed to a worker notes it there, not here.

    For a lane's last task (``then`` of :func:`map_jobs`), such as an
    import, so that the caller knows afterwards whether this process paid
    for it.
    """

    def __init__(self, fn: Callable[[], object]) -> None:
        self.fn = fn
        self.ran_here = False

    def __call__(self) -> None:
        self.fn()
        self.ran_here = True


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
def worker_pool(size: int, preload: Sequence[str] = ()) -> Iterator[WorkerPool | None]:
    """``size`` worker processes, started now, for the duration of the block; None when ``size`` < 1.

    Parameters
    ----------
    size : int
        Worker processes (:func:`spare_cores`).
    preload : sequence of str
        Modules each worker imports as it starts (what its jobs will need),
        so that the first job does not wait for them.
    """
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
            initargs=(progress, records, level, os.getpid(), tuple(preload)),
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

    A worker still starting (importing, about a second) is ended too, by
    SIGTERM, which Python leaves to the system: it prints nothing. The
    processes are listed before the shutdown, which may forget them.
    """
    processes = list((getattr(pool.executor, "_processes", None) or {}).values())
    pool.executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()


_WATCH_S = 0.25
"""How often a worker checks that its parent is still there, s."""


def _watch_parent(parent: int) -> None:
    """Exit this worker as soon as process ``parent`` is no longer its parent (it died)."""
    while os.getppid() == parent:
        time.sleep(_WATCH_S)
    os._exit(1)


def _init_worker(progress_queue, log_queue, log_level: int, parent: int, preload: tuple[str, ...]) -> None:
    """A worker's set-up: the parent watched, progress and log records sent to it, one OpenCV thread, the imports."""
    global _progress
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="parent-watch").start()
    _progress = progress_queue
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(log_queue)]
    root.setLevel(log_level)
    import cv2

    cv2.setNumThreads(1)  # one process per core already fills the cores
    for module in preload:  # now, not on the first job
        importlib.import_module(module)


class LogRelay(logging.Handler):
    """Hands a worker's log record to this process's logger of the same name (and so its handlers)."""

    def emit(self, record: logging.LogRecord) -> None:
        logging.getLogger(record.name).handle(record)


def map_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    sizes: Sequence[int | None],
    *,
    pool: WorkerPool | None = None,
    show_progress: bool = False,
    desc: str = "working",
    unit: str = "frame",
    then: Callable[[], object] | None = None,
) -> list:
    """``[fn(job) for job in jobs]``, the jobs shared between this process and ``pool``'s workers.

    Parameters
    ----------
    fn : callable
        Takes one job; with a pool, a module-level function (it is pickled,
        as are the jobs and results).
    jobs : sequence
    sizes : sequence of int or None
        Per job, the units of progress it will report (e.g. frames to
        decode; 0 when unknown), or None for a light job that reports none
        (e.g. one that loads a cache). Heavy jobs run the largest first, so
        that the lanes finish close together; light ones run here first
        while the workers are still starting (their start would cost more
        than the work), else on the lanes after the heavy ones.
    pool : WorkerPool, optional
        Without it, or with one job to share, everything runs here.
    show_progress : bool
        A tqdm bar on stderr over the heavy jobs' units.
    desc, unit : str
        The bar's label and unit.
    then : callable, optional
        With ``pool``: what a lane does once no job is left for it, e.g. an
        import a later step needs there. The workers are handed it always;
        this process calls it only while workers are still busy (when it
        would otherwise wait).

    Returns
    -------
    list
        ``fn(job)`` per job, in job order.

    Raises
    ------
    Exception
        The first job's (in job order) that raised, once every lane is done.
    """
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    light = [i for i, size in enumerate(sizes) if size is None]
    heavy = {i: size for i, size in enumerate(sizes) if size is not None}
    todo = sorted(heavy, key=lambda i: -heavy[i])
    total = sum(heavy.values()) if all(heavy.values()) else None
    bar = tqdm(total=total if todo else 0, unit=unit, desc=desc, disable=not show_progress or not todo, leave=False)
    # Started workers share the light jobs too; a worker still starting up would only delay them.
    shared, here_first = (todo + light, []) if pool is not None and pool.ready() else (todo, light)
    results: dict[int, Any] = {}
    try:
        with logging_redirect_tqdm():  # log lines above the bar, not through it
            if pool is None or len(shared) <= 1:
                if pool is not None and then is not None:
                    pool.submit(then)  # the workers have nothing else to do
                _run_here(fn, jobs, light + todo, bar, results)
            else:
                _run_lanes(fn, jobs, shared, here_first, bar, pool, results, then)
    finally:
        bar.close()
    return [results[i] for i in range(len(jobs))]


def _run_here(fn, jobs, order, bar, results) -> None:
    """Run ``fn`` on ``jobs[order]`` one after the other in this process."""
    local: "queue_module.SimpleQueue[int]" = queue_module.SimpleQueue()
    with progress_to(local):
        for i in order:
            results[i] = fn(jobs[i])
            while not local.empty():
                bar.update(local.get())


def _run_lanes(fn, jobs, todo, here_first, bar, pool: WorkerPool, results, then=None) -> None:
    """Run ``jobs[here_first]`` here, and ``jobs[todo]`` on lanes: this process, and each of the pool's workers.

    Each lane takes the next job in ``todo`` when it is free. This process is
    a lane of its own because it has imported everything already. The first
    (largest) job goes to this process unless the workers are already
    started (a pool opened early, see :func:`worker_pool`): a worker needs
    about a second to start. The other lanes are threads that each hand
    their jobs to the pool and wait.
    """
    import cv2

    waiting = list(reversed(todo))  # pop() takes the next
    lock = threading.Lock()
    failures: dict[int, BaseException] = {}
    stop = threading.Event()

    def next_job() -> int | None:
        with lock:
            return waiting.pop() if waiting else None

    def record(i: int, run: Callable[[], Any]) -> None:
        try:
            results[i] = run()
        except Exception as error:  # raised below in job order, once every lane is done
            failures[i] = error

    def remote_lane(i: int | None) -> None:
        while i is not None:
            record(i, lambda i=i: pool.submit(fn, jobs[i]).result())
            i = next_job()
        if then is not None and not stop.is_set():
            with contextlib.suppress(RuntimeError):  # the pool is shutting down: the run is ending
                pool.submit(then)

    def pump() -> None:
        while not stop.is_set():
            try:
                bar.update(pool.progress.get(timeout=0.1))
            except queue_module.Empty:
                continue

    pumper = threading.Thread(target=pump, daemon=True)
    threads_before = cv2.getNumThreads()
    cv2.setNumThreads(1)  # like the workers: one job per core already fills the cores
    try:
        # The largest jobs go to whoever can start them soonest: workers that
        # have finished their imports, else this process first.
        here = None if pool.ready() else next_job()
        lanes = [threading.Thread(target=remote_lane, args=(next_job(),), daemon=True) for _ in range(pool.size)]
        for lane in lanes:
            lane.start()
        pumper.start()
        with progress_to(pool.progress):
            for i in here_first + ([] if here is None else [here]):
                record(i, lambda i=i: fn(jobs[i]))
            while (i := next_job()) is not None:
                record(i, lambda i=i: fn(jobs[i]))
        if then is not None and any(lane.is_alive() for lane in lanes):
            then()  # this core is free while the workers finish
        for lane in lanes:
            lane.join()
    finally:
        cv2.setNumThreads(threads_before)
        stop.set()
        if pumper.is_alive():
            pumper.join()
    if failures:
        raise failures[min(failures)]
