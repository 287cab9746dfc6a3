"""The backend's side of the hardware worker: the API the web layer and the CLI use.

    worker = HardwareWorker(WorkerConfig(backend="sim"))
    worker.start()                                   # starts the process, waits for ready
    worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
    worker.home()                                    # blocks: the "homed" / "home_failed" event
    run_id = worker.start_run(Reference("step", 100.0), duration_s=5.0)  # controller=, home_first=
    batch = worker.read_samples(since_index)         # whole batches from the ring
    record = worker.wait_for_run(run_id, timeout_s=10.0)
    worker.set_twin(design)                          # the digital twin (kept across restarts)
    worker.status()                                  # state, timing, twin
    worker.stop()

A supervisor thread (every `poll_s`, and at once when the process ends) drains the
worker's events, assembles runs from the ring, and checks that the process lives. If it
died, the backend opens the DAQ's safe path itself (open zeroes the outputs, close zeroes
them again), aborts the active run with the data that arrived, reports it in `status()`,
and starts a new worker on the same ring with the E-stop latched (`worker restarted after
<cause>`), unless more than `MAX_DEATHS` deaths came within `DEATH_WINDOW_S`.

A stall watch thread (every `STALL_POLL_S`) reads the loop's heartbeat from the ring and
takes no lock: a tick not completed `watchdog_s` after its deadline is a stall. While the
motor is driven, the worker is killed (SIGKILL: a stopped process dies too), the outputs are
zeroed through the same safe path, and the death path above follows with the reason
`worker stalled: no tick for N ms ...`; otherwise the stall is only reported
(`status()["last_stall"]`). On the simulator faster than real time (`sim_speed` N or
"max") a stall is never a trip: simulated time waited with it (outcome "waited"), and
`status()["timing_events"]` counts them.

The ring's consumed index is the oldest sample the backend still needs: the recorder's
read index, or an older one a reader `hold`s (the stored runs' persister); a simulator
faster than real time waits rather than write over it.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing
import multiprocessing.connection
import os
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from backend.control.homing import HOME_TIMEOUT_S
from backend.control.twin import TWIN_SIGNALS, TwinDesign
from backend.identification.plans import ExcitationPlan
from backend.simulation.reference import Reference
from backend.worker.commands import (
    Command,
    EStop,
    Home,
    Prebuilt,
    SelectController,
    SetTwin,
    StartExperiment,
    StartRun,
    StopRun,
)
from backend.worker.config import WorkerConfig
from backend.worker.forkserver import START_METHOD, worker_context
from backend.worker.process import SHUTDOWN, ProcessWatch, worker_main
from backend.worker.recorder import RunRecord, RunRecorder
from backend.worker.ring import (
    FIELD,
    FLAG_ENABLED,
    FLAG_ESTOP,
    TWIN_RMS_FIELDS,
    SampleBatch,
    SampleRing,
)
from backend.worker.timing import timing_summary
from hardware.daq import Daq, DaqError, create_daq

log = logging.getLogger(__name__)

STATUS_TIMING_WINDOW_S = 10.0
HOME_REPORT_MARGIN_S = 5.0
"""How long past a Home's timeout `home` waits for the worker's report."""
RESTART_TIMEOUT_S = 30.0
"""How long a restarted worker may take to be ready (typically a fraction of a second: a fork
of the forkserver; the first start also waits for the forkserver's imports)."""
MAX_DEATHS = 3
DEATH_WINDOW_S = 60.0
EXIT_REPORT_S = 1.0
"""How long the death path waits for a dead worker's exit code (after zeroing)."""
STALL_POLL_S = 0.002
"""How often the stall watch reads the heartbeat."""


class RestartPolicy:
    """Restart after a worker death unless it is the (`max_deaths` + 1)-th within `window_s`
    seconds of `clock`."""

    def __init__(
        self,
        max_deaths: int = MAX_DEATHS,
        window_s: float = DEATH_WINDOW_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_deaths = max_deaths
        self.window_s = window_s
        self._clock = clock
        self._deaths: deque[float] = deque()

    def refusal(self) -> str | None:
        """Record a death now; None if a restart may follow, else why not."""
        now = self._clock()
        self._deaths.append(now)
        while now - self._deaths[0] > self.window_s:
            self._deaths.popleft()
        if len(self._deaths) <= self.max_deaths:
            return None
        return (
            f"{len(self._deaths)} worker deaths within {self.window_s:g} s (more than"
            f" {self.max_deaths}): not restarted again; restart flexlab"
        )


class WorkerProcess:
    """A worker process whose death the kernel reports at once, by a pidfd (`exit`):
    multiprocessing's `is_alive` and sentinel of a forkserver's child wait until the
    forkserver has reaped it and sent its exit code, which on a busy host is tens of ms of
    the zeroing's 100. `exitcode` waits up to `EXIT_REPORT_S` for that report."""

    def __init__(self, process: multiprocessing.process.BaseProcess) -> None:
        self._process = process
        self.exit: ProcessWatch | None = None

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def start(self) -> None:
        self._process.start()
        self.exit = ProcessWatch(self._process.pid)

    def is_alive(self) -> bool:
        return self.exit is not None and not self.exit.gone()

    @property
    def exitcode(self) -> int | None:
        self._process.join(EXIT_REPORT_S)
        return self._process.exitcode

    def join(self, timeout_s: float | None = None) -> None:
        self._process.join(timeout_s)

    def kill(self) -> None:
        self._process.kill()


class WorkerStartupError(RuntimeError):
    """The worker process could not start its loop (e.g. the DAQ would not open)."""


class HardwareWorker:
    """Starts, feeds, reads and supervises one hardware worker process.

    `safe_daq` builds the (unopened) DAQ the backend opens to zero the outputs when the
    worker died; by default the configured backend. It is built at `start`, so the death
    path only opens and closes it. After a death a new worker process is started on the
    same ring, E-stop latched, as `restart_policy` allows (default: `RestartPolicy()`);
    with `WorkerConfig.spare_worker` a spare process, started `spare_delay_s` after a
    worker is ready (WorkerConfig), becomes it at once.
    """

    def __init__(
        self,
        config: WorkerConfig,
        safe_daq: Callable[[], Daq] | None = None,
        start_method: str = START_METHOD,
        poll_s: float = 0.02,
        restart_policy: RestartPolicy | None = None,
    ) -> None:
        self.config = config
        self._safe_daq = safe_daq or (lambda: create_daq(config.backend, config.daq))
        self._context = worker_context(start_method)
        self._poll_s = poll_s
        self._restart_policy = restart_policy or RestartPolicy()
        self._preparer = config.command_preparer()
        self._recorder = RunRecorder(config.period_s)
        self._run_ids = itertools.count(1)
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._ring: SampleRing | None = None
        self._process = None
        self._spare: tuple[Any, Any, Any, Any] | None = None
        self._spare_due: float | None = None
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._read_index = 0
        self._state: dict[str, Any] = {}
        self._safe_lock = threading.Lock()  # the two zeroing paths; nothing else takes it
        self._watch: threading.Thread | None = None
        self._stall_reason: str | None = None
        self._last_stall: dict[str, Any] | None = None
        self._timing_events = 0
        self._holds: dict[object, int] = {}

    # -- life cycle ----------------------------------------------------------------------

    def start(self, timeout_s: float = 30.0) -> None:
        """Start the worker (a fork of the workers' forkserver, forkserver.py) and wait until
        its loop runs; WorkerStartupError if it cannot."""
        if self._process is not None:
            raise RuntimeError("the hardware worker is already started")
        self._safe = self._safe_daq()  # built now (touches nothing): the death path only opens
        self._ring = SampleRing.create(self.config.ring_capacity)
        try:
            self._spawn(self.config, timeout_s, {})
        except WorkerStartupError:
            self._cleanup()
            raise
        self._thread = threading.Thread(target=self._supervise, name="worker-supervisor")
        self._thread.daemon = True
        self._thread.start()
        self._watch = threading.Thread(target=self._watch_ticks, name="worker-stall-watch")
        self._watch.daemon = True
        self._watch.start()

    def _spawn(self, config: WorkerConfig, timeout_s: float, kept: dict[str, Any]) -> None:
        """Start a worker process on the ring with new queues and wait for its "ready";
        the state starts afresh but for `kept`. WorkerStartupError if it does not start (the
        process is killed, its queues are left for `_cleanup` / `_close_queues`)."""
        spare, self._spare = self._spare, None
        from_spare = spare is not None and spare[0].is_alive()
        if from_spare:  # imported already (or importing): it starts at once
            process, commands, events, _ = spare
            commands.put(config)
        else:
            if spare is not None:
                _close(spare[1:3])
            commands, events = self._context.Queue(), self._context.Queue()
            process = WorkerProcess(
                self._context.Process(
                    target=worker_main,
                    args=(config, self._ring.name, commands, events, os.getpid()),
                    name="flexlab-hardware-worker",
                    daemon=True,
                )
            )
        with self._lock:
            self._commands, self._events, self._process = commands, events, process
            twin = config.twin
            self._state = {
                "estop_reason": config.start_estop_reason,
                "controller": None,
                "gains": {},
                "reference": None,
                "twin_model": None if twin is None else twin.model_id,
                "twin_design": None if twin is None else twin.public(),
                "twin_mismatch": None,
                **kept,
            }
        if not from_spare:
            process.start()
        deadline = time.monotonic() + timeout_s
        while "ready" not in self._state and not self._stopping:
            remaining = deadline - time.monotonic()
            try:
                event = events.get(timeout=max(min(remaining, 0.1), 0.0))
            except queue.Empty:
                event = None
            if event is not None:
                self._handle(event)
            if "startup_error" in self._state or (not process.is_alive() and event is None):
                process.kill()
                raise WorkerStartupError(
                    self._state.get("startup_error", "the worker process exited at start-up")
                )
            if remaining <= 0.0:
                process.kill()
                raise WorkerStartupError(f"the worker did not start within {timeout_s:g} s")
        if config.spare_worker:
            self._spare_due = time.monotonic() + self.config.spare_delay_s

    def _start_spare(self) -> tuple[Any, Any, Any, Any]:
        """A spare worker process (its queues, and the event it sets once started): it
        waits for the config of a restart, so a restart does not wait for a process start."""
        commands, events = self._context.Queue(), self._context.Queue()
        ready = self._context.Event()
        process = WorkerProcess(
            self._context.Process(
                target=spare_main,
                args=(
                    self._ring.name,
                    commands,
                    events,
                    os.getpid(),
                    self.config.parent_check_s,
                    ready,
                ),
                name="flexlab-hardware-worker-spare",
                daemon=True,
            )
        )
        process.start()
        return process, commands, events, ready

    @property
    def spare_ready(self) -> bool:
        """Whether a spare worker process is imported and waiting (`spare_worker`)."""
        spare = self._spare
        return spare is not None and spare[3].is_set() and spare[0].is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the worker to stop (outputs zeroed, active run aborted), wait, clean up."""
        if self._process is None:
            return
        self._stopping = True
        for thread in (self._thread, self._watch):  # they end at their next poll
            if thread is not None:
                thread.join(timeout_s)
        self._commands.put(SHUTDOWN)
        self._process.join(timeout_s)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout_s)
        self._drain()
        self._cleanup()
        spare, self._spare = self._spare, None
        if spare is not None:  # it holds nothing (no DAQ, no ring): killed, not waited for
            spare[0].kill()
            spare[0].join(timeout_s)
            _close(spare[1:3])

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
        """Send a command (applied at a tick boundary, in order); ValueError if it cannot apply.
        It is prepared here and sent with its preparation (`Prebuilt`): the worker's process
        builds no controller or twin while its loop runs. A SetTwin's design becomes the
        config's `twin`: a restarted worker runs it too."""
        with self._lock:
            if self._process is None or not self._process.is_alive():
                raise RuntimeError("the hardware worker is not running")
            self._commands.put(Prebuilt(command, self._preparer.prepare(command)))
            if isinstance(command, SetTwin):
                self.config = replace(self.config, twin=command.design)

    def estop(self, reason: str) -> None:
        """Send an E-stop at once: unprepared and without the lock, so it never waits behind
        another thread's command being prepared (a controller or a twin built under it)."""
        process, commands = self._process, self._commands
        if process is None or commands is None or not process.is_alive():
            raise RuntimeError("the hardware worker is not running")
        try:
            commands.put(Prebuilt(EStop(reason), None))  # nothing to build
        except (OSError, ValueError) as exc:  # its queue closed by a restart just now
            raise RuntimeError(f"the hardware worker is being restarted: {exc}") from None

    def set_twin(self, design: TwinDesign | None) -> None:
        """Run the digital twin `design` beside the loop (None: none), from the next tick."""
        self.command(SetTwin(design))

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

    def home(self, timeout_s: float = HOME_TIMEOUT_S) -> dict[str, Any]:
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

    def hold(self, reader: object, index: int) -> None:
        """`reader` still needs the samples from `index` on: a simulator faster than real
        time does not write over them until it moves on or `release`s."""
        with self._lock:
            self._holds[reader] = index

    def release(self, reader: object) -> None:
        with self._lock:
            self._holds.pop(reader, None)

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
        timing of the last `STATUS_TIMING_WINDOW_S`, notices, the last worker death if any
        (`restarts_stopped` says why no new worker was started), the restarts so far, the
        last stall and the stalls seen (`_watch_ticks`: `last_stall`, `timing_events`) and
        the simulator's `speed`."""
        if self._ring is None:
            raise RuntimeError("the hardware worker is not started")
        alive = self._process.is_alive() and "ready" in self._state  # a restart: not yet
        recent = self._ring.latest(round(STATUS_TIMING_WINDOW_S / self.config.period_s))
        flags = int(recent.data[-1, FIELD["flags"]]) if len(recent.data) else 0
        newest = int(recent.data[-1, FIELD["tick"]]) if len(recent.data) else -1
        stall = self._stall_reason  # a stalled worker killed, before the death path runs
        with self._lock:
            state = dict(self._state)
            active = self._recorder.active
        estop_reason = stall or state["estop_reason"]
        estop = bool(flags & FLAG_ESTOP) or estop_reason is not None
        # Latched, dead or not yet ready: nothing drives the motor, whatever the newest
        # published tick (a dead worker's last one) said.
        enabled = (
            alive
            and not estop
            and outputs_enabled(flags, newest, active is not None, state.get("after_run"))
        )
        return {
            "backend": self.config.backend,
            "alive": alive,
            "pid": self.pid,
            "estop": estop,
            "estop_reason": estop_reason,
            "enabled": enabled,
            "controller": state["controller"],
            "gains": state["gains"],
            "K": state.get("K"),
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
            "worker_restarts": state.get("restarts", 0),
            "twin": _twin_status(state, recent),
            "last_fault": state.get("last_fault"),
            "last_stall": self._last_stall,
            "timing_events": self._timing_events,
            "speed": self.config.sim_speed,
        }

    # -- supervision ---------------------------------------------------------------------

    def _supervise(self) -> None:
        """Drain every `poll_s`; the process's pidfd wakes it at once when it dies. After a
        death: zero, abort the run, and restart the worker while the policy allows it."""
        while not self._stopping:
            if not self._process.is_alive():
                if self._stopping:
                    return
                reason = self._worker_died()  # zeroes first, then drains
                if not self._restart(reason):
                    return
                continue
            self._drain()
            if self._spare_due is not None and time.monotonic() >= self._spare_due:
                self._spare, self._spare_due = self._start_spare(), None
            multiprocessing.connection.wait([self._process.exit], self._poll_s)

    def _restart(self, death: str) -> bool:
        """A new worker on the same ring (the live stream reads on), E-stop latched with
        `worker restarted after <death>`, the live controller selected again with its gains
        as they were (not a run's own controller); False when the policy refuses or the new
        worker does not start (the status says why)."""
        refusal = self._restart_policy.refusal()
        with self._lock:
            old = dict(self._state)
        if refusal is None:
            self._close_queues()
            config = replace(self.config, start_estop_reason=f"worker restarted after {death}")
            kept = {
                "worker_death": old["worker_death"],
                "restarts": old.get("restarts", 0) + 1,
                "live_controller": old.get("live_controller"),
            }
            try:
                self._spawn(config, RESTART_TIMEOUT_S, kept)
            except WorkerStartupError as exc:
                refusal = f"the restart failed: {exc}"
        if refusal is not None:
            with self._changed:
                self._state["worker_death"] = {**old["worker_death"], "restarts_stopped": refusal}
                self._state["restarts"] = old.get("restarts", 0)  # a failed one is none
                self._changed.notify_all()
            log.error("hardware worker not restarted: %s", refusal)
            return False
        log.warning("hardware worker restarted (pid %s), E-stop latched", self.pid)
        name, gains = old.get("live_controller") or (None, {})
        if name is not None:  # the live one as it was (not a run's own), its gains changed
            try:
                self.command(SelectController(name, gains))
            except (RuntimeError, ValueError) as exc:  # dead again: the next loop sees it
                log.error("the live controller was not selected again: %s", exc)
        return True

    def _watch_ticks(self) -> None:
        """Every `STALL_POLL_S`, the heartbeat of the worker that is ready: a tick not
        completed `watchdog_s` after its deadline is a stall. While the motor is driven (the
        tick in progress or the newest published one), `_stalled` kills and zeroes; otherwise
        `last_stall` reports it, until the ticks resume. Reads shared memory and attributes
        only: no lock, nothing the request path or the worker can hold. On the simulator
        faster than real time a stall is a timing event: reported "waited", never killed."""
        limit_ns = round(self.config.watchdog_s * 1e9)
        paced = self.config.paced
        stalled_since: int | None = None  # the stall's last completion, while it lasts
        killed = None
        while not self._stopping:
            time.sleep(STALL_POLL_S)
            process, ring = self._process, self._ring
            if process is None or ring is None or "ready" not in self._state:
                stalled_since = None
                continue
            beat = ring.heartbeat()
            now = time.monotonic_ns()
            if beat.deadline_ns == 0 or now - beat.deadline_ns <= limit_ns:
                if stalled_since is not None:  # the ticks resumed
                    gap_ms = (beat.completed_ns - stalled_since) * 1e-6
                    outcome = "resumed" if paced else "waited"
                    resumed = {"no_tick_ms": round(gap_ms, 1), "outcome": outcome}
                    self._last_stall = {**self._last_stall, **resumed}
                    stalled_since = None
                continue
            if process is killed or process.exit.gone():
                continue  # it died (or dies): the death path has it
            gap_ms = (now - beat.completed_ns) * 1e-6
            driven = beat.driving or bool(ring.newest_flags() & FLAG_ENABLED)
            stall = {
                "no_tick_ms": round(gap_ms, 1),
                "tick": int(ring.latest(1).column("tick")[0]) if ring.write_index else None,
                "driven": driven,
                "outcome": None if paced else "waited",
            }
            if stalled_since is None:
                self._timing_events += 1
            stalled_since = beat.completed_ns
            if driven and paced:
                self._stalled(process, gap_ms, stall)
                stalled_since, killed = None, process
            else:
                self._last_stall = stall

    def _stalled(self, process: Any, gap_ms: float, stall: dict[str, Any]) -> None:
        """Kill the stuck worker and zero at once, not after its exit (tens of ms on a busy
        host); the status says the stall's reason from now, the death path reports it."""
        limit_ms = self.config.watchdog_s * 1e3
        self._stall_reason = (
            f"worker stalled: no tick for {gap_ms:.0f} ms while driving the motor"
            f" (watchdog {limit_ms:g} ms past a deadline); killed"
        )
        with contextlib.suppress(ProcessLookupError):  # gone already
            os.kill(process.pid, signal.SIGKILL)
        self._zero_outputs()
        self._last_stall = {**stall, "outcome": "killed"}

    def _zero_outputs(self) -> tuple[bool, str | None]:
        """Open and close the backend's own DAQ (both zero the outputs): (zeroed, error)."""
        with self._safe_lock:
            try:
                with self._safe:
                    pass
            except DaqError as exc:
                return False, str(exc)
        return True, None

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
            self._ring.consume(min((self._read_index, *self._holds.values())))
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
                state["K"] = event.get("K")
                if not event.get("run_own"):  # the controller a restart selects again
                    state["live_controller"] = (event["name"], event["gains"])
                self._preparer.sync(event["name"], event["gains"])  # a run's end restores
            elif kind == "homing_started":
                state["homing"] = True
            elif kind in ("homed", "home_failed"):
                state["homing"] = False
                state["home_result"] = event
                state["home_reports"] = state.get("home_reports", 0) + 1
            elif kind == "hold_ended":  # its last tick was published enabled, as a run's
                state["holding"] = False
                state["after_run"] = (event["last_tick"], event["enabled_after"])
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
            elif kind == "fault_injected":
                state["last_fault"] = event
                log.warning("fault injected into the %s backend: %s", self.config.backend, event)
            elif kind == "twin":
                state["twin_model"], state["twin_design"] = event["model"], event["design"]
                state["twin_mismatch"] = None
            elif kind == "twin_mismatch":
                state["twin_mismatch"] = event
            elif kind == "twin_match":
                state["twin_mismatch"] = None
            elif kind == "twin_failed":
                state["twin_model"] = state["twin_design"] = state["twin_mismatch"] = None
                state["twin_failure"] = event["reason"]
                log.error("hardware worker dropped the digital twin: %s", event["reason"])
            elif kind == "loop_crashed":
                log.error("hardware worker loop crashed:\n%s", event["error"])
            self._recorder.feed_event(event)
            self._changed.notify_all()

    def _worker_died(self) -> str:
        """Zero the outputs through the DAQ ourselves; abort the run; report; the death's
        reason."""
        zeroed, error = self._zero_outputs()
        code = self._process.exitcode
        self._ring.clear_heartbeat()  # the next worker's beats start afresh
        self._drain()
        cause = f"exit code {code}"
        if code is not None and code < 0:
            cause += f", {signal.Signals(-code).name}"
        reason = self._stall_reason or f"hardware worker died ({cause})"
        with self._changed:
            self._recorder.abort_active(reason)
            self._state["estop_reason"] = reason  # the outputs are cut: until the restart's
            self._state["worker_death"] = {
                "reason": reason,
                "exit_code": code,
                "outputs_zeroed_by_backend": zeroed,
                "zeroing_error": error,
            }
            self._changed.notify_all()
        self._stall_reason = None  # after the state has it: `status` reads it first
        log.error(
            "%s; outputs %s", reason, "zeroed by the backend" if zeroed else f"NOT zeroed: {error}"
        )
        return reason

    def _cleanup(self) -> None:
        self._close_queues()
        if self._ring is not None:
            self._ring.close()
        self._process = None
        self._ring = None

    def _close_queues(self) -> None:
        _close((self._commands, self._events))
        # Dropped, so their semaphores are unlinked now, not left to exit handlers that a
        # signal-terminated server (uvicorn re-raises SIGTERM) never runs.
        self._commands = self._events = None


def _close(queues: tuple[Any, ...]) -> None:
    for q in queues:
        q.close()
        q.cancel_join_thread()


def spare_main(
    ring_name: str,
    commands: Any,
    events: Any,
    backend_pid: int,
    parent_check_s: float,
    ready: Any,
) -> None:
    """Entry point of a spare worker process (imported: `ready` is set): its first message
    is the WorkerConfig to run the worker with (`worker_main`); the backend's death ends it
    (it never opened the DAQ)."""
    ready.set()
    backend = ProcessWatch(backend_pid)
    while not backend.gone():
        try:
            message = commands.get(timeout=parent_check_s)
        except queue.Empty:
            continue
        except KeyboardInterrupt:  # the terminal's Ctrl-C: the backend stops it
            continue
        if isinstance(message, WorkerConfig):
            worker_main(message, ring_name, commands, events, backend_pid)
        return


def _twin_status(state: dict[str, Any], recent: SampleBatch) -> dict[str, Any] | None:
    """The digital twin as the status shows it: `model`, `residual_rms` per signal (the
    newest published tick's windowed innovation RMS; None before its first step),
    `mismatch`, the mismatched `signals` and the `reason` (from the worker's events), the
    design's `window_s` / `normal_rms` / `thresholds`; None without a twin."""
    if state.get("twin_model") is None:
        return None
    newest = recent.data[-1] if len(recent.data) else None
    residual: dict[str, float | None] = {}
    for signal_name, name in zip(TWIN_SIGNALS, TWIN_RMS_FIELDS, strict=True):
        value = None if newest is None else float(newest[FIELD[name]])
        residual[signal_name] = value if value is not None and value == value else None
    mismatch = state.get("twin_mismatch")
    design = state.get("twin_design") or {}
    return {
        **{key: value for key, value in design.items() if key != "model"},
        "model": state["twin_model"],
        "residual_rms": residual,
        "mismatch": mismatch is not None,
        "signals": [] if mismatch is None else list(mismatch["signals"]),
        "reason": None if mismatch is None else mismatch["reason"],
    }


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
