"""The camera lanes' worker pool: what the workers log reaches this process."""

from __future__ import annotations

import logging

from tracker.stages.scanning import worker_pool


def test_no_pool_without_spare_cores():
    with worker_pool(0) as pool:
        assert pool is None


def test_workers_log_through_this_process(caplog):
    caplog.set_level(logging.INFO)
    with worker_pool(1) as pool:
        assert not pool.started
        worker_log = logging.getLogger("tracker.stages.relay_test")
        pool.submit(worker_log.info, "from a worker: %s", "cam9").result()
        pool.submit(worker_log.debug, "below the level: %s", "cam9").result()
        assert pool.started
    assert [r.getMessage() for r in caplog.records if r.name == "tracker.stages.relay_test"] == [
        "from a worker: cam9"
    ]
