"""A single-writer shared-memory ring of samples with a monotonically increasing write index.

Layout: an int64 header (`write_index` = samples written so far, then the loop's
heartbeat) followed by `capacity` rows of `SAMPLE_FIELDS` float64. The writer fills row
`i % capacity`, then publishes `write_index = i + 1`; a reader copies whole batches since an
index it keeps and learns how many samples it lost if it fell more than `capacity` behind.
Stores are ordered on x86 (TSO), so a published index never exposes a half-written row.

The heartbeat (`beat`, `set_driving`, read by `heartbeat`) lets the backend see a tick that
does not complete: the next tick's deadline and the last tick's completion (monotonic ns,
CLOCK_MONOTONIC: one clock for every process), and whether the tick in progress drives the
motor. The backend keeps its `consumed` index there too (the samples it has taken): a
simulator faster than real time never writes over samples not consumed (`backlog`).
"""

from __future__ import annotations

from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from backend.control.twin import PREDICTED_FIELDS

TERM_SLOTS = 12
TWIN_RMS_FIELDS = ("twin_rms_angle", "twin_rms_base_strain", "twin_rms_second_strain")
"""The twin's windowed innovation RMS of its TWIN_SIGNALS (the status's `residual_rms`)."""
SAMPLE_FIELDS = (
    "tick",
    "t",
    "reference",
    "angle",
    "speed",
    "base_strain",
    "second_strain",
    "effort",
    "flags",
    "run_id",
    "lateness_s",
    "compute_s",
    *(f"term_{i}" for i in range(TERM_SLOTS)),
    *PREDICTED_FIELDS,
    *TWIN_RMS_FIELDS,
)
"""One row per tick: tick index, tick time [s] (deadline since start), the controller's
sample (rad, rad/s, V, V), effort [A] as commanded, state `flags` (FLAG_*), the active
run (0: none), start lateness and compute time [s], the controller's terms (NaN unused),
the digital twin's prediction of this tick's angle and strains (rad, V, V; made before
this tick's measurement corrected it) and its windowed innovation RMS per signal (NaN
without a twin, or in a tick whose read failed)."""
FIELD = {name: i for i, name in enumerate(SAMPLE_FIELDS)}

FLAG_ENABLED = 1
FLAG_RUN = 2
FLAG_ESTOP = 4
FLAG_OVERRUN = 8
FLAG_DAQ_FAULT = 16
FLAG_TWIN_MISMATCH = 32
"""The digital twin's residual monitor reports a mismatch (a notice, not a trip)."""

_HEADER_BYTES = 64
_WRITE_INDEX, _DEADLINE, _COMPLETED, _DRIVING, _CONSUMED = range(5)


@dataclass(frozen=True)
class Heartbeat:
    """The loop's progress as the ring header holds it (all 0 before the loop's first beat)."""

    deadline_ns: int
    """The deadline of the tick in progress (the next one) [monotonic ns]."""
    completed_ns: int
    """When the last tick completed [monotonic ns]."""
    driving: bool
    """Whether the tick in progress drives the motor (set once its commands applied)."""


_ROW_BYTES = 8 * len(SAMPLE_FIELDS)


@dataclass(frozen=True)
class SampleBatch:
    """Samples `first_index` .. `next_index - 1` (rows of `data`); `lost` were overwritten."""

    first_index: int
    next_index: int
    lost: int
    data: np.ndarray

    def column(self, name: str) -> np.ndarray:
        return self.data[:, FIELD[name]]


class SampleRing:
    """The ring over a `SharedMemory` block; `create` in the backend, `attach` in the worker."""

    def __init__(self, shm: shared_memory.SharedMemory, capacity: int, owner: bool) -> None:
        self.shm = shm
        self.capacity = capacity
        self._owner = owner
        self._header = np.ndarray((5,), dtype=np.int64, buffer=shm.buf)
        self._rows = np.ndarray(
            (capacity, len(SAMPLE_FIELDS)), dtype=np.float64, buffer=shm.buf, offset=_HEADER_BYTES
        )

    @classmethod
    def create(cls, capacity: int) -> SampleRing:
        if capacity < 2:
            raise ValueError(f"ring capacity must be at least 2 samples, got {capacity!r}")
        shm = shared_memory.SharedMemory(create=True, size=_HEADER_BYTES + capacity * _ROW_BYTES)
        ring = cls(shm, capacity, owner=True)
        ring._header[:] = 0
        return ring

    @classmethod
    def attach(cls, name: str, capacity: int) -> SampleRing:
        return cls(shared_memory.SharedMemory(name=name), capacity, owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    @property
    def write_index(self) -> int:
        return int(self._header[_WRITE_INDEX])

    # -- writer (the loop thread): no allocation ---------------------------------------------

    def write(self, row: np.ndarray) -> None:
        index = self._header[_WRITE_INDEX]
        self._rows[index % self.capacity] = row
        self._header[_WRITE_INDEX] = index + 1

    def beat(self, completed_ns: int, deadline_ns: int) -> None:
        """A tick completed at `completed_ns`; the next one's deadline is `deadline_ns`
        (stored first: a reader never sees a new completion with the old deadline)."""
        self._header[_DEADLINE] = deadline_ns
        self._header[_COMPLETED] = completed_ns

    def set_driving(self, driving: bool) -> None:
        self._header[_DRIVING] = driving

    def backlog(self) -> int:
        """Samples written that the backend has not consumed yet."""
        header = self._header
        return int(header[_WRITE_INDEX] - header[_CONSUMED])

    # -- reader (the backend) ----------------------------------------------------------------

    def heartbeat(self) -> Heartbeat:
        header = self._header
        return Heartbeat(int(header[_DEADLINE]), int(header[_COMPLETED]), bool(header[_DRIVING]))

    def clear_heartbeat(self) -> None:
        """Forget the heartbeat of a worker that is gone (its successor beats afresh)."""
        self._header[_DEADLINE:_CONSUMED] = 0

    def consume(self, index: int) -> None:
        """The backend has taken every sample before `index` (the writer may reuse them)."""
        self._header[_CONSUMED] = index

    def newest_flags(self) -> int:
        """The flags of the newest published sample (0 before the first)."""
        index = self.write_index
        return 0 if index == 0 else int(self._rows[(index - 1) % self.capacity, FIELD["flags"]])

    def read_since(self, index: int) -> SampleBatch:
        """Every sample from `index` on that is still in the ring, copied."""
        written = self.write_index
        if not 0 <= index <= written:
            raise ValueError(f"sample index {index} is not in 0..{written} (samples written)")
        start = max(index, written - self.capacity)
        data = self._copy(start, written)
        # Rows the writer reached while we copied are torn: drop them, count them lost.
        valid_from = max(start, self.write_index - self.capacity + 1)
        return SampleBatch(valid_from, written, valid_from - index, data[valid_from - start :])

    def latest(self, count: int) -> SampleBatch:
        """The last `count` samples (fewer if fewer were written)."""
        return self.read_since(max(0, self.write_index - min(count, self.capacity - 1)))

    def _copy(self, start: int, stop: int) -> np.ndarray:
        first, last = start % self.capacity, stop % self.capacity
        if stop - start == 0:
            return np.empty((0, len(SAMPLE_FIELDS)))
        if first < last:
            return self._rows[first:last].copy()
        return np.concatenate((self._rows[first:], self._rows[:last]))

    def close(self) -> None:
        """Detach; the creating side also frees the block."""
        self._header = self._rows = None
        self.shm.close()
        if self._owner:
            self.shm.unlink()
