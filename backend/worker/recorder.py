"""Runs as the backend assembles them: samples from the ring (by their `run_id` column),
configuration and every change from the worker's events (timestamped by tick)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from backend.simulation.runner import COLUMNS
from backend.worker.ring import FIELD, SampleBatch
from backend.worker.timing import timing_summary

SIGNALS = COLUMNS
"""A run's recorded columns: the same as an offline run's."""


@dataclass
class RunRecord:
    """One run: every tick from `first_tick` to `last_tick`, its configuration at the start,
    the `changes` (controller, gains, reference events) during it, and how it ended."""

    run_id: int
    first_tick: int
    controller: str
    gains: dict[str, Any]
    term_names: list[str]
    reference: dict[str, Any] | None
    duration_s: float | None
    changes: list[dict[str, Any]] = field(default_factory=list)
    status: str = "running"
    reason: str | None = None
    last_tick: int | None = None
    samples: np.ndarray | None = None
    lost: int = 0
    timing: dict[str, float | int] = field(default_factory=dict)
    experiment: dict[str, Any] | None = None
    """For an identification experiment: its `plan` (class name), `mode`, `n_ticks`."""

    @property
    def finished(self) -> bool:
        return self.samples is not None

    def signal(self, name: str) -> np.ndarray:
        """A column of the samples; `t` from the start of the run."""
        column = self.samples[:, FIELD[name]]
        return column - column[0] if name == "t" and len(column) else column

    def table(self) -> np.ndarray:
        """The signals in `SIGNALS` order (the CSV columns of `flexlab simulate`)."""
        return np.column_stack([self.signal(name) for name in SIGNALS])


class RunRecorder:
    """Feed it every event and every sample batch, in any interleaving."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.runs: dict[int, RunRecord] = {}
        self.active: RunRecord | None = None
        self._chunks: dict[int, list[np.ndarray]] = {}
        self._last_tick_seen = -1

    def feed_event(self, event: dict[str, Any]) -> None:
        kind = event["event"]
        if kind == "run_started":
            record = RunRecord(
                run_id=event["run_id"],
                first_tick=event["tick"],
                controller=event["controller"],
                gains=event["gains"],
                term_names=event["term_names"],
                reference=event["reference"],
                duration_s=event["duration_s"],
                experiment=event.get("experiment"),
            )
            self.runs[record.run_id] = self.active = record
        elif kind in ("controller", "reference") and self.active is not None:
            if event["tick"] > self.active.first_tick:
                self.active.changes.append(event)
        elif kind == "run_ended":
            record = self.runs[event["run_id"]]
            record.status, record.reason = event["status"], event["reason"]
            record.last_tick = event["last_tick"]
            if record is self.active:
                self.active = None
            self._finish_ready()

    def feed_samples(self, batch: SampleBatch) -> None:
        data = batch.data
        if not len(data):
            return
        run_ids = data[:, FIELD["run_id"]]
        for run_id in np.unique(run_ids[run_ids > 0]):
            self._chunks.setdefault(int(run_id), []).append(data[run_ids == run_id])
        self._last_tick_seen = int(data[-1, FIELD["tick"]])
        self._finish_ready()

    def abort_active(self, reason: str) -> None:
        """The worker is gone: end the active run with what arrived."""
        if self.active is not None:
            record, self.active = self.active, None
            record.status, record.reason = "aborted", reason
            record.last_tick = self._last_tick_seen
            self._finish(record)

    def _finish_ready(self) -> None:
        for record in self.runs.values():
            ended = record.last_tick is not None and not record.finished
            if ended and self._last_tick_seen >= record.last_tick:
                self._finish(record)

    def _finish(self, record: RunRecord) -> None:
        chunks = self._chunks.pop(record.run_id, [])
        width = len(FIELD)
        record.samples = np.concatenate(chunks) if chunks else np.empty((0, width))
        expected = max(record.last_tick - record.first_tick + 1, 0)
        record.lost = expected - len(record.samples)
        record.timing = timing_summary(record.samples, self.period_s)
