"""Stored runs fed from the worker: samples streamed from the ring into the storage
recorder (flushed at least every second; the signals and the digital twin's predictions),
gain changes, and the end with metrics, timing and the twin's summary (`run.twin`).

One thread polls every `poll_s`; all database writes happen on it (one recorder, one thread).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from dataclasses import dataclass, field
from datetime import datetime

from sqlalchemy.exc import SQLAlchemyError

from backend.simulation.metrics import step_metrics
from backend.storage.models import RunStatus
from backend.storage.recorder import RunRecorder as StoredRun
from backend.storage.verdict import honest_metrics
from backend.worker import SIGNALS, STORED_SIGNALS, EStop, HardwareWorker, RunRecord
from backend.worker.ring import FIELD
from hardware.params import MOTOR_CURRENT_LIMIT_A

log = logging.getLogger(__name__)

SIGNAL_COLUMNS = [FIELD[name] for name in STORED_SIGNALS]
SHUTDOWN_REASON = "server shut down"
"""The reason of a run the server's shutdown aborted."""


@dataclass
class TrackedRun:
    """A stored run (`run_id`) and the worker's run behind it (`worker_run_id`)."""

    run_id: int
    worker_run_id: int
    stored: StoredRun
    ring_index: int
    label: str | None
    duration_s: float | None
    appended: int = 0
    changes_seen: int = 0
    recording_error: str | None = None
    done: threading.Event = field(default_factory=threading.Event)
    identification_id: int | None = None
    """Set for an identification experiment's run (its row in the identification table)."""


class RunPersister:
    def __init__(self, worker: HardwareWorker, poll_s: float = 0.2) -> None:
        self.worker = worker
        self.poll_s = poll_s
        self._lock = threading.Lock()
        self._runs: dict[int, TrackedRun] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="run-persister", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def track(self, run: TrackedRun) -> None:
        """Store `run`; the worker keeps its samples from `ring_index` on until read."""
        self.worker.hold(run.run_id, run.ring_index)
        with self._lock:
            self._runs[run.run_id] = run

    def active(self) -> TrackedRun | None:
        """The run executing on the worker (not one that ended and is being stored)."""
        with self._lock:
            runs = list(self._runs.values())
        for run in runs:
            record = self.worker.run(run.worker_run_id)
            if record is None or not record.finished:
                return run
        return None

    def pending(self) -> list[TrackedRun]:
        """Every run still tracked: executing, or ended and not yet stored."""
        with self._lock:
            return list(self._runs.values())

    def tracked(self, run_id: int) -> TrackedRun | None:
        with self._lock:
            return self._runs.get(run_id)

    def stop(self) -> None:
        """Persist what arrived; close the runs still open as aborted."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.step()
        with self._lock:
            remaining = list(self._runs.values())
        for run in remaining:
            try:
                self._close(run, RunStatus.aborted, SHUTDOWN_REASON, None)
            except (SQLAlchemyError, OSError) as exc:  # the restart marks it aborted
                log.error("run %d could not be closed at shut-down: %s", run.run_id, exc)

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self.step()
            except Exception:
                log.exception("persisting runs failed; retrying")

    def step(self) -> None:
        """One pass: new samples and gain changes of each run; finish the ended ones."""
        with self._lock:
            runs = list(self._runs.values())
        for run in runs:
            try:
                self._step_run(run)
            except (SQLAlchemyError, OSError) as exc:
                self._recording_failed(run, exc)

    def _step_run(self, run: TrackedRun) -> None:
        record = self.worker.run(run.worker_run_id)
        if record is not None and record.finished:
            self._finish(run, record)
            return
        batch = self.worker.read_samples(run.ring_index)
        run.ring_index = batch.next_index
        self.worker.hold(run.run_id, run.ring_index)
        rows = batch.data[batch.data[:, FIELD["run_id"]] == run.worker_run_id]
        if record is not None:
            self._record_gain_changes(run, record)
        if len(rows):
            run.appended += len(rows)  # buffered even if the flush below fails
            run.stored.append(rows[:, SIGNAL_COLUMNS])
        else:
            run.stored.flush_if_due()

    def _recording_failed(self, run: TrackedRun, exc: Exception) -> None:
        """The database refuses the run's data (disk full, database gone): a run that
        cannot be recorded must not go on moving the motor. E-stop (once per run); the
        buffered data is retried every pass, and a restart marks the run aborted."""
        if run.recording_error is not None:
            return
        run.recording_error = " ".join(str(getattr(exc, "orig", None) or exc).split())
        log.error("run %d cannot be recorded: %s; E-stop", run.run_id, run.recording_error)
        record = self.worker.run(run.worker_run_id)
        if record is None or not record.finished:
            with contextlib.suppress(RuntimeError):  # the worker is gone: nothing to stop
                self.worker.command(EStop(f"recording failed: {run.recording_error}"))

    def _record_gain_changes(self, run: TrackedRun, record: RunRecord) -> None:
        for change in record.changes[run.changes_seen :]:
            if change["event"] == "controller":
                tick = change["tick"] - record.first_tick
                gains = {**change["gains"], **change.get("ran", {})}  # as it ran: an LQR's K
                run.stored.record_gain_change(tick, change["name"], gains)
        run.changes_seen = len(record.changes)

    def _finish(self, run: TrackedRun, record: RunRecord) -> None:
        self._record_gain_changes(run, record)
        rest = record.samples[run.appended :]
        if len(rest):
            run.stored.append(rest[:, SIGNAL_COLUMNS])
        metrics = None
        if len(record.samples):
            config = self.worker.config
            metrics = run_metrics(record, config.period_s, run.duration_s, config.current_limit_a)
        twin = record.twin_summary(self.worker.config.period_s)
        status = RunStatus(record.status)
        metrics = honest_metrics(status, metrics)
        self._close(run, status, record.reason, metrics, record.timing, twin, record.ended_at)

    def _close(
        self,
        run: TrackedRun,
        status: RunStatus,
        reason: str | None,
        metrics: dict[str, float | bool | None] | None,
        timing: dict | None = None,
        twin: dict | None = None,
        ended_at: datetime | None = None,
    ) -> None:
        run.stored.finish(
            status, reason, metrics=metrics, timing=timing, twin=twin, ended_at=ended_at
        )
        with self._lock:
            self._runs.pop(run.run_id, None)
        self.worker.release(run.run_id)
        run.done.set()
        log.info("run %d %s: %s", run.run_id, status.value, reason)


def run_metrics(
    record: RunRecord,
    period_s: float,
    requested_s: float | None,
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
) -> dict[str, float | bool | None]:
    """A run's step metrics over its stored `t` and its travel from the first sample (the
    current limit: the worker's), with `duration_s` (the loop time the samples cover) and
    `complete` (false when that is less than the requested duration)."""
    signals = {name: record.signal(name) for name in SIGNALS}
    t = signals["t"]
    metrics = step_metrics(
        period_s,
        signals["reference"],
        signals["angle"],
        signals["effort"],
        signals["base_strain"],
        signals["second_strain"],
        t=t,
        current_limit_a=current_limit_a,
    )[0].as_dict()
    duration_s = float(t[-1] - t[0]) + period_s
    complete = requested_s is None or duration_s >= requested_s - 0.5 * period_s
    return {**metrics, "duration_s": duration_s, "complete": complete}
