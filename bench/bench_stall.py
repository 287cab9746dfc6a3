"""Stall and death supervision: the worker SIGSTOPped or SIGKILLed mid-run, or its backend
SIGKILLed: time to zero output (and to the reason).

On the simulator and the emulated DAS-1600, FLEXLAB_BENCH_STALL_TRIES times each (default
10): a run drives the motor, the worker process is SIGSTOPped, and the backend's stall watch
(the default watchdog, 30 ms past a deadline) kills it, zeroes the outputs and restarts it
with the E-stop latched. Figures (p50 / max):

- `HardwareWorker` (real-time settings where permitted, a spare worker as the app keeps):
  from the SIGSTOP to zero output, read back from the backend's safe DAQ (the stopped
  worker's DAQ lives in its process: the safe path's DAQ is one of this process that holds
  a mid-run output until zeroed), to the reason in `status()` (read after the zero), the
  gap the reason names, and to the new worker's first sample;
- `flexlab serve` (a process of its own, as deployed): from the SIGSTOP to `estop_reason`
  `worker stalled: ...` in GET /api/status, polled back to back (3 tries per server: the
  restart policy allows 3 deaths a minute);
- the worker SIGKILLed (`HardwareWorker`, as above): from the kill to zero output through
  the backend's safe path (target <= 100 ms);
- the backend SIGKILLed (a process of its own running a `HardwareWorker` with current
  flowing): from the kill to the monotonic time the worker reports its DAQ zeroed on its
  stderr (target <= 100 ms), BACKEND_TRIES times.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import re
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from backend.simulation.reference import Reference
from backend.worker import HardwareWorker, ResetEStop, SelectController, WorkerConfig
from backend.worker.process import ZEROED_MARK
from backend.worker.ring import FIELD, FLAG_ENABLED
from backend.worker.supervisor import MAX_DEATHS, RestartPolicy
from bench.bench_web import RUN
from bench.served import AUTH, serve
from hardware.daq import DaqConfig, EmulatedDas1600, EmulatedDas1600Daq, EmulatedRig
from hardware.daq.sim import SimDaq, build_plant

TRIES = int(os.environ.get("FLEXLAB_BENCH_STALL_TRIES", "10"))
BACKEND_TRIES = 5
BACKENDS = ("sim", "das1600-emulated")
HELD_A = 1.5
HELD_CODES = [3000, 4095]
STALLED = re.compile(r"worker stalled: no tick for (\d+) ms")
WAIT_S = 30.0
POLL_S = 0.0002
LONG_RUN = {**RUN, "duration_s": 120.0}


class HeldOutputs:
    """The backend's safe-path DAQ, holding a mid-run output (`hold`) until it is zeroed."""

    def __init__(self, backend: str) -> None:
        config = DaqConfig()
        plant = build_plant(config.sim, config.calibration)
        if backend == "sim":
            self.daq = SimDaq(config, plant)
        else:
            self.card = EmulatedDas1600(dac_range_v=config.das1600.dac_range_v)
            self.daq = EmulatedDas1600Daq(config, EmulatedRig(self.card, plant, config))
        self.backend = backend

    def hold(self) -> None:
        if self.backend == "sim":
            self.daq.commanded_current_a = HELD_A
        else:
            self.card.dac_codes = list(HELD_CODES)

    def zero(self) -> bool:
        if self.backend == "sim":
            return self.daq.commanded_current_a == 0.0 and not self.daq.is_open
        return self.card.dac_codes == [0, 0]


def _wait(predicate, what: str, every_s: float = 0.001):
    deadline = time.monotonic() + WAIT_S
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(every_s)
    return value


def _worker_tries(backend: str) -> dict[str, list[float]]:
    held = HeldOutputs(backend)
    config = WorkerConfig(backend=backend, spare_worker=True, spare_delay_s=0.0)
    worker = HardwareWorker(
        config, safe_daq=lambda: held.daq, restart_policy=RestartPolicy(max_deaths=2 * TRIES)
    )
    figures: dict[str, list[float]] = {
        "zero": [],
        "reason": [],
        "gap": [],
        "restart": [],
        "killed_zero": [],
    }
    with worker:
        worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
        for _ in range(TRIES):
            _worker_try(worker, held, figures)
            _kill_try(worker, held, figures)
    return figures


def _driving(worker: HardwareWorker, held: HeldOutputs) -> tuple[int, int]:
    """A run driving the motor (the E-stop reset first, a spare ready), the safe path's
    DAQ holding its output: the worker's (pid, write index)."""
    if worker.status()["estop"]:
        worker.command(ResetEStop())
        _wait(lambda: not worker.status()["estop"], "the reset")
    _wait(lambda: worker.spare_ready, "the spare worker", every_s=0.05)
    worker.start_run(Reference("sine", 30.0, 2.0))
    _wait(
        lambda: (
            int(worker.read_samples(worker.write_index - 1).data[-1, FIELD["flags"]]) & FLAG_ENABLED
        ),
        "a driving tick",
    )
    held.hold()
    return worker.pid, worker.write_index


def _kill_try(worker: HardwareWorker, held: HeldOutputs, figures: dict[str, list[float]]) -> None:
    pid, index = _driving(worker, held)
    killed = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    _wait(held.zero, "the outputs zeroed", POLL_S)
    figures["killed_zero"].append(time.monotonic() - killed)
    _wait(lambda: worker.pid != pid and worker.write_index > index + 1, "a new worker")


def _backend(pids: Any, backend: str, stderr_path: str) -> None:
    """A backend process: a worker (its stderr into `stderr_path`) driving a run; reports
    the worker's pid, then idles until killed."""
    with open(stderr_path, "wb") as stderr:
        os.dup2(stderr.fileno(), 2)  # the spawned worker inherits it
    worker = HardwareWorker(WorkerConfig(backend=backend))
    worker.start()
    worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
    worker.start_run(Reference("sine", 30.0, 2.0))
    _wait(lambda: worker.status()["enabled"], "the run")
    pids.put(worker.pid)
    while True:
        time.sleep(1.0)


def _backend_death_tries(backend: str) -> list[float]:
    """Seconds from the backend's SIGKILL to the worker's report of its outputs zeroed."""
    context = multiprocessing.get_context("spawn")
    seconds = []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(BACKEND_TRIES):
            stderr_path = f"{folder}/stderr-{k}"
            pids = context.Queue()
            process = context.Process(target=_backend, args=(pids, backend, stderr_path))
            process.start()
            try:
                worker_pid = pids.get(timeout=WAIT_S)
                killed = time.monotonic()
                os.kill(process.pid, signal.SIGKILL)
                _wait(lambda pid=worker_pid: not Path(f"/proc/{pid}").exists(), "the exit")
            finally:
                process.kill()
                process.join(5.0)
            text = Path(stderr_path).read_text(errors="replace")
            zeroed = [line for line in text.splitlines() if ZEROED_MARK in line]
            if not zeroed:
                raise RuntimeError(f"the worker did not report its outputs zeroed:\n{text}")
            seconds.append(float(zeroed[0].split(ZEROED_MARK)[1].split()[0]) - killed)
    return seconds


def _worker_try(worker: HardwareWorker, held: HeldOutputs, figures: dict[str, list[float]]) -> None:
    pid, index = _driving(worker, held)
    with _stopped(pid) as stopped:
        while not held.zero():  # sleeping: a spin here would hold the backend's GIL
            if time.monotonic() - stopped > WAIT_S:
                raise RuntimeError("the outputs were not zeroed")
            time.sleep(POLL_S)
        figures["zero"].append(time.monotonic() - stopped)
        reason = _wait(
            lambda: STALLED.search(worker.status()["estop_reason"] or ""), "the reason", POLL_S
        )
        figures["reason"].append(time.monotonic() - stopped)
        figures["gap"].append(float(reason.group(1)) * 1e-3)
        _wait(lambda: worker.pid != pid and worker.write_index > index + 1, "a new worker")
        figures["restart"].append(time.monotonic() - stopped)


@contextlib.contextmanager
def _stopped(pid: int) -> Iterator[float]:
    """SIGSTOP `pid`; the monotonic time it was sent. A process the stall watch did not
    kill is let go on afterwards."""
    stopped = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        yield stopped
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)


def _worker_pid(server_pid: int) -> int | None:
    """The server's one live hardware worker process (a fork of the server's workers'
    forkserver), or None."""
    workers = []
    for server_child in _children(server_pid):
        if b"multiprocessing.forkserver" in _cmdline(server_child):
            workers += [pid for pid in _children(server_child) if _cmdline(pid)]
    return workers[0] if len(workers) == 1 else None


def _children(pid: int) -> list[int]:
    pids = []
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            pids += [int(child) for child in children.read_text().split()]
    return pids


def _cmdline(pid: int) -> bytes:
    """Its command line; empty once it has exited (a zombie's too)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _api_tries(backend: str) -> list[float]:
    """Seconds from the SIGSTOP to the stall's reason in GET /api/status."""
    times: list[float] = []
    failed_starts = 0
    while len(times) < TRIES:
        env = {"FLEXLAB_HARDWARE": backend, "FLEXLAB_WORKER_SPARE": "0"}  # one child
        try:
            with (
                serve(**env) as (base, server),
                httpx.Client(base_url=base, timeout=30.0) as client,
            ):
                for _ in range(min(MAX_DEATHS, TRIES - len(times))):
                    times.append(_api_try(client, server.pid))
        except RuntimeError:  # a start slower than serve's limit on a loaded machine
            failed_starts += 1
            if failed_starts > MAX_DEATHS:
                raise
    return times


def _api_try(client: httpx.Client, server_pid: int) -> float:
    if client.get("/api/status").json()["estop"]:  # the last try's: reset once the new
        _wait(  # worker takes commands (503 while the restart selects its controller)
            lambda: client.post("/api/estop/reset", headers=AUTH).status_code != 503,
            "the reset",
            0.05,
        )
    client.post("/api/runs", json=LONG_RUN, headers=AUTH).raise_for_status()
    _wait(lambda: client.get("/api/status").json()["enabled"], "the run", 0.01)
    pid = _wait(lambda: _worker_pid(server_pid), "the worker's pid", 0.01)
    with _stopped(pid) as stopped:
        _wait(
            lambda: STALLED.search(client.get("/api/status").json()["estop_reason"] or ""),
            "the reason in /api/status",
            every_s=0.0,
        )
        seconds = time.monotonic() - stopped
        _wait(
            lambda: (
                client.get("/api/status").json()["worker_alive"]
                and _worker_pid(server_pid) not in (None, pid)
            ),
            "the new worker",
            0.01,
        )
    return seconds


def _ms(name: str, seconds: list[float]) -> dict[str, float]:
    values = np.asarray(seconds) * 1e3
    return {f"{name}_p50_ms": float(np.median(values)), f"{name}_max_ms": float(values.max())}


def run() -> dict:
    figures: dict = {"tries": TRIES, "watchdog_ms": WorkerConfig().watchdog_s * 1e3}
    for backend in BACKENDS:
        tries = _worker_tries(backend)
        figures |= _ms(f"{backend}_sigstop_to_zero", tries["zero"])
        figures |= _ms(f"{backend}_sigstop_to_reason_in_status", tries["reason"])
        figures |= _ms(f"{backend}_reason_no_tick", tries["gap"])
        figures |= _ms(f"{backend}_sigstop_to_new_worker_sample", tries["restart"])
        figures |= _ms(f"{backend}_worker_sigkill_to_zero", tries["killed_zero"])
        figures |= _ms(f"{backend}_backend_sigkill_to_zero", _backend_death_tries(backend))
        print(f"  {backend}: {figures}", flush=True)  # kept if the served part fails
    for backend in BACKENDS:
        figures |= _ms(f"{backend}_sigstop_to_reason_in_api_status", _api_tries(backend))
    return figures
