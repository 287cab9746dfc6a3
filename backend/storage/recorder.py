"""Writing a run as it goes: buffered samples, committed at least every `flush_interval_s`.

A flush commits one chunk per channel (and the gain changes since the last flush) in one
transaction, so a crash loses at most the samples since the last flush and leaves every
channel of the run the same length. Time `t` is stored from the run's first sample, so
that float32 keeps sub-millisecond resolution for hours whatever the loop's clock reads.
At start-up, `mark_unfinished_runs_aborted` (in
backend.storage.runs) closes the runs a crash left `running`.

One recorder belongs to one thread; its calls block on the database.
"""

import time
from collections.abc import Callable, Mapping
from datetime import datetime
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from sqlalchemy.engine import Engine
from sqlmodel import Session

from backend.simulation.metrics import Metrics
from backend.storage.models import (
    LoopTiming,
    Run,
    RunCreate,
    RunGainChange,
    RunSignalChunk,
    RunStatus,
    utc_now,
)
from backend.storage.signals import CHANNELS, EXTRA_CHANNELS, encode_chunk

DEFAULT_FLUSH_INTERVAL_S = 1.0
T = CHANNELS.index("t")
ANGLE = CHANNELS.index("angle")


ALL_CHANNELS = CHANNELS + EXTRA_CHANNELS


def columns_of(samples: np.ndarray | Mapping[str, ArrayLike]) -> list[np.ndarray]:
    """Samples as one float64 array per channel, in CHANNELS order (then EXTRA_CHANNELS,
    when given: all of them).

    `samples` is an array of shape (T, 7) in CHANNELS order or (T, 10) with the extra
    channels after them, or a mapping channel -> (T,).
    """
    if isinstance(samples, Mapping):
        names = set(samples)
        if names != set(CHANNELS) and names != set(ALL_CHANNELS):
            raise ValueError(
                f"samples need exactly the channels {', '.join(CHANNELS)} (and optionally"
                f" all of {', '.join(EXTRA_CHANNELS)}); got {', '.join(samples)}"
            )
        order = CHANNELS if names == set(CHANNELS) else ALL_CHANNELS
        columns = [np.asarray(samples[channel], dtype=np.float64) for channel in order]
    else:
        block = np.asarray(samples, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] not in (len(CHANNELS), len(ALL_CHANNELS)):
            raise ValueError(
                f"samples must have shape (T, {len(CHANNELS)}), not {block.shape} (or"
                f" (T, {len(ALL_CHANNELS)}) with {', '.join(EXTRA_CHANNELS)} after them)"
            )
        columns = list(block.T)
    lengths = {column.shape for column in columns}
    if len(lengths) != 1 or columns[0].ndim != 1:
        raise ValueError(f"channels need 1-D arrays of one length; got shapes {lengths}")
    return columns


class RunRecorder:
    """Records one run: creating it inserts the run (status `running`, `started_at` when
    the run started: default now); then `append` and `record_gain_change` as the run goes,
    and `finish`."""

    def __init__(
        self,
        engine: Engine,
        run: RunCreate,
        *,
        clock: Callable[[], float] = time.monotonic,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        started_at: datetime | None = None,
    ):
        with Session(engine) as session:
            row = Run.model_validate(run, update={"started_at": started_at or utc_now()})
            session.add(row)
            session.commit()
            self.run_id: int = row.id
        self.engine = engine
        self.clock = clock
        self.flush_interval_s = flush_interval_s
        self._pending: list[list[np.ndarray]] = []
        self._pending_gain_changes: list[RunGainChange] = []
        self._next_seq = 0
        self._width: int | None = None
        """Channels per sample, from the first batch on (7, or 10 with the extras)."""
        self._t0: float | None = None
        self._start_angle_deg: float | None = None
        """The first sample's angle, written with the first flush that holds it."""
        self._last_flush = clock()
        self._finished = False

    def append(self, samples: np.ndarray | Mapping[str, ArrayLike]) -> None:
        """Buffer a batch of samples (see `columns_of`); flush if the last was long enough ago."""
        self._check_open()
        columns = columns_of(samples)
        if self._width is not None and len(columns) != self._width:
            raise ValueError(
                f"samples of {len(columns)} channels after samples of {self._width}:"
                " a run's batches all have the extra channels or none"
            )
        if len(columns[0]):
            self._width = len(columns)
            if self._t0 is None:
                self._t0 = float(columns[T][0])
                self._start_angle_deg = float(np.degrees(columns[ANGLE][0]))
            columns[T] = columns[T] - self._t0
            self._pending.append(columns)
        self.flush_if_due()

    def record_gain_change(self, tick: int, controller_type: str, gains: Mapping[str, Any]) -> None:
        """Note the controller and gains in force from `tick` on, counted from the run's
        first sample (written at the next flush)."""
        self._check_open()
        change = RunGainChange(
            run_id=self.run_id, tick=tick, controller_type=controller_type, gains=dict(gains)
        )
        self._pending_gain_changes.append(change)

    def flush_if_due(self) -> None:
        """Flush if `flush_interval_s` has passed since the last flush (call it on a timer
        when samples may stop coming)."""
        if self.clock() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Commit the buffered samples and gain changes. On a database error they stay
        buffered for the next flush, and the error is raised."""
        with Session(self.engine) as session:
            self._write_pending(session)
            session.commit()
        self._clear_pending()

    def finish(
        self,
        status: RunStatus | str,
        reason: str | None = None,
        metrics: Metrics | Mapping[str, float | bool | None] | None = None,
        timing: LoopTiming | Mapping[str, float | int] | None = None,
        ended_at: datetime | None = None,
        twin: Mapping[str, Any] | None = None,
    ) -> None:
        """Commit what is buffered and close the run, in one transaction. `timing` may be
        the worker's timing summary as it is (its extra keys are kept); `metrics` a
        Metrics or the dict to store; `twin` the run's digital-twin summary (`run.twin`)."""
        self._check_open()
        status = RunStatus(status)
        if status is RunStatus.running:
            raise ValueError("a run finishes as completed, stopped or aborted, not running")
        with Session(self.engine) as session:
            self._write_pending(session)
            run = session.get_one(Run, self.run_id)
            run.status = status
            run.reason = reason
            run.metrics = metrics.as_dict() if isinstance(metrics, Metrics) else metrics
            run.timing = None if timing is None else LoopTiming.model_validate(timing).model_dump()
            run.ended_at = ended_at or utc_now()
            run.twin = None if twin is None else dict(twin)
            session.commit()
        self._clear_pending()
        self._finished = True

    def _write_pending(self, session: Session) -> None:
        if self._start_angle_deg is not None:
            session.get_one(Run, self.run_id).start_angle_deg = self._start_angle_deg
        if self._pending:
            columns = zip(*self._pending, strict=True)
            for channel, parts in zip(ALL_CHANNELS, columns, strict=False):
                session.add(
                    RunSignalChunk(
                        run_id=self.run_id,
                        channel=channel,
                        seq=self._next_seq,
                        data=encode_chunk(np.concatenate(parts)),
                    )
                )
        session.add_all(self._pending_gain_changes)

    def _clear_pending(self) -> None:
        self._start_angle_deg = None
        if self._pending:
            self._next_seq += 1
        self._pending = []
        self._pending_gain_changes = []
        self._last_flush = self.clock()

    def _check_open(self) -> None:
        if self._finished:
            raise RuntimeError(f"run {self.run_id} is finished; it records nothing more")
