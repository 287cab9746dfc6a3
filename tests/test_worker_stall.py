"""The backend's stall watch on real worker processes: the worker SIGSTOPped (a tick that
never completes) while it drives the motor is killed and replaced, the outputs zeroed by
the backend, the E-stop latched with `worker stalled: no tick for N ms`, the run aborted
with its data; a stall while nothing is driven is reported, not tripped.

A stopped worker's DAQ (the emulated card's registers too) lives in that process and
cannot be read: as in the SIGKILL tests, the backend's safe path is given a DAQ of this
process that holds a mid-run output (`held_outputs`), and zeroing is read back from it
(the simulator's commanded current, the card's D/A codes).

The time from the SIGSTOP to zero is written to test-output/fault-figures-process.json;
the assertions' bounds are generous for a loaded machine (bench: `python -m bench stall`).
"""

import os
import re
import signal
import time

import httpx
import pytest
from test_access import AUTH, served_app
from test_faults_process import (  # noqa: F401 (figures: the fixture)
    FIGURES,
    LONG_RUN,
    figures,
    held_outputs,
    start_long_run,
    stored_samples,
    wait_for,
)

from backend.simulation.reference import Reference
from backend.worker import Enable, HardwareWorker, SelectController, WorkerConfig
from backend.worker.ring import FIELD, FLAG_ENABLED

WATCHDOG_S = 0.1
PD = SelectController("pd", {"kp": 2.9, "kd": 1.4})
STALLED = re.compile(r"worker stalled: no tick for (\d+) ms")


def stall_worker(backend):
    safe_daq, zero = held_outputs(backend)
    config = WorkerConfig(backend=backend, realtime=False, watchdog_s=WATCHDOG_S)
    return HardwareWorker(config, safe_daq=safe_daq), zero


def newest(worker, field):
    return worker.read_samples(worker.write_index - 1).data[-1, FIELD[field]]


def stop_and_wait_for_the_restart(worker, zero):
    """SIGSTOP the driving worker: (ms to zero output, status once a new worker ticks)."""
    wait_for(lambda: int(newest(worker, "flags")) & FLAG_ENABLED, what="a driving tick")
    assert not zero()
    pid = worker.pid
    stopped = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        wait_for(zero, timeout_s=10.0, what="zero output", every_s=0.0005)
        zeroed_ms = (time.monotonic() - stopped) * 1e3
        index = worker.write_index
        wait_for(
            lambda: worker.status()["alive"] and worker.write_index > index + 1,
            timeout_s=30.0,
            what="a new worker's samples",
        )
    finally:
        if worker.pid == pid:  # not killed: let it go on
            os.kill(pid, signal.SIGCONT)
    status = worker.status()
    assert status["pid"] != pid and status["worker_restarts"] == 1
    return zeroed_ms, status


def status_of(client):
    return client.get("/api/status").json()


def assert_stall_reported(status):
    """The stall's reason in the status: the death's, and the restart's latched E-stop."""
    death = status["worker_death"]
    gap_ms = int(STALLED.match(death["reason"]).group(1))
    assert gap_ms >= WATCHDOG_S * 1e3  # the measured gap: the watchdog past a deadline
    assert death["exit_code"] == -signal.SIGKILL and death["outputs_zeroed_by_backend"]
    assert status["estop"] and status["estop_reason"] == f"worker restarted after {death['reason']}"
    assert status["last_stall"]["driven"] and status["last_stall"]["outcome"] == "killed"
    return death["reason"]


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_a_worker_stopped_mid_run_is_killed_zeroed_and_replaced_latched(backend):
    worker, zero = stall_worker(backend)
    worker.start()
    try:
        worker.command(PD)
        run_id = worker.start_run(Reference("step", 30.0))
        wait_for(lambda: worker.run(run_id) is not None, what="the run")
        zeroed_ms, status = stop_and_wait_for_the_restart(worker, zero)
        record = worker.wait_for_run(run_id, timeout_s=10.0)
        published = worker.read_samples(0).column("run_id")
    finally:
        worker.stop()
    reason = assert_stall_reported(status)
    assert record.status == "aborted" and record.reason == reason
    assert len(record.samples) == (published == run_id).sum() > 0 and record.lost == 0
    FIGURES[f"worker SIGSTOP mid-run ({backend}): outputs zeroed by the backend"] = {
        "watchdog_ms": WATCHDOG_S * 1e3,
        "time_to_zero_current_ms": round(zeroed_ms, 1),
    }
    assert zeroed_ms < 1000.0  # typically the watchdog + a few ms


@pytest.mark.parametrize("drive", ["enabled", "hold"])
def test_a_stall_trips_whatever_drives_the_motor(drive):
    """Not only a run: the operator's Enable, a run's end hold."""
    worker, zero = stall_worker("sim")
    worker.start()
    try:
        worker.command(PD)
        if drive == "enabled":
            worker.command(Enable())
            wait_for(lambda: worker.status()["enabled"], what="enabled")
        else:  # a short run of a long step: the arm still moves when it ends
            worker.start_run(Reference("step", 90.0), duration_s=0.05)
            wait_for(lambda: worker.status()["holding"], what="the hold")
        _, status = stop_and_wait_for_the_restart(worker, zero)
    finally:
        worker.stop()
    assert_stall_reported(status)


def test_a_stall_while_nothing_is_driven_is_reported_not_tripped():
    worker, zero = stall_worker("sim")
    worker.start()
    try:
        worker.command(PD)  # selected, not enabled: zero current
        wait_for(lambda: worker.status()["controller"] == "pd", what="the controller")
        pid = worker.pid
        os.kill(pid, signal.SIGSTOP)
        try:
            stalled = wait_for(
                lambda: (s := worker.status()["last_stall"]) and s["outcome"] is None and s,
                what="the stall reported",
            )
            during = wait_for(  # it goes on growing, still no trip
                lambda: (
                    (s := worker.status())["last_stall"]["no_tick_ms"] > 3 * WATCHDOG_S * 1e3 and s
                ),
                what="a longer stall",
            )
        finally:
            os.kill(pid, signal.SIGCONT)
        index = worker.write_index
        resumed = wait_for(
            lambda: (s := worker.status()["last_stall"])["outcome"] == "resumed" and s,
            what="the ticks resumed",
        )
        wait_for(lambda: worker.write_index > index + 10, what="ticks after the stall")
        after = worker.status()
    finally:
        worker.stop()
    assert stalled["no_tick_ms"] >= WATCHDOG_S * 1e3 and not stalled["driven"]
    assert not during["estop"] and during["estop_reason"] is None and during["pid"] == pid
    assert resumed["no_tick_ms"] >= during["last_stall"]["no_tick_ms"] and not resumed["driven"]
    assert not after["estop"] and after["pid"] == pid and after["worker_death"] is None
    assert after["worker_restarts"] == 0 and not zero()  # the backend never touched the DAQ


def test_the_app_says_the_stall_in_its_status_and_stores_the_run_aborted(tmp_path):
    with (
        served_app(tmp_path, watchdog_ms=WATCHDOG_S * 1e3) as (base_url, app),
        httpx.Client(base_url=base_url, timeout=30.0) as client,
    ):
        run_id, _ = start_long_run(client)
        wait_for(lambda: stored_samples(client, run_id) > 0, what="a first flush")
        worker = app.state.lab.worker
        pid = worker.pid
        stopped = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        try:
            stalled = wait_for(
                lambda: STALLED.search((s := status_of(client))["estop_reason"] or "") and s,
                what="the stall in /api/status",
                every_s=0.005,
            )
            reported_ms = (time.monotonic() - stopped) * 1e3
            run = wait_for(
                lambda: (
                    (r := client.get(f"/api/runs/{run_id}").json())["status"] != "running" and r
                ),
                what="the run to be stored",
            )
            status = wait_for(
                lambda: (s := status_of(client))["worker_alive"] and s,
                what="the new worker",
            )
        finally:
            if worker.pid == pid:
                os.kill(pid, signal.SIGCONT)
        stored = stored_samples(client, run_id)
        record = worker.run(run_id)
        refused = client.post("/api/runs", json=LONG_RUN, headers=AUTH)
    assert not stalled["enabled"]  # zeroed before the death path ran
    reason = stalled["estop_reason"].removeprefix("worker restarted after ")
    assert run["status"] == "aborted" and run["reason"] == reason
    assert stored == len(record.samples) > 0 and record.lost == 0
    assert status["worker_death"]["reason"] == reason and worker.pid != pid
    assert status["estop"] and status["estop_reason"] == f"worker restarted after {reason}"
    assert status["last_stall"]["driven"] and status["last_stall"]["outcome"] == "killed"
    assert refused.status_code == 409 and reason in refused.json()["detail"]
    FIGURES["worker SIGSTOP mid-run (sim): app, the reason in /api/status"] = {
        "watchdog_ms": WATCHDOG_S * 1e3,
        "time_to_reason_ms": round(reported_ms, 1),
    }
