"""The backend's side of the hardware worker: the API the web layer and the CLI use.

    worker = HardwareWorker(WorkerConfig(backend="sim"))
    worker.start()                                   # spawns the process, waits for ready
    worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
    run_id = worker.start_run(Reference("step", 100.0), duration_s=5.0)
    batch = worker.read_samples(since_index)         # whole batches from the ring
    record = worker.wait_for_run(run_id, timeout_s=10.0)
    worker.status()                                  # backend, E-stop, controller, run, timing
    worker.stop()

A supervisor thread (every `poll_s`, and at once when the process ends) drains the
worker's events, assembles runs from the ring, and checks that the process lives. If it
died, the backend opens the DAQ's safe path itself (open zeroes the outputs, close zeroes
them again), aborts the active run with the data that arrived, and reports it in `status()`.
"""

from __future__ import annotations

import itertools
import logging
import multiprocessing
import multiprocessing.connection
import os
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from backend.identification.plans import ExcitationPlan
from backend.simulation.reference import Reference
from backend.worker.commands import (
    Command,
    Home,
    SelectController,
    StartExperiment,
    StartRun,
    StopRun,
)
from backend.worker.config import WorkerConfig
from backend.worker.process import SHUTDOWN, worker_main
from backend.worker.recorder import RunRecord, RunRecorder
from backend.worker.ring import FIELD, FLAG_ENABLED, FLAG_ESTOP, SampleBatch, SampleRing
from backend.worker.timing import timing_summary
from hardware.daq import Daq, DaqError, create_daq

log = logging.getLogger(__name__)

STATUS_TIMING_WINDOW_S = 10.0
HOME_REPORT_MARGIN_S = 5.0
"""How long past a Home's timeout `home` waits for the worker's report."""


class WorkerStartupError(RuntimeError):
    """The worker process could not start its loop (e.g. the DAQ would not open)."""


class HardwareWorker:
    """Starts, feeds, reads and supervises one hardware worker process.

    `safe_daq` builds the (unopened) DAQ the backend opens to zero the outputs when the
    worker died; by default the configured backend. It is built at `start`, so the death
    path only opens and closes it.
    """

    def __init__(
        self,
        config: WorkerConfig,
        safe_daq: Callable[[], Daq] | None = None,
        start_method: str = "spawn",
        poll_s: float = 0.02,
    ) -> None:
        self.config = config
        self._safe_daq = safe_daq or (lambda: create_daq(config.backend, config.daq))
        self._context = multiprocessing.get_context(start_method)
        self._poll_s = poll_s
        self._preparer = config.command_preparer()
        self._recorder = RunRecorder(config.period_s)
        self._run_ids = itertools.count(1)
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._ring: SampleRing | None = None
        self._process = None
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._read_index = 0
        self._state: dict[str, Any] = {}

    # -- life cycle ----------------------------------------------------------------------

    def start(self, timeout_s: float = 30.0) -> None:
        """Spawn the worker and wait until its loop runs; WorkerStartupError if it cannot."""
        if self._process is not None:
            raise RuntimeError("the hardware worker is already started")
        self._safe = self._safe_daq()  # built now (touches nothing): the death path only opens
        self._ring = SampleRing.create(self.config.ring_capacity)
        self._commands = self._context.Queue()
        self._events = self._context.Queue()
        self._process = self._context.Process(
            target=worker_main,
            args=(self.config, self._ring.name, self._commands, self._events, os.getpid()),
            name="flexlab-hardware-worker",
            daemon=True,
        )
        self._state = {"estop_reason": None, "controller": None, "gains": {}, "reference": None}
        self._process.start()
        deadline = time.monotonic() + timeout_s
        while "ready" not in self._state:
            remaining = deadline - time.monotonic()
            try:
                event = self._events.get(timeout=max(min(remaining, 0.1), 0.0))
            except queue.Empty:
                event = None
            if event is not None:
                self._handle(event)
            if "startup_error" in self._state or (not self._process.is_alive() and event is None):
                error = self._state.get("startup_error", "the worker process exited at start-up")
                self._cleanup()
                raise WorkerStartupError(error)
            if remaining <= 0.0:
                self._process.kill()
                self._cleanup()
                raise WorkerStartupError(f"the worker did not start within {timeout_s:g} s")
        self._thread = threading.Thread(target=self._supervise, name="worker-supervisor")
        self._thread.daemon = True
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the worker to stop (outputs zeroed, active run aborted), wait, clean up."""
        if self._process is None:
            return
        self._stopping = True
        self._commands.put(SHUTDOWN)
        self._process.join(timeout_s)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout_s)
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._drain()
        self._cleanup()

    def __enter__(self) -> HardwareWorker:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    # -- commands ------------------------------------------------------------------------

    def command(self, command: Command) -> None:
        """Send a command (applied at a tick boundary, in order); ValueError if it cannot apply."""
        with self._lock:
            if self._process is None or not self._process.is_alive():
                raise RuntimeError("the hardware worker is not running")
            self._preparer.prepare(command)
            self._commands.put(command)

    def start_run(
        self,
        reference: Reference | None = None,
        duration_s: float | None = None,
        controller: SelectController | None = None,
        home_first: bool = False,
    ) -> int:
        """Start a run (with its own controller, after homing); its id."""
        run_id = next(self._run_ids)
        self.command(StartRun(run_id, reference, duration_s, controller, home_first))
        return run_id

    def home(self, timeout_s: float = 15.0) -> dict[str, Any]:
        """Home the arm; blocks until the worker reports: the "homed" or "home_failed" event
        (a refused Home is a "home_failed" with the refusal's reason)."""
        with self._lock:
            seen = self._state.get("home_reports", 0)
        self.command(Home(timeout_s))
        deadline = time.monotonic() + timeout_s + HOME_REPORT_MARGIN_S
        with self._changed:
            while self._state.get("home_reports", 0) == seen:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or self._process is None or not self._process.is_alive():
                    return {
                        "event": "home_failed",
                        "reason": f"no report from the hardware worker within {timeout_s:g} s",
                        "angle_deg": None,
                        "elapsed_s": None,
                    }
                self._changed.wait(min(remaining, self._poll_s * 5))
            return self._state["home_result"]

    def start_experiment(self, plan: ExcitationPlan) -> int:
        """Start an identification experiment (a run that executes `plan`); its run id."""
        run_id = next(self._run_ids)
        self.command(StartExperiment(run_id, plan))
        return run_id

    def stop_run(self) -> None:
        self.command(StopRun())

    # -- data ----------------------------------------------------------------------------

    @property
    def write_index(self) -> int:
        """Samples published so far (the index to read from next)."""
        return self._ring.write_index

    def read_samples(self, since: int) -> SampleBatch:
        """Every sample from index `since` still in the ring (`lost` says how many were not)."""
        return self._ring.read_since(since)

    def run(self, run_id: int) -> RunRecord | None:
        with self._lock:
            return self._recorder.runs.get(run_id)

    def wait_for_run(self, run_id: int, timeout_s: float) -> RunRecord:
        """The run once it has ended and all its samples arrived; TimeoutError otherwise."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                record = self._recorder.runs.get(run_id)
                if record is not None and record.finished:
                    return record
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise TimeoutError(f"run {run_id} did not end within {timeout_s:g} s")
                self._changed.wait(remaining)

    def status(self) -> dict[str, Any]:
        """Backend, liveness, E-stop, enabled, controller and gains, reference, active run,
        timing of the last `STATUS_TIMING_WINDOW_S`, notices, and a worker death if any."""
        if self._ring is None:
            raise RuntimeError("the hardware worker is not started")
        alive = self._process.is_alive()
        recent = self._ring.latest(round(STATUS_TIMING_WINDOW_S / self.config.period_s))
        flags = int(recent.data[-1, FIELD["flags"]]) if len(recent.data) else 0
        newest = int(recent.data[-1, FIELD["tick"]]) if len(recent.data) else -1
        with self._lock:
            state = dict(self._state)
            active = self._recorder.active
        enabled = outputs_enabled(flags, newest, active is not None, state.get("after_run"))
        return {
            "backend": self.config.backend,
            "alive": alive,
            "pid": self.pid,
            "estop": bool(flags & FLAG_ESTOP) or state["estop_reason"] is not None,
            "estop_reason": state["estop_reason"],
            "enabled": enabled,
            "controller": state["controller"],
            "gains": state["gains"],
            "reference": state["reference"],
            "active_run": None if active is None else active.run_id,
            "experiment": _progress(active, recent, self.config.period_s),
            "samples_written": recent.next_index,
            "timing": timing_summary(recent.data, self.config.period_s),
            "notices": state.get("notices", []),
            "last_rejection": state.get("last_rejection"),
            "worker_death": state.get("worker_death"),
            "homing": state.get("homing", False),
            "holding": state.get("holding", False),
            "recovery": state.get("recovery"),
        }

    # -- supervision ---------------------------------------------------------------------

    def _supervise(self) -> None:
        """Drain every `poll_s`; the process's sentinel wakes it at once when it dies."""
        sentinel = self._process.sentinel
        while not self._stopping:
            if not self._process.is_alive():
                if not self._stopping:
                    self._worker_died()  # zeroes first, then drains
                return
            self._drain()
            multiprocessing.connection.wait([sentinel], self._poll_s)

    def _drain(self) -> None:
        """Events, then every new sample, into the recorder and the state."""
        while True:
            try:
                event = self._events.get_nowait()
            except (queue.Empty, OSError, ValueError):
                break
            self._handle(event)
        batch = self._ring.read_since(self._read_index)
        with self._changed:
            self._recorder.feed_samples(batch)
            self._read_index = batch.next_index
            self._changed.notify_all()

    def _handle(self, event: dict[str, Any]) -> None:
        kind = event["event"]
        with self._changed:
            state = self._state
            if kind == "ready":
                state["ready"] = True
                state["notices"] = event["notices"]
                for notice in event["notices"]:
                    log.info("hardware worker: %s", notice)
            elif kind == "startup_failed":
                state["startup_error"] = event["error"]
            elif kind == "estop":
                state["estop_reason"] = event["reason"]
                state["recovery"] = None
            elif kind == "estop_reset":
                state["estop_reason"] = None
            elif kind == "controller":
                state["controller"], state["gains"] = event["name"], event["gains"]
                self._preparer.sync(event["name"], event["gains"])  # a run's end restores
            elif kind == "homing_started":
                state["homing"] = True
            elif kind in ("homed", "home_failed"):
                state["homing"] = False
                state["home_result"] = event
                state["home_reports"] = state.get("home_reports", 0) + 1
            elif kind == "hold_ended":
                state["holding"] = False
            elif kind == "recovery":
                state["recovery"] = event["reason"]
            elif kind == "recovery_ended":
                state["recovery"] = None
            elif kind == "reference":
                state["reference"] = event["reference"]
            elif kind == "run_ended":
                state["after_run"] = (event["last_tick"], event["enabled_after"])
                state["holding"] = event.get("hold", False)
            elif kind == "rejected":
                state["last_rejection"] = event
                log.warning("hardware worker rejected %s: %s", event["command"], event["reason"])
            elif kind == "loop_crashed":
                log.error("hardware worker loop crashed:\n%s", event["error"])
            self._recorder.feed_event(event)
            self._changed.notify_all()

    def _worker_died(self) -> None:
        """Zero the outputs through the DAQ ourselves; abort the run; report."""
        code = self._process.exitcode
        try:
            with self._safe:
                pass
            zeroed, error = True, None
        except DaqError as exc:
            zeroed, error = False, str(exc)
        self._drain()
        reason = f"hardware worker died (exit code {code})"
        with self._changed:
            self._recorder.abort_active(reason)
            self._state["worker_death"] = {
                "exit_code": code,
                "outputs_zeroed_by_backend": zeroed,
                "zeroing_error": error,
            }
            self._changed.notify_all()
        log.error(
            "%s; outputs %s", reason, "zeroed by the backend" if zeroed else f"NOT zeroed: {error}"
        )

    def _cleanup(self) -> None:
        for q in (self._commands, self._events):
            q.close()
            q.cancel_join_thread()
        # Dropped, so their semaphores are unlinked now, not left to exit handlers that a
        # signal-terminated server (uvicorn re-raises SIGTERM) never runs.
        self._commands = self._events = None
        if self._ring is not None:
            self._ring.close()
        self._process = None
        self._ring = None


def outputs_enabled(
    flags: int, newest_tick: int, run_active: bool, after_run: tuple[int, bool] | None
) -> bool:
    """Whether the controller drives the motor: the newest published tick's flag, except
    just after a run has ended (`after_run`: its last tick and the state it left) while that
    last tick is still the newest published - then the state the run left, so a status read
    right after a run's end never shows it still enabled."""
    if not run_active and after_run is not None and newest_tick <= after_run[0]:
        return after_run[1]
    return bool(flags & FLAG_ENABLED)


def _progress(
    active: RunRecord | None, recent: SampleBatch, period_s: float
) -> dict[str, Any] | None:
    """Progress of the active experiment from the newest tick published: `run_id`,
    `ticks_done`, `n_ticks`, `fraction`, `elapsed_s`, `eta_s`; None without one."""
    if active is None or active.experiment is None:
        return None
    n_ticks = active.experiment["n_ticks"]
    newest = int(recent.data[-1, FIELD["tick"]]) if len(recent.data) else active.first_tick - 1
    done = min(max(newest - active.first_tick + 1, 0), n_ticks)
    return {
        "run_id": active.run_id,
        "ticks_done": done,
        "n_ticks": n_ticks,
        "fraction": done / n_ticks,
        "elapsed_s": done * period_s,
        "eta_s": (n_ticks - done) * period_s,
    }
