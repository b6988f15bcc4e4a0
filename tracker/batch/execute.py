"""Running a batch's trials: one trial per worker, on a local pool or a Dask cluster.

Each trial runs wholly inside one worker (``process --workers 0``): a worker
of a pool that started its own workers on top would oversubscribe the cores,
and Dask's workers are daemonic processes that may not start children at
all. One OpenCV thread per worker for the same reason.

Three ways, each yielding ``(job, outcome)`` as trials finish:

* :func:`run_here` — one after the other in this process (``--workers 0``);
* :func:`run_local_pool` — spawned worker processes, as many as usable
  cores by default; their log records come back through a queue to this
  process's loggers, prefixed with the trial's name;
* :func:`run_on_dask` — a ``dask.distributed`` cluster: a ``LocalCluster``
  started here (``--scheduler local``) or a running scheduler
  (``--scheduler ADDRESS``), whose workers must have cine3d installed and
  see the trial and output folders at the same paths.

A trial's error never escapes :func:`run_trial`: a user's error
(:class:`~solver.errors.Cine3dError`) is the trial's outcome, final; any
other exception or a lost worker is an outcome too, not
final, so that the trial runs again next time. An interruption (Ctrl-C)
stops the batch; the trials finished by then are recorded.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import logging
import logging.handlers
import math
import multiprocessing
import time
import uuid
from dataclasses import dataclass
from typing import Iterable, Iterator

from solver.errors import Cine3dError
from tracker.batch.record import TrialOutcome
from tracker.errors import ConfigError
from tracker.parallel import LogRelay

__all__ = ["TrialJob", "run_trial", "run_here", "run_local_pool", "run_on_dask", "require_dask", "DASK_MISSING"]

log = logging.getLogger(__name__)

DASK_MISSING = "--scheduler needs Dask, an optional extra: pip install 'cine3d[dask]' (or drop --scheduler for the local pool)"


@dataclass(frozen=True)
class TrialJob:
    """One trial to run: its name, its ``process`` arguments and how much to log.

    Attributes
    ----------
    name : str
    args : argparse.Namespace
        From :func:`tracker.batch.trials.trial_arguments`.
    log_level : int
        The level of the trial's log records (from the worker).
    show_progress : bool
        The trial's own progress bars (``--debug`` on a terminal).
    """

    name: str
    args: argparse.Namespace
    log_level: int = logging.WARNING
    show_progress: bool = False


def _statistics(result) -> dict:
    """The summary figures of a finished run."""
    import numpy as np

    points = result.points
    have = np.isfinite(points.points[..., 0])
    residual = points.residual[have]
    residual = residual[np.isfinite(residual)]
    return dict(
        cameras=len(result.cameras),
        targets=len(points.names),
        samples=len(points.times),
        completeness=float(have.mean()) if have.size else math.nan,
        median_residual_px=float(np.median(residual)) if residual.size else math.nan,
        warnings=tuple(result.warnings),
    )


def _process(job: TrialJob):
    """``cine3d process`` of one trial, in this process."""
    from tracker.pipeline.options import load_options
    from tracker.pipeline.process import check_inputs, run_process
    from tracker.trial import TrialFolder

    options = load_options(job.args)
    if job.show_progress:
        import dataclasses

        options = dataclasses.replace(options, show_progress=True)
    check_inputs(options)  # a trial refused here leaves no output folder behind
    return run_process(options, TrialFolder(options.out))


@contextlib.contextmanager
def _one_cv_thread() -> Iterator[None]:
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(1)  # one trial per core already fills the cores
    try:
        yield
    finally:
        cv2.setNumThreads(before)


class _Prefix(logging.Filter):
    """Puts the trial's name in front of every record logged while it runs."""

    def __init__(self, name: str) -> None:
        super().__init__()
        self.trial = name

    def filter(self, record: logging.LogRecord) -> bool:
        record.msg, record.args = f"{self.trial}: {record.getMessage()}", None
        return True


@contextlib.contextmanager
def _trial_logging(job: TrialJob) -> Iterator[None]:
    """While the trial runs: the root logger at the job's level, every record named after the trial."""
    root = logging.getLogger()
    prefix = _Prefix(job.name)
    level = root.level
    root.setLevel(job.log_level)
    for handler in root.handlers:
        handler.addFilter(prefix)
    try:
        yield
    finally:
        for handler in root.handlers:
            handler.removeFilter(prefix)
        root.setLevel(level)


def run_trial(job: TrialJob) -> TrialOutcome:
    """Run one trial; whatever happens, return its outcome (nothing is raised)."""
    start = time.perf_counter()
    cameras = len(job.args.videos)

    def failed(error: str, final: bool) -> TrialOutcome:
        return TrialOutcome(job.name, "failed", error=error, cameras=cameras,
                            seconds=time.perf_counter() - start, final=final)

    with _trial_logging(job), _one_cv_thread():
        try:
            result = _process(job)
        except Cine3dError as error:
            return failed(str(error), final=True)
        except Exception as error:  # a bug in one trial must not stop the others
            log.exception("%s: internal error", job.name)
            return failed(f"internal error {type(error).__name__}: {error}; please report it", final=False)
    return TrialOutcome(job.name, "ok", seconds=time.perf_counter() - start, **_statistics(result))


def run_here(jobs: Iterable[TrialJob]) -> Iterator[tuple[TrialJob, TrialOutcome]]:
    """The trials one after the other in this process."""
    for job in jobs:
        yield job, run_trial(job)


def _init_local_worker(records, level: int) -> None:
    """A pool worker's set-up: log records to the batch's process, the pipeline imported."""
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(records)]
    root.setLevel(level)
    import tracker.pipeline.process  # noqa: F401  (imported now, while the first trials are handed out)


def run_local_pool(jobs: list[TrialJob], workers: int) -> Iterator[tuple[TrialJob, TrialOutcome]]:
    """The trials on ``workers`` spawned worker processes, each taking the next trial when free."""
    context = multiprocessing.get_context("spawn")
    records = context.Queue()
    relay = logging.handlers.QueueListener(records, LogRelay())
    relay.start()
    executor = concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_local_worker,
        initargs=(records, min(job.log_level for job in jobs)),
    )
    try:
        futures = {executor.submit(run_trial, job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            yield futures[future], _finished(future, futures[future])
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        relay.stop()


def _finished(future, job: TrialJob) -> TrialOutcome:
    """A future's outcome, or a non-final failure when its worker was lost."""
    try:
        return future.result()
    except Exception as error:  # the worker died (killed, out of memory) or the result did not come back
        return TrialOutcome(job.name, "failed", error=f"its worker was lost ({type(error).__name__}: {error})",
                            cameras=len(job.args.videos), final=False)


def require_dask():
    """The ``distributed`` module, or the usage error that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise ConfigError(DASK_MISSING) from None
    return distributed


def _quiet_cluster() -> dict:
    """Dask settings for a LocalCluster of our own, which runs a few long CPU-bound tasks.

    No ``MALLOC_TRIM_THRESHOLD_`` in the workers' environment: Dask sets it
    to 64 KiB to keep long-lived workers small, which makes glibc hand every
    freed image buffer back to the system and fault it in again — measured,
    a trial took 4.5 s of CPU in a Dask worker with it and 2.6 s without
    (2.2 s in a pool worker). No statistical profiler of the tasks (a sample
    every 10 ms), and the event loops' and monitors' ticks at seconds
    instead of 20-500 ms: a LocalCluster of 2 workers left idle for 15 s
    then takes 1.5 s of CPU instead of 3.2 s.
    """
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return {
        "distributed.nanny.pre-spawn-environ": environ,
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "1s",
        "distributed.admin.system-monitor.interval": "2s",
        "distributed.worker.memory.monitor-interval": "2s",
    }


@contextlib.contextmanager
def _client(scheduler: str, workers: int):
    """A Dask client: of a LocalCluster started here (``"local"``) or of the scheduler at ``scheduler``."""
    distributed = require_dask()
    if scheduler == "local":
        import dask

        with dask.config.set(_quiet_cluster()), \
                distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                         dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            yield client
        return
    try:
        client = distributed.Client(scheduler, timeout=10)
    except (OSError, TimeoutError, ValueError) as error:
        raise ConfigError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({error}); start one "
                          "(dask scheduler) and its workers, or check the address") from None
    with client:
        yield client


def run_on_dask(jobs: list[TrialJob], scheduler: str, workers: int) -> Iterator[tuple[TrialJob, TrialOutcome]]:
    """The trials as Dask tasks, one per trial, on the cluster ``scheduler`` names."""
    distributed = require_dask()
    with _client(scheduler, workers) as client:
        batch = uuid.uuid4().hex  # a key of its own: never the result of an earlier batch's task
        futures = {client.submit(run_trial, job, key=f"cine3d-trial-{job.name}-{batch}", pure=False): job
                   for job in jobs}
        try:
            for future in distributed.as_completed(futures):
                yield futures[future], _finished(future, futures[future])
        finally:
            client.cancel(list(futures))
