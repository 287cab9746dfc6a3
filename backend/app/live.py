"""The live fan-out: one task reads the worker's ring in batches every `frame_interval_s`,
encodes each frame once (its samples tagged with their stored run and tick in it), and
offers it to every client's bounded queue.

On the simulator faster than real time a frame carries at most `MAX_FRAME_SAMPLES`
samples: more are decimated to every k-th (`stride` k; `next_index` the index after the
batch), so a page keeps up at any speed; stored runs never come from here.

A client whose queue is full loses its oldest frames (counted in the next frame's `lost`);
one that stays behind for `max_behind_s` is told to go. Nobody waits for a slow client:
the fan-out only ever puts without blocking, the worker only writes its ring.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from starlette.concurrency import run_in_threadpool

from backend.control.twin import PREDICTED_FIELDS
from backend.worker import SIGNALS, HardwareWorker
from backend.worker.ring import FIELD

log = logging.getLogger(__name__)

FRAME_INTERVAL_S = 0.02
STATUS_INTERVAL_S = 0.5
QUEUE_FRAMES = 50
"""Frames a client may be behind (50 × 20 ms = 1 s) before it loses the oldest."""
MAX_BEHIND_S = 10.0
RUN_WAIT_S = 1.0
"""How long a samples frame waits for its run to be known (stored) before it goes untagged."""
KNOWN_RUNS = 64
MAX_FRAME_SAMPLES = 10
"""Above this a frame's samples are decimated: a page gets at most 500 samples a second (a
real-time stream's 333 and its frames' jitter), whatever the loop's speed."""


class LiveClient:
    """One subscriber: a bounded queue of encoded frames and what it lost."""

    def __init__(self, capacity: int, max_behind_s: float, clock: Callable[[], float]) -> None:
        self.capacity = capacity
        self.max_behind_s = max_behind_s
        self._clock = clock
        self._frames: deque[tuple[str, int]] = deque()
        self._ready = asyncio.Event()
        self.lost = 0
        self.behind_since: float | None = None
        self.expelled = False

    def offer(self, frame: str, samples: int) -> None:
        """Queue a frame (samples frames start `{"type": "samples", …`); never blocks."""
        if len(self._frames) >= self.capacity:
            _, dropped = self._frames.popleft()
            self.lost += dropped
            now = self._clock()
            if self.behind_since is None:
                self.behind_since = now
            elif now - self.behind_since > self.max_behind_s:
                self.expelled = True
        self._frames.append((frame, samples))
        self._ready.set()

    @property
    def queued(self) -> int:
        return len(self._frames)

    async def next_frame(self) -> str | None:
        """The next text to send; None when the client must be closed (too far behind)."""
        while not self._frames and not self.expelled:
            self._ready.clear()
            await self._ready.wait()
        if self.expelled:
            return None
        frame, samples = self._frames.popleft()
        if not self._frames:
            self.behind_since = None
        if samples and self.lost:
            frame = frame.replace('"lost": 0', f'"lost": {self.lost}', 1)
            self.lost = 0
        return frame


class LiveFanout:
    """Samples frames carry the SIGNALS, the digital twin's `predicted_angle`,
    `predicted_base_strain`, `predicted_second_strain` (null where it predicted nothing:
    no twin, a failed read), `flags` (the ring's FLAG_* bits, FLAG_TWIN_MISMATCH 32 among
    them), `run_id` (the stored run, null outside runs) and
    `run_tick` (the tick's index within the run, null outside): `stored_runs()` gives the
    stored id of each tracked worker run ({worker run id: stored run id}). A frame whose run
    is not yet known waits for it (at most `RUN_WAIT_S`), so a run's first ticks are tagged."""

    def __init__(
        self,
        worker: HardwareWorker,
        status: Callable[[], dict[str, Any]],
        frame_interval_s: float = FRAME_INTERVAL_S,
        status_interval_s: float = STATUS_INTERVAL_S,
        queue_frames: int = QUEUE_FRAMES,
        max_behind_s: float = MAX_BEHIND_S,
        stored_runs: Callable[[], dict[int, int]] = dict,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.worker = worker
        self.status = status
        self.stored_runs = stored_runs
        self._clock = clock
        self._runs: dict[int, tuple[int, int]] = {}
        """Worker run id -> (stored run id, first tick), for the runs seen."""
        self._waiting_since: float | None = None
        self.frame_interval_s = frame_interval_s
        self.status_interval_s = status_interval_s
        self.queue_frames = queue_frames
        self.max_behind_s = max_behind_s
        self.clients: set[LiveClient] = set()
        self._index = 0
        self._last_status: str | None = None

    def subscribe(self) -> LiveClient:
        client = LiveClient(self.queue_frames, self.max_behind_s, time.monotonic)
        if self._last_status is not None:
            client.offer(self._last_status, 0)
        self.clients.add(client)
        return client

    def unsubscribe(self, client: LiveClient) -> None:
        self.clients.discard(client)

    async def run(self) -> None:
        """Until cancelled: a samples frame every interval (if any), a status frame every
        `status_interval_s`."""
        self._index = self.worker.write_index
        next_status = 0.0
        while True:
            now = time.monotonic()
            if now >= next_status:
                next_status = now + self.status_interval_s
                state = await run_in_threadpool(self.status)
                self._last_status = json.dumps({"type": "status", **state})
                self._broadcast(self._last_status, 0)
            frame, samples = self.samples_frame()
            if samples:
                self._broadcast(frame, samples)
            await asyncio.sleep(self.frame_interval_s)

    def follow(self, worker: HardwareWorker) -> None:
        """Stream from `worker` (a restarted one) from its newest sample on."""
        self._next_worker = worker

    def samples_frame(self) -> tuple[str, int]:
        """The frame of every sample since the last one (and how many)."""
        worker = getattr(self, "_next_worker", None)
        if worker is not None:  # switched in one step: worker and index together
            self.worker, self._index, self._next_worker = worker, worker.write_index, None
            self._runs = {}  # a new worker numbers its runs afresh
        batch = self.worker.read_samples(self._index)
        if not len(batch.data):
            return "", 0
        run_id, run_tick = self._run_columns(batch.data)
        if run_id is None:  # a run's start not yet known: this frame waits for it
            return "", 0
        self._index = batch.next_index
        stride = 1 if self.worker.config.paced else -(-len(batch.data) // MAX_FRAME_SAMPLES)
        data = batch.data[::stride]
        body = {name: data[:, FIELD[name]].tolist() for name in SIGNALS}
        for name in PREDICTED_FIELDS:
            body[name] = [None if v != v else v for v in data[:, FIELD[name]].tolist()]
        body["flags"] = data[:, FIELD["flags"]].astype(int).tolist()
        frame = {"type": "samples", "index": batch.first_index, "lost": 0, **body}
        frame["run_id"], frame["run_tick"] = run_id[::stride], run_tick[::stride]
        frame["stride"], frame["next_index"] = stride, batch.next_index
        if batch.lost:
            log.warning("live fan-out fell %d samples behind the ring", batch.lost)
        return json.dumps(frame), len(batch.data)

    def _run_columns(self, data: Any) -> tuple[list | None, list | None]:
        """The `run_id` and `run_tick` columns of `data`; (None, None) while a run in it is
        not known yet (not for longer than `RUN_WAIT_S`: then its ticks are null)."""
        worker_ids = data[:, FIELD["run_id"]]
        run_id: list[int | None] = [None] * len(data)
        run_tick: list[int | None] = [None] * len(data)
        for worker_id in np.unique(worker_ids[worker_ids > 0]).astype(int).tolist():
            known = self._runs.get(worker_id) or self._look_up(worker_id)
            if known is None:
                now = self._clock()
                if self._waiting_since is None:
                    self._waiting_since = now
                if now - self._waiting_since < RUN_WAIT_S:
                    return None, None
                continue
            rows = np.flatnonzero(worker_ids == worker_id)
            ticks = (data[rows, FIELD["tick"]] - known[1]).astype(int).tolist()
            for row, tick in zip(rows.tolist(), ticks, strict=True):
                run_id[row], run_tick[row] = known[0], tick
        self._waiting_since = None
        return run_id, run_tick

    def _look_up(self, worker_id: int) -> tuple[int, int] | None:
        stored = self.stored_runs().get(worker_id)
        record = self.worker.run(worker_id)
        if stored is None or record is None:
            return None
        if len(self._runs) >= KNOWN_RUNS:
            self._runs.pop(next(iter(self._runs)))
        self._runs[worker_id] = (stored, record.first_tick)
        return self._runs[worker_id]

    def _broadcast(self, frame: str, samples: int) -> None:
        for client in list(self.clients):
            client.offer(frame, samples)
