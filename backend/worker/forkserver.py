"""How the backend starts worker processes: by default each is a fork of the workers'
forkserver, an interpreter that has imported the worker's modules and loaded its compiled
kernels (`preload`), so a worker starts in tens of milliseconds instead of importing numpy
and numba afresh (seconds of CPU).

Why multiprocessing's forkserver and not a zygote of our own: it passes the queues' pipes
and semaphores to each fork (SCM_RIGHTS), gives the backend the process's sentinel, kill
and exit code as spawn does, and forks from a single-threaded server (a fork copies only
the calling thread: no lock is held by a thread that does not exist in the child; numba and
LLVM are initialised but idle). What it changes: a worker's parent is the forkserver, not
the backend, and the forkserver outlives the backend while any worker lives (each holds its
"alive" pipe), so a worker watches the backend itself by a pidfd (`process.ProcessWatch`),
not its parent; the forkserver exits once the backend and its workers have.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.context
import multiprocessing.forkserver
import os
import signal

START_METHOD = "forkserver"
WORKER_MODULES = ("backend.worker.preload",)
"""What the forkserver imports before it forks the first worker."""


def worker_context(start_method: str = START_METHOD) -> multiprocessing.context.BaseContext:
    """The multiprocessing context workers start with (the forkserver's: its preload set)."""
    context = multiprocessing.get_context(start_method)
    if start_method == "forkserver":
        context.set_forkserver_preload(list(WORKER_MODULES))
    return context


def start_forkserver() -> None:
    """Start the workers' forkserver now, without waiting for its imports: they run beside
    the caller's work, and the first worker's start waits only for what is left of them."""
    worker_context()
    multiprocessing.forkserver.ensure_running()


def stop_forkserver() -> None:
    """Kill and reap the workers' forkserver this process started, if any: it holds nothing
    (each worker watches the backend itself), and left alone it would outlive a start that
    failed until its imports end. multiprocessing has no public stop: its own tests' `_stop`
    closes the alive pipe and reaps, after the kill at once."""
    server = multiprocessing.forkserver._forkserver
    if server._forkserver_pid is not None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(server._forkserver_pid, signal.SIGKILL)
        server._stop()
