"""The run's worker pool: what the workers log and count reaches this process."""

from __future__ import annotations

import logging

from tracker.parallel import progress_to, report_progress, spare_cores, worker_pool


def test_no_pool_without_spare_cores():
    assert spare_cores(1) == 0
    with worker_pool(0) as pool:
        assert pool is None


def test_workers_log_through_this_process(caplog):
    caplog.set_level(logging.INFO)
    with worker_pool(1) as pool:
        worker_log = logging.getLogger("tracker.stages.relay_test")
        pool.submit(worker_log.info, "from a worker: %s", "cam9").result()
        pool.submit(worker_log.debug, "below the level: %s", "cam9").result()
        pool.submit(report_progress, 25).result()
        assert pool.progress.get(timeout=5) == 25
        assert pool.ready()  # started and imported: it ran jobs submitted after its start-up one
    assert [r.getMessage() for r in caplog.records if r.name == "tracker.stages.relay_test"] == [
        "from a worker: cam9"
    ]


def test_progress_goes_where_this_process_points_it():
    import queue

    counts = queue.SimpleQueue()
    report_progress(3)  # nowhere to go: dropped
    with progress_to(counts):
        report_progress(8)
    report_progress(5)
    assert [counts.get_nowait() for _ in range(counts.qsize())] == [8]
