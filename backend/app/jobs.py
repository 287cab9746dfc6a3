"""The app's process pool and its job registry: heavy computation off the event loop and
out of the hardware worker.

`Jobs.run(fn, *args)` computes one task in the pool and waits for it (from a sync route,
i.e. FastAPI's thread pool, or a service thread). `Jobs.submit(kind, parts, combine)`
starts a long job of several pool tasks and returns its id at once; its tasks go to the
local pool one after the other (a quick task waits for one of them at most; on a Dask
cluster one per worker thread at a time), its progress is the fraction of tasks done, and
`combine(results)` (in the pool too, with the results in the order of the tasks) makes its
result.
The pool starts on first use: `backend.simulation.executor.executor_from(scheduler)`, the
local pool of spawned processes (the web process has threads) or, when the setting
`dask_scheduler` names one, a Dask distributed cluster.
"""

from __future__ import annotations

import functools
import itertools
import logging
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from typing import Any

from backend.app.errors import Conflict, Unavailable
from backend.simulation.executor import DaskExecutor, default_workers, executor_from

log = logging.getLogger(__name__)

RUN_TIMEOUT_S = 120.0
MAX_RUNNING_JOBS = 2
"""More long jobs at once get 409: each would delay every other computation."""
KEEP_JOBS = 100
"""Finished jobs kept for GET /api/jobs/{id} (the oldest are forgotten first)."""
SHUT_DOWN = "cancelled: the app shut down"


@dataclass
class Job:
    id: str
    kind: str
    total: int
    done: int = 0
    status: str = "running"
    """running, completed or failed."""
    result: Any = None
    error: str | None = None
    started: float = field(default_factory=time.monotonic)
    ended: float | None = None

    def public(self) -> dict[str, Any]:
        elapsed = (self.ended or time.monotonic()) - self.started
        fraction = self.done / self.total if self.total else 1.0
        eta = None
        if self.status == "running" and 0.0 < fraction < 1.0:
            eta = elapsed * (1.0 - fraction) / fraction
        return {
            "id": self.id,
            "kind": self.kind,
            "status": self.status,
            "progress": {"fraction": fraction, "elapsed_s": elapsed, "eta_s": eta},
            "result": self.result,
            "error": self.error,
        }


class Jobs:
    def __init__(self, workers: int | None = None, scheduler: str = "") -> None:
        """`workers`: the local pool's processes; `scheduler`: a Dask scheduler's address
        (empty: the local pool)."""
        self.workers = workers or default_workers()
        self.scheduler = scheduler
        self._pool: Executor | None = None
        self._lock = threading.Lock()
        self._jobs: dict[str, Job] = {}
        self._ids = itertools.count(1)
        self._closed = False

    @property
    def pool(self) -> Executor:
        with self._lock:
            if self._closed:
                raise Unavailable("the app is shutting down: no new computations")
            if self._pool is None:
                try:
                    self._pool = executor_from(self.scheduler, self.workers)
                except (OSError, ValueError) as exc:  # a named Dask scheduler out of reach
                    raise Unavailable(
                        f"the Dask scheduler {self.scheduler} cannot be reached: {exc}"
                    ) from None
            return self._pool

    def run(self, fn: Callable[..., Any], *args: Any, timeout_s: float = RUN_TIMEOUT_S) -> Any:
        """fn(*args) in the pool; its result (or its exception)."""
        return self.pool.submit(fn, *args).result(timeout_s)

    def submit_one(self, fn: Callable[..., Any], *args: Any) -> Future:
        return self.pool.submit(fn, *args)

    def submit(
        self,
        kind: str,
        parts: Sequence[tuple[Callable[..., Any], tuple]],
        combine: Callable[[list[Any]], Any],
    ) -> Job:
        """A job of the tasks `parts` ((fn, args) each); `combine(results)` gives its result."""
        job = Job(f"{kind}-{next(self._ids)}", kind, total=len(parts))
        with self._lock:
            running = sum(j.status == "running" for j in self._jobs.values())
            if running >= MAX_RUNNING_JOBS:
                raise Conflict(
                    f"{running} jobs are running: wait for one to end (GET /api/jobs/{{id}})"
                )
            self._jobs[job.id] = job
            finished = [j for j in self._jobs.values() if j.status != "running"]
            for old in finished[: max(len(finished) - KEEP_JOBS, 0)]:
                del self._jobs[old.id]
        results: list[Any] = [None] * len(parts)
        position = [0]
        """The next part to start."""

        def finish(error: str | None, result: Any = None) -> None:
            with self._lock:
                if job.status != "running":
                    return
                job.status = "failed" if error else "completed"
                job.error, job.result, job.ended = error, result, time.monotonic()

        def failed(exc: Exception) -> None:
            """A part or `combine` failed, or the pool shut down under the job."""
            if self._closed:
                finish(SHUT_DOWN)
                return
            log.warning("job %s failed: %s", job.id, exc)
            finish(f"{type(exc).__name__}: {exc}")

        def combined(future: Future) -> None:
            try:
                finish(None, future.result())
            except Exception as exc:
                failed(exc)

        def next_part(index: int | None, future: Future | None) -> None:
            """Store the part that ended, start the next one (or `combine` after the last):
            so the local pool has one part of a job at a time (a quick task waits for one
            part at most), a Dask cluster one per worker thread (`_lanes`)."""
            try:
                with self._lock:
                    if job.status != "running":
                        return
                if future is not None:
                    results[index] = future.result()
                    with self._lock:
                        job.done += 1
                        last = job.done == len(parts)
                    if last:
                        self.pool.submit(combine, results).add_done_callback(combined)
                        return
                with self._lock:
                    i = position[0]
                    position[0] += 1
                if i < len(parts):
                    fn, args = parts[i]
                    self.pool.submit(fn, *args).add_done_callback(functools.partial(next_part, i))
                elif not parts:
                    self.pool.submit(combine, results).add_done_callback(combined)
            except Exception as exc:
                failed(exc)

        try:
            lanes = self._lanes()
        except Exception as exc:
            failed(exc)
            return job
        for _ in range(max(1, min(lanes, len(parts)))):
            next_part(None, None)
        return job

    def _lanes(self) -> int:
        """Parts of one job in flight at once: 1 on the local pool, the worker threads of a
        Dask cluster (each a separate CPU there, none the hardware loop's)."""
        pool = self.pool
        if isinstance(pool, DaskExecutor):
            return max(1, sum(pool.client.nthreads().values()))
        return 1

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def shutdown(self) -> None:
        """Cancel what waits, let the running tasks end; running jobs end failed."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
