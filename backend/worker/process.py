"""The hardware worker process: the loop thread, and the main thread that feeds it
commands and watches the backend.

The main thread blocks on the command queue (at most `parent_check_s`), prepares each
command - taking the controllers and twins the backend built (`Prebuilt`): nothing heavy
runs in this process while the loop does - and submits it to the core; it returns when
asked to, when the loop thread ends, or when the backend is gone. Then the outputs are
zeroed and the DAQ released before the process exits.
Where SCHED_FIFO is permitted the main thread (and the threads it starts: the events
queue's feeder) runs real-time below the loop (`apply_helper_priority`): holding the
interpreter lock, it is never preempted by the host's normal processes while the loop waits
for the lock.

The backend's death is noticed at once, not at the next check: a thread of the worker waits
on a pidfd of the backend process (`ProcessWatch`: the backend itself, whoever the worker's
parent is - the workers' forkserver, see forkserver.py) and sends the main thread
`BACKEND_DEATH_SIGNAL`, whose handler ends the command wait. The main thread's check of the
pidfd after each wait stays as the fallback. After zeroing for a dead backend the worker
says so on stderr, with the monotonic time the outputs were zero (the fault tests measure
from it).
"""

from __future__ import annotations

import gc
import os
import queue
import select
import signal
import sys
import threading
import time
import traceback
import weakref
from multiprocessing.queues import Queue

from backend.control.registry import build_controller
from backend.control.twin import Twin, base_design
from backend.worker.commands import rejection
from backend.worker.config import WorkerConfig
from backend.worker.core import LoopCore
from backend.worker.ring import SampleRing
from backend.worker.timing import MonotonicClock, apply_helper_priority, apply_realtime, run_loop
from hardware.daq import DaqError, open_daq
from hardware.params import FRICTION, payload_model

SHUTDOWN = "shutdown"
BACKEND_DIED = "backend died"
GIL_SWITCH_INTERVAL_S = 0.0005
"""The loop thread gets the GIL back within this when another thread of the worker holds it."""
BACKEND_DEATH_SIGNAL = signal.SIGUSR1
ZEROED_MARK = "outputs zeroed at monotonic"
"""In the line the worker writes to stderr after zeroing for a dead backend."""


class BackendDied(Exception):
    """Raised in the main thread by the handler of `BACKEND_DEATH_SIGNAL`."""


def worker_main(
    config: WorkerConfig, ring_name: str, commands: Queue, events: Queue, backend_pid: int
) -> None:
    """Entry point of the worker process (started by `HardwareWorker.start`)."""
    backend = ProcessWatch(backend_pid)  # at once: the backend waits for this start
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    notices = apply_helper_priority(config) if config.realtime else []
    ring = SampleRing.attach(ring_name, config.ring_capacity)
    try:
        daq = open_daq(config.backend, config.daq)
    except DaqError as exc:
        events.put({"event": "startup_failed", "error": str(exc)})
        ring.close()
        return
    core = LoopCore(config, daq, ring, events.put)
    warm_kernels(config.period_s)
    stop = threading.Event()
    started = threading.Event()
    thread = threading.Thread(
        target=_loop_thread,
        args=(core, stop, started, notices, events),
        name="hardware-loop",
        daemon=True,
    )
    gc.collect()
    gc.freeze()  # a collection never scans the start-up heap while the loop runs
    thread.start()
    started.wait()
    # Sent from this thread: the queue's feeder thread inherits this one's scheduling.
    events.put({"event": "ready", "pid": os.getpid(), "notices": notices})
    reason = "worker error"
    try:
        try:
            watch_backend(backend)
            reason = _serve(core, commands, events, thread, backend)
        except BackendDied:
            reason = BACKEND_DIED
        if reason == BACKEND_DIED:
            events.cancel_join_thread()  # nobody reads the events: never block the exit
    finally:
        signal.signal(BACKEND_DEATH_SIGNAL, signal.SIG_IGN)  # shutting down already
        stop.set()
        thread.join(timeout=1.0)
        try:
            core.shutdown(reason)
        except DaqError as exc:  # it says the outputs may still be driven
            events.put({"event": "exited", "reason": reason, "error": str(exc)})
            raise
        if reason == BACKEND_DIED:
            _report_zeroed(core, backend_pid)
        events.put({"event": "exited", "reason": reason, "error": None})
        ring.close()


def warm_kernels(period_s: float) -> None:
    """Load every compiled kernel a tick can call before the loop starts: the digital
    twin's and the scheduled move's planning kernels (each by building one: a twin, a
    scheduled controller on a fixed model, one candidate). numba loads a cached kernel at
    its first call in a process (tens of ms holding the interpreter; seconds of CPU to
    compile it when its cache is stale): done later, in the command thread, it would hold
    the loop up; in a tick, stop it. The other kernels (the plant's, the controllers'
    clamp and FIR) load at import or when their owner is built."""
    model = payload_model(0)
    Twin(base_design("warm-up", model, FRICTION, period_s))
    fixed = {f"model_{k}": getattr(model.rigid, k) for k in ("b1", "a2", "a3")}
    build_controller("scheduled", fixed, dt=period_s)


class ProcessWatch:
    """A process by a pidfd opened while it lives (readable once it exits, the kernel's own
    notice): a later process with its pid never passes for it, and whose child the watcher
    is does not matter (a worker's parent is the workers' forkserver)."""

    def __init__(self, pid: int) -> None:
        try:
            self._pidfd: int | None = os.pidfd_open(pid)
        except ProcessLookupError:
            self._pidfd = None
        else:
            weakref.finalize(self, os.close, self._pidfd)

    def gone(self) -> bool:
        """Whether the process has ended."""
        return self._pidfd is None or bool(select.select([self._pidfd], [], [], 0.0)[0])

    def wait(self) -> None:
        """Block until the process has ended."""
        if self._pidfd is not None:
            select.select([self._pidfd], [], [])

    def fileno(self) -> int | None:
        """The pidfd, for multiprocessing.connection.wait (None: the process had ended when
        the watch began, `gone()` says so)."""
        return self._pidfd


def watch_backend(backend: ProcessWatch) -> None:
    """Raise BackendDied in the calling (main) thread when the backend ends: a daemon
    thread waits for it and sends this thread `BACKEND_DEATH_SIGNAL` (the handler raises
    once; a stray signal while the backend lives is ignored)."""

    def backend_died(signum: int, frame: object) -> None:
        if backend.gone():
            signal.signal(BACKEND_DEATH_SIGNAL, signal.SIG_IGN)  # raised once, never again
            raise BackendDied

    main = threading.get_ident()

    def interrupt_main() -> None:
        backend.wait()
        signal.pthread_kill(main, BACKEND_DEATH_SIGNAL)

    signal.signal(BACKEND_DEATH_SIGNAL, backend_died)
    threading.Thread(target=interrupt_main, name="backend-watch", daemon=True).start()
    if backend.gone():  # it died before the watch began
        raise BackendDied


def _report_zeroed(core: LoopCore, backend_pid: int) -> None:
    zeroed_at = time.monotonic()
    print(
        f"flexlab worker {os.getpid()}: the backend (pid {backend_pid}) died; {ZEROED_MARK}"
        f" {zeroed_at:.6f} s ({core.daq.describe_outputs()})",
        file=sys.stderr,
        flush=True,
    )


def _loop_thread(
    core: LoopCore,
    stop: threading.Event,
    started: threading.Event,
    notices: list[str],
    events: Queue,
) -> None:
    config = core.config
    if config.realtime:
        notices.extend(apply_realtime(config))
    else:
        notices.append("real-time settings off (WorkerConfig.realtime = False)")
    started.set()
    try:
        run_loop(
            core,
            MonotonicClock(round(config.spin_s * 1e9)),
            config.period_ns,
            stop.is_set,
            None if config.paced else config.tick_wall_ns,
        )
    except BaseException:
        core.daq.safe()
        events.put({"event": "loop_crashed", "error": traceback.format_exc()})
        raise


def _serve(
    core: LoopCore, commands: Queue, events: Queue, thread: threading.Thread, backend: ProcessWatch
) -> str:
    """Feed commands (`Prebuilt`: built in the backend) to the loop until told to stop; the
    reason it stopped."""
    preparer = core.config.command_preparer()
    while True:
        try:
            message = commands.get(timeout=core.config.parent_check_s)
        except queue.Empty:
            message = None
        if backend.gone():
            return BACKEND_DIED
        if not thread.is_alive():
            return "loop thread ended"
        if message is None:
            continue
        if message == SHUTDOWN:
            return "shutdown requested"
        core.sync(preparer)
        try:
            core.submit(preparer.prepare(message.command, message.prepared))
        except ValueError as exc:
            events.put(rejection(message.command, str(exc)))
