"""Runs as the backend assembles them: samples from the ring (by their `run_id` column),
configuration and every change from the worker's events (timestamped by tick)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from backend.control.twin import TWIN_SIGNALS
from backend.simulation.runner import COLUMNS
from backend.worker.ring import (
    FIELD,
    FLAG_TWIN_MISMATCH,
    PREDICTED_FIELDS,
    TWIN_RMS_FIELDS,
    SampleBatch,
)
from backend.worker.timing import timing_summary

SIGNALS = COLUMNS
"""A run's recorded columns: the same as an offline run's."""
STORED_SIGNALS = SIGNALS + PREDICTED_FIELDS
"""What the app stores of a run: the signals, then the digital twin's predictions."""
TWIN_EVENTS = ("twin_mismatch", "twin_match")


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
    twin_model: str | None = None
    """The digital twin's model when the run started (None: no twin)."""
    twin_events: list[dict[str, Any]] = field(default_factory=list)
    """The twin's twin_mismatch / twin_match events during the run."""
    started_at: datetime = field(default_factory=lambda: datetime.now(UTC))
    ended_at: datetime | None = None
    """Wall-clock times of the run_started / run_ended events as they arrive, in the order
    the worker sent them: a run never starts before the one before it ended."""

    @property
    def finished(self) -> bool:
        return self.samples is not None

    def signal(self, name: str) -> np.ndarray:
        """A column of the samples; `t` from the start of the run."""
        column = self.samples[:, FIELD[name]]
        return column - column[0] if name == "t" and len(column) else column

    def twin_summary(self, period_s: float) -> dict[str, Any] | None:
        """`run.twin`: the twin's `model`, whether it flagged a `mismatch` in any tick of
        the run, its `events` ({t, signals, reason} or {t, match: true}; t: the sample's
        time from the run's start) and the largest windowed innovation RMS per signal
        (`residual_rms_max`); None for a run without a twin."""
        if self.twin_model is None:
            return None
        samples = self.samples if self.samples is not None else np.empty((0, len(FIELD)))
        flags = samples[:, FIELD["flags"]].astype(np.int64)
        rms_max: dict[str, float | None] = {}
        for signal, name in zip(TWIN_SIGNALS, TWIN_RMS_FIELDS, strict=True):
            column = samples[:, FIELD[name]]
            finite = column[np.isfinite(column)]
            rms_max[signal] = float(finite.max()) if len(finite) else None
        ticks, times = samples[:, FIELD["tick"]], samples[:, FIELD["t"]]
        events = []
        for event in self.twin_events:
            row = np.searchsorted(ticks, event["tick"])  # the samples' t: lateness included
            if row < len(ticks) and ticks[row] == event["tick"]:
                t = round(float(times[row] - times[0]), 6)
            else:  # its sample was lost
                t = round((event["tick"] - self.first_tick) * period_s, 6)
            if event["event"] == "twin_mismatch":
                events.append({"t": t, "signals": event["signals"], "reason": event["reason"]})
            else:
                events.append({"t": t, "match": True})
        return {
            "model": self.twin_model,
            "mismatch": bool(np.any(flags & FLAG_TWIN_MISMATCH)),
            "events": events,
            "residual_rms_max": rms_max,
        }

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
                twin_model=event.get("twin_model"),
            )
            self.runs[record.run_id] = self.active = record
        elif kind in TWIN_EVENTS and self.active is not None:
            self.active.twin_events.append(event)
        elif kind in ("controller", "reference") and self.active is not None:
            if event["tick"] > self.active.first_tick:
                self.active.changes.append(event)
        elif kind == "run_ended":
            record = self.runs[event["run_id"]]
            record.status, record.reason = event["status"], event["reason"]
            record.last_tick = event["last_tick"]
            record.ended_at = datetime.now(UTC)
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
            record.ended_at = datetime.now(UTC)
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
