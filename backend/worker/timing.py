"""The clock side of the loop: absolute deadlines, sleep-then-spin, real-time settings,
and the timing summary of a block of samples."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from backend.worker.config import WorkerConfig
from backend.worker.core import LoopCore
from backend.worker.ring import FIELD, FLAG_OVERRUN

log = logging.getLogger(__name__)

MCL_CURRENT, MCL_FUTURE = 1, 2
HELPER_FIFO_PRIORITY = 1
"""The worker's threads beside the loop: real-time, below the loop (and any other
real-time task), above every normal process."""


class Clock(Protocol):
    def now_ns(self) -> int:
        """Monotonic time [ns]."""
        ...

    def wait_until(self, deadline_ns: int) -> None:
        """Return at (or as soon as possible after) `deadline_ns`."""
        ...


class MonotonicClock:
    """time.monotonic_ns; sleeps to `spin_ns` before a deadline, then spins (bounded)."""

    def __init__(self, spin_ns: int) -> None:
        self.spin_ns = spin_ns
        self.now_ns = time.monotonic_ns

    def wait_until(self, deadline_ns: int) -> None:
        now = time.monotonic_ns
        sleep_ns = deadline_ns - self.spin_ns - now()
        if sleep_ns > 0:
            time.sleep(sleep_ns * 1e-9)
        while now() < deadline_ns:
            pass


BACKLOG_WAIT_NS = 1_000_000
"""How long a simulated loop waits before it looks again at a ring the backend has not
drained."""


def run_loop(
    core: LoopCore,
    clock: Clock,
    period_ns: int,
    should_stop: Callable[[], bool],
    tick_wall_ns: int | None = None,
) -> None:
    """Tick k at start + k * period until `should_stop()`; a tick that ends after the next
    deadline is an overrun, and deadlines already past are skipped (never caught up). Each
    tick is told how long it has been since the previous one completed (the stall watchdog);
    after each the ring's heartbeat gets its completion and the next deadline (the backend's
    stall watch).

    With `tick_wall_ns` (the simulator faster than real time: `WorkerConfig.tick_wall_ns`)
    the loop's time is simulated instead (`_run_simulated`)."""
    if tick_wall_ns is not None:
        _run_simulated(core, clock, period_ns, should_stop, tick_wall_ns)
        return
    period_s = period_ns * 1e-9
    ring = core.ring
    ended = clock.now_ns()
    start = ended + period_ns
    ring.beat(ended, start)
    slot = 0
    while not should_stop():
        deadline = start + slot * period_ns
        clock.wait_until(deadline)
        began = clock.now_ns()
        core.cycle(slot * period_s, (began - deadline) * 1e-9, (began - ended) * 1e-9)
        ended = clock.now_ns()
        core.publish((ended - began) * 1e-9, ended > deadline + period_ns)
        slot += 1
        if ended > start + slot * period_ns:
            slot = (ended - start) // period_ns + 1
        ring.beat(ended, start + slot * period_ns)


def _run_simulated(
    core: LoopCore,
    clock: Clock,
    period_ns: int,
    should_stop: Callable[[], bool],
    tick_wall_ns: int,
) -> None:
    """Simulated time: tick k is at t = k * period whatever the wall clock did. A tick
    every `tick_wall_ns` of wall time (0: at once) while the loop has something to do (a
    run, an experiment, homing, a hold, enabled: `_busy`), every period when idle (nothing
    to wait for faster, and the host's CPU stays free for the analyses between the steps
    of a commissioning); no tick is skipped, and one later than a whole tick starts the
    wall schedule afresh (no burst to catch up). Each tick sees no
    lateness and one period since the previous (the core's stall watchdog never trips: the
    simulated plant waited too). Nothing is overwritten that the backend has not consumed:
    while the ring is full up to its consumer's index the loop waits (the heartbeat stops,
    so the backend's stall watch sees the wait as a timing event)."""
    period_s = period_ns * 1e-9
    ring = core.ring
    room = ring.capacity - 2  # the reader's copy never sees a row being written
    deadline = ended = clock.now_ns()
    ring.beat(ended, deadline)
    slot = 0
    while not should_stop():
        if ring.backlog() >= room:
            clock.wait_until(clock.now_ns() + BACKLOG_WAIT_NS)
            continue
        clock.wait_until(deadline)
        began = clock.now_ns()
        core.cycle(slot * period_s, 0.0, period_s)
        ended = clock.now_ns()
        core.publish((ended - began) * 1e-9, False)
        slot += 1
        step = tick_wall_ns if _busy(core) else period_ns
        deadline += step
        if ended > deadline + step:
            deadline = ended
        ring.beat(ended, deadline)


def _busy(core: LoopCore) -> bool:
    """Whether the loop drives the motor or records (a run, an experiment, a hold)."""
    return core.enabled or core.homing or core.holding or core.run_id != 0


def apply_realtime(config: WorkerConfig) -> list[str]:
    """SCHED_FIFO, CPU pinning and locked memory for the calling thread, where permitted.

    Returns a notice per setting (applied or skipped and why); call before the loop.
    """
    notices = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(config.fifo_priority))
        notices.append(f"SCHED_FIFO priority {config.fifo_priority}")
    except (OSError, AttributeError) as exc:
        notices.append(f"SCHED_FIFO not permitted, normal scheduling: {exc}")
    allowed = sorted(os.sched_getaffinity(0))
    cpu = allowed[-1] if config.cpu is None else config.cpu
    try:
        os.sched_setaffinity(0, {cpu})
        notices.append(f"loop thread pinned to CPU {cpu} of {allowed}")
    except OSError as exc:
        notices.append(f"CPU affinity {cpu} not permitted: {exc}")
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        notices.append("memory locked (mlockall)")
    else:
        notices.append(f"mlockall not permitted: {os.strerror(ctypes.get_errno())}")
    for notice in notices:
        log.info("hardware worker: %s", notice)
    return notices


def apply_helper_priority(config: WorkerConfig) -> list[str]:
    """SCHED_FIFO at `HELPER_FIFO_PRIORITY`, below the loop's, for the calling thread (the
    worker's main thread, before it starts any other: they inherit it, the events queue's
    feeder among them), where permitted; a notice saying which.

    Why: these threads hold the interpreter lock while they run Python, and the loop needs
    it every tick. At normal priority a busy host preempts them while they hold it, and the
    real-time loop then waits for the lock until the scheduler runs them again (priority
    inversion: 70 ms on a 2-core machine beside two CPU-bound processes). Real-time above
    every normal process, they run until they hand the lock over (within the switch
    interval), and the loop preempts them."""
    priority = min(HELPER_FIFO_PRIORITY, config.fifo_priority - 1)
    if priority < 1:
        return [f"the worker's other threads at normal priority (loop at {config.fifo_priority})"]
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return [f"the worker's other threads at normal priority: SCHED_FIFO not permitted: {exc}"]
    return [f"the worker's other threads SCHED_FIFO priority {priority}"]


def timing_summary(samples: np.ndarray, period_s: float) -> dict[str, float | int]:
    """Start lateness p50 / p99 / max [ms], overruns, ticks later than one period, mean
    period [ms] of the ticks' actual start times; `samples` are ring rows."""
    ticks = len(samples)
    if ticks == 0:
        return {"ticks": 0}
    lateness_s = samples[:, FIELD["lateness_s"]]
    started_s = samples[:, FIELD["t"]] + lateness_s
    overruns = np.count_nonzero(samples[:, FIELD["flags"]].astype(np.int64) & FLAG_OVERRUN)
    p50, p99 = np.percentile(lateness_s, [50.0, 99.0])
    return {
        "ticks": ticks,
        "lateness_p50_ms": float(p50 * 1e3),
        "lateness_p99_ms": float(p99 * 1e3),
        "lateness_max_ms": float(lateness_s.max() * 1e3),
        "overruns": int(overruns),
        "late_ticks": int(np.count_nonzero(lateness_s > period_s)),
        "mean_period_ms": float(np.diff(started_s).mean() * 1e3) if ticks > 1 else period_s * 1e3,
        "compute_p99_ms": float(np.percentile(samples[:, FIELD["compute_s"]], 99.0) * 1e3),
    }
