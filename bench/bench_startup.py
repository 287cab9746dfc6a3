"""Start-up: `flexlab --help`, a hardware worker's start, `flexlab serve` to /api/health.

Wall times, the median and the min of TRIES each (targets on an idle 2-core machine:
--help <= 0.3 s, worker <= 0.5 s, serve <= 3 s). `worker_start_s` is a worker forked from
the running workers' forkserver (every start but a process's first: a restart, the spare,
the next test); `worker_first_start_s` includes starting the forkserver (its imports), as a
process's first worker does when nothing started the forkserver early (`flexlab serve` does,
beside its own imports). `python_s` (an interpreter that imports nothing) and
`worker_floor_s` (one that imports what the worker cannot do without: numpy, numba and the
simulator's compiled kernels, from numba's cache) say what of it is not flexlab's own; the
`_cpu_s` figures are those interpreters' CPU time, little changed by a loaded machine.
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

from backend.worker import HardwareWorker, WorkerConfig
from backend.worker.forkserver import start_forkserver, stop_forkserver
from bench.served import SERVE, served_app

TRIES = 5
HEALTH_POLL_S = 0.01


def median_s(once: Callable[[], float], tries: int = TRIES) -> dict[str, float]:
    """The median and the min of `tries` calls of `once`, which returns the seconds it
    measured (the min: the figure least disturbed by other work on the machine)."""
    times = [once() for _ in range(tries)]
    return {"median": statistics.median(times), "min": min(times)}


def python(*args: str) -> Callable[[], float]:
    """A fresh interpreter running `args` (output discarded), timed to its exit."""

    def once() -> float:
        start = time.perf_counter()
        subprocess.run([sys.executable, *args], check=True, capture_output=True)
        return time.perf_counter() - start

    return once


def cpu(*args: str) -> Callable[[], float]:
    """A fresh interpreter running `args`: its CPU time (user + system), which a loaded
    machine inflates far less than the wall time."""

    def once() -> float:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, *args], check=True, capture_output=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime

    return once


def worker_start(first: bool) -> Callable[[], float]:
    """`HardwareWorker.start()` to ready on the simulator (stopped untimed): a fork of the
    running forkserver, or (`first`) with a forkserver of its own started first."""

    def once() -> float:
        (stop_forkserver if first else start_forkserver)()
        return timed_worker_start()

    return once


def timed_worker_start() -> float:
    worker = HardwareWorker(WorkerConfig(backend="sim"))
    start = time.perf_counter()
    worker.start()
    elapsed = time.perf_counter() - start
    worker.stop()
    return elapsed


def serve_health() -> float:
    """`flexlab serve` started to its first 200 from /api/health; stopped untimed."""
    start = time.perf_counter()
    with served_app(HEALTH_POLL_S):
        return time.perf_counter() - start


WORKER_FLOOR = "import numpy, numba, hardware.plant; hardware.plant.Plant(0)"


def run() -> dict:
    return {
        "python_s": median_s(python("-c", "pass")),
        "help_s": median_s(python("-c", SERVE, "--help")),
        "help_cpu_s": median_s(cpu("-c", SERVE, "--help")),
        "worker_floor_s": median_s(python("-c", WORKER_FLOOR)),
        "worker_floor_cpu_s": median_s(cpu("-c", WORKER_FLOOR)),
        "worker_first_start_s": median_s(worker_start(first=True)),
        "worker_start_s": median_s(worker_start(first=False)),
        "serve_health_s": median_s(serve_health),
    }
