"""The worker as a real process: start-up, the shared-memory ring, runs, worker death and
backend death. Each test runs a second or two of real time; waits are bounded polls."""

import multiprocessing
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from backend.simulation.reference import Reference
from backend.worker import (
    EStop,
    HardwareWorker,
    SelectController,
    UpdateGains,
    WorkerConfig,
    WorkerStartupError,
)
from backend.worker.process import ZEROED_MARK
from hardware.daq import DaqConfig, Das1600Config, EmulatedDas1600, EmulatedDas1600Daq, EmulatedRig
from hardware.daq.sim import build_plant

ZEROED_WITHIN_MS = 1000.0
"""Outputs zeroed after a death within the second, on a loaded host too: the target
(<= 100 ms) is measured by `python -m bench stall`, not here."""
RESTARTED_WITHIN_MS = 30_000.0
"""A new worker after a death: a restart, not a hang (its time: `python -m bench stall`)."""

STEP = Reference("step", 30.0)
PD_GAINS = {"kp": 2.9, "kd": 1.4}


def config(backend="sim", **fields):
    """Not real-time, and a watchdog a loaded test machine does not trip."""
    defaults = {"realtime": False, "ring_capacity": 4096, "watchdog_s": 10.0}
    return WorkerConfig(**{"backend": backend, **defaults, **fields})


def wait_for(predicate, timeout_s=15.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_the_worker_process_publishes_batches_and_records_a_run(backend):
    with HardwareWorker(config(backend)) as worker:
        assert worker.pid != os.getpid()
        wait_for(lambda: worker.write_index > 20, what="samples")
        first = worker.read_samples(0)
        ticks = first.column("tick")
        assert first.lost == 0 and first.first_index == 0
        np.testing.assert_array_equal(ticks, np.arange(len(ticks)))
        worker.command(SelectController("pd", PD_GAINS))
        run_id = worker.start_run(STEP, duration_s=0.5)
        record = worker.wait_for_run(run_id, timeout_s=15.0)
        later = worker.read_samples(first.next_index)
        assert later.first_index == first.next_index and later.lost == 0
        holding = worker.status()
        wait_for(lambda: not worker.status()["holding"], what="the hold's end")
        status = worker.status()
    assert holding["holding"] and holding["enabled"]  # the run's end holds
    assert record.status == "completed" and record.lost == 0 and len(record.samples) == 168
    assert record.signal("angle")[-1] > 0.05 and record.timing["ticks"] == 168
    assert status["backend"] == backend and status["alive"] and not status["estop"]
    assert status["controller"] == "pd" and status["gains"] == PD_GAINS
    assert status["active_run"] is None and not status["enabled"]
    assert status["timing"]["ticks"] > 168 and "lateness_p99_ms" in status["timing"]


def test_a_slow_reader_learns_how_many_samples_it_lost():
    with HardwareWorker(config(ring_capacity=64)) as worker:
        wait_for(lambda: worker.write_index > 200, what="a full ring")
        batch = worker.read_samples(0)
    assert batch.lost >= 200 - 64 and batch.first_index == batch.lost
    np.testing.assert_array_equal(
        batch.column("tick"), np.arange(batch.first_index, batch.first_index + len(batch.data))
    )


def test_estop_through_the_api_latches_in_the_status():
    with HardwareWorker(config()) as worker:
        worker.command(SelectController("pd", PD_GAINS))
        run_id = worker.start_run(STEP)
        worker.command(EStop("test E-stop"))
        record = worker.wait_for_run(run_id, timeout_s=15.0)
        wait_for(lambda: worker.status()["estop"], what="E-stop in the samples")
        status = worker.status()
    assert (record.status, record.reason) == ("aborted", "test E-stop")
    assert status["estop_reason"] == "test E-stop" and not status["enabled"]


def test_a_das1600_that_cannot_open_is_a_clear_startup_error(tmp_path):
    missing = DaqConfig(das1600=Das1600Config(port_path=str(tmp_path / "port")))
    worker = HardwareWorker(config("das1600", daq=missing))
    with pytest.raises(WorkerStartupError, match="does not exist"):
        worker.start()


def test_when_the_worker_dies_the_backend_zeroes_the_outputs_and_aborts_the_run():
    daq_config = DaqConfig()
    card = EmulatedDas1600(dac_range_v=daq_config.das1600.dac_range_v)
    card.dac_codes = [3000, 4000]  # what the card holds after a crash

    def safe_daq():
        rig = EmulatedRig(card, build_plant(daq_config.sim, daq_config.calibration), daq_config)
        return EmulatedDas1600Daq(daq_config, rig)

    worker = HardwareWorker(config("das1600-emulated"), safe_daq=safe_daq)
    worker.start()
    try:
        worker.command(SelectController("pd", PD_GAINS))
        run_id = worker.start_run(STEP)
        wait_for(lambda: worker.run(run_id) is not None, what="the run")
        os.kill(worker.pid, signal.SIGKILL)
        record = worker.wait_for_run(run_id, timeout_s=15.0)
        wait_for(lambda: worker.status()["worker_death"] is not None, what="the report")
        status = worker.status()
    finally:
        worker.stop()
    assert record.status == "aborted" and "worker died" in record.reason
    assert len(record.samples) > 0
    assert status["worker_death"]["exit_code"] == -signal.SIGKILL  # then restarted, at once
    assert status["worker_death"]["outputs_zeroed_by_backend"]
    assert card.dac_codes == [0, 0]


def zeroed_report(stderr_path) -> tuple[float, str] | None:
    """(monotonic time, line) of the worker's "outputs zeroed" line for a dead backend."""
    for line in Path(stderr_path).read_text(errors="replace").splitlines():
        if ZEROED_MARK in line:
            return float(line.split(ZEROED_MARK)[1].split()[0]), line
    return None


def _backend(pids, backend, stderr_path):
    """A backend process: starts a worker (its stderr into `stderr_path`), runs a step with
    current flowing, reports the worker's pid, then idles."""
    with open(stderr_path, "wb") as f:
        os.dup2(f.fileno(), 2)  # the forkserver, started after, and its forks inherit it
    worker = HardwareWorker(config(backend))
    worker.start()
    worker.command(SelectController("pd", PD_GAINS))
    worker.start_run(STEP)
    pids.put(worker.pid)
    while True:
        time.sleep(1.0)


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_when_the_backend_dies_the_worker_zeroes_and_exits(tmp_path, backend):
    """Zero output (the DAQ's command, the emulated card's D/A codes), reported by the
    worker with the time it was zeroed."""
    stderr_path = tmp_path / "stderr"
    context = multiprocessing.get_context("spawn")
    pids = context.Queue()
    process = context.Process(target=_backend, args=(pids, backend, stderr_path))
    process.start()
    try:
        worker_pid = pids.get(timeout=30.0)
        time.sleep(0.3)  # current flowing
        assert not _gone(worker_pid)
        killed = time.monotonic()
        os.kill(process.pid, signal.SIGKILL)
        wait_for(lambda: _gone(worker_pid), timeout_s=15.0, what="the worker to exit")
    finally:
        process.kill()
        process.join(5.0)
    report = zeroed_report(stderr_path)
    assert report is not None, stderr_path.read_text()
    zeroed_at, line = report
    assert f"{backend}: commanded current 0 A" in line
    if backend == "das1600-emulated":
        assert "D/A codes [0, 0]" in line
    assert 0.0 < (zeroed_at - killed) * 1e3 < ZEROED_WITHIN_MS, line  # <= 100 ms: bench stall


def test_a_stopped_worker_leaves_no_semaphore_behind():
    """Its queues' semaphores are unlinked at stop, not left to exit handlers that a
    signal-terminated server never runs (the resource tracker's "leaked semaphore").
    Only this worker's are counted: other processes on the machine make and unlink theirs
    at any time (counting all of /dev/shm failed whenever another test run made one)."""

    def semaphores():
        return {p.name for p in Path("/dev/shm").glob("sem.*")}

    with HardwareWorker(config()) as worker:
        wait_for(lambda: worker.write_index > 0, what="samples")
        ours = {
            "sem." + lock._semlock.name.lstrip("/")
            for queue in (worker._commands, worker._events)
            for lock in (queue._rlock, queue._wlock, queue._sem)
            if lock is not None
        }
        assert ours and ours <= semaphores()  # the command and event queues'
    # The command queue's feeder thread lets go of its two within moments of the stop.
    wait_for(lambda: not ours & semaphores(), timeout_s=5.0, what="the semaphores unlinked")


def test_a_run_with_its_own_controller_then_home_through_the_worker_process():
    """The status follows the loop's truth: the run's controller while it runs, the live one
    (with its gains) after its hold; a gain change then builds on that one; Home homes and
    is refused while a run is active."""
    with HardwareWorker(config()) as worker:
        worker.command(SelectController("pd", PD_GAINS))
        own = SelectController("pid", {"kp": 4.0, "kd": 1.5, "ki": 1.0})
        run_id = worker.start_run(Reference("step", 30.0), duration_s=1.0, controller=own)
        wait_for(lambda: worker.status()["controller"] == "pid", what="the run's controller")
        during = worker.status()
        worker.wait_for_run(run_id, timeout_s=15.0)
        wait_for(lambda: worker.status()["controller"] == "pd", what="the live controller back")
        after = worker.status()
        worker.command(UpdateGains({"kd": 1.0}))
        wait_for(lambda: worker.status()["gains"] == {"kp": 2.9, "kd": 1.0}, what="the new kd")
        homed = worker.home()
        busy = worker.start_run(Reference("step", 10.0))
        wait_for(lambda: worker.status()["active_run"] == busy, what="the second run")
        refused = worker.home()
        worker.stop_run()
    assert during["gains"] == own.gains and during["active_run"] == run_id
    assert after["gains"] == PD_GAINS and not after["holding"] and not after["enabled"]
    assert homed["event"] == "homed" and abs(homed["angle_deg"]) <= 0.5, homed
    assert refused["event"] == "home_failed"
    assert refused["reason"].startswith(f"run {busy} is active")
