"""One executor interface for studies that outgrow one machine.

The interface is `concurrent.futures.Executor` (submit, map, shutdown). `executor_from`
gives the local process pool (spawned processes: the callers have threads) or, when a
scheduler address is named, a Dask distributed cluster behind the same interface. The
tasks are top-level functions of plain arguments, so either runs them alike and the
results do not depend on which ran them (each task seeds its own random numbers).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.context
import os
import socket
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any

SCHEDULER_ENV = "FLEXLAB_DASK_SCHEDULER"
"""The environment variable (the app's setting `dask_scheduler`) naming a Dask scheduler."""
CONNECT_TIMEOUT_S = 10.0
"""How long a Dask client tries to reach its scheduler before the study fails."""
WORKER_ENVIRON = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One BLAS thread per pool process, as distributed's nanny gives its workers: with one
process per CPU more threads only compete (measured: 12 rows of the benchmark on two local
processes took 12.6 s with OpenBLAS's default threads, 2.9 s with one). Variables the
environment sets already are kept."""

_spawn_lock = threading.Lock()


class _PoolProcess(multiprocessing.context.SpawnProcess):
    """A spawned process started with `WORKER_ENVIRON` (the parent's own libraries have
    read their variables already, so changing its environment for the start is harmless;
    a process another thread starts in that moment gets the same limits)."""

    def start(self) -> None:
        with _spawn_lock:
            added = [k for k in WORKER_ENVIRON if k not in os.environ]
            os.environ.update({k: WORKER_ENVIRON[k] for k in added})
            try:
                super().start()
            finally:
                for k in added:
                    os.environ.pop(k, None)


class _PoolContext(multiprocessing.context.SpawnContext):
    Process = _PoolProcess


def default_workers() -> int:
    """One CPU left to the hardware worker's loop (and the caller)."""
    return max(1, (os.cpu_count() or 2) - 1)


class DaskExecutor(Executor):
    """A `distributed.Client`'s executor that also closes the client on shutdown.

    Tasks are submitted impure (`pure=False`): two equal calls are two tasks, as in a
    process pool."""

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        import distributed  # imported here: the local pool needs no Dask

        _check_reachable(address, timeout_s)
        self.address = address
        self.client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
        self._executor = self.client.get_executor(pure=False)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        return self._executor.submit(fn, *args, **kwargs)

    def map(
        self,
        fn: Callable[..., Any],
        *iterables: Iterable[Any],
        timeout: float | None = None,
        chunksize: int = 1,
    ) -> Iterator[Any]:
        """Results in the order of the arguments, as `Executor.map`."""
        return self._executor.map(fn, *iterables, timeout=timeout)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Wait for (or, with cancel_futures, cancel) this executor's tasks, then close the
        client; the cluster itself keeps running (it is not ours)."""
        try:
            self._executor.shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()

    def __repr__(self) -> str:
        return f"DaskExecutor({self.address!r})"


def check_address(address: str) -> tuple[str, str]:
    """(scheme, location) of a Dask scheduler address; ValueError for a malformed one or
    an unknown scheme (naming the known ones)."""
    from distributed.comm import parse_address
    from distributed.comm.registry import get_backend

    scheme, location = parse_address(address)
    get_backend(scheme)
    return scheme, location


def _check_reachable(address: str, timeout_s: float) -> None:
    """ValueError for a malformed address, OSError for a TCP scheduler that refuses or does
    not answer: at once and in one line, before a client starts retrying."""
    from distributed.comm.addressing import parse_host_port

    scheme, location = check_address(address)
    if scheme != "tcp":
        return
    host, port = parse_host_port(location)
    with socket.create_connection((host, port), timeout=timeout_s):
        pass


def scheduler_address(address: str | None = None) -> str:
    """The scheduler to use: `address` if given (empty: none), else $FLEXLAB_DASK_SCHEDULER
    ('' if unset: the local pool)."""
    if address is None:
        address = os.environ.get(SCHEDULER_ENV, "")
    return address.strip()


def executor_from(address: str | None = None, workers: int | None = None) -> Executor:
    """The local spawn process pool (`workers` processes, default one per CPU but one; one
    BLAS thread each, `WORKER_ENVIRON`) when no scheduler is named, else a `DaskExecutor`
    on the scheduler at `address`.

    `address` None means the environment decides ($FLEXLAB_DASK_SCHEDULER, unset or empty:
    local); an empty string means local whatever the environment says."""
    address = scheduler_address(address)
    if address:
        return DaskExecutor(address)
    return ProcessPoolExecutor(workers or default_workers(), mp_context=_PoolContext())
