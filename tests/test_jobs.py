"""The app's job pool (real spawned processes): a job's parts run one after the other and
combine; shutting the pool down ends a running job as cancelled and starts no new pool."""

import pytest
from test_worker_process import wait_for

from backend.app.errors import Unavailable
from backend.app.jobs import SHUT_DOWN, Jobs


def test_a_job_runs_its_parts_and_combines_them():
    jobs = Jobs(workers=1)
    try:
        job = jobs.submit("sums", [(sum, (range(n),)) for n in (10, 100, 1000)], sum)
        wait_for(lambda: job.status != "running", what="the job")
        assert (job.status, job.done, job.result) == ("completed", 3, 45 + 4950 + 499500)
        assert job.public()["progress"]["fraction"] == 1.0
    finally:
        jobs.shutdown()


def test_shutdown_cancels_a_running_job_quietly_and_refuses_new_work(caplog):
    jobs = Jobs(workers=1)
    slow_part = (sum, (range(3_000_000),))
    job = jobs.submit("slow", [slow_part] * 50, sum)
    wait_for(lambda: job.done >= 1, what="the first part")
    jobs.shutdown()
    wait_for(lambda: job.status != "running", what="the job to end")
    assert (job.status, job.error) == ("failed", SHUT_DOWN) and job.done < 50
    assert jobs._pool is None  # the callbacks did not start a new pool
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    with pytest.raises(Unavailable, match="shutting down"):
        jobs.run(sum, range(3))
