"""The supervisor restarts a dead hardware worker (SIGKILL), on real processes on the
simulator and the emulated DAS-1600: outputs zeroed by the backend as before, then a new
worker on the same ring within 5 s with the E-stop latched (`worker restarted after ...`),
the live controller selected again as it was (not a run's own, its gain changes kept);
more than 3 deaths in 60 s and it stops restarting.

The time from the SIGKILL to the new worker's first sample is written to
test-output/fault-figures-process.json (the fault tests' figures)."""

import os
import random
import signal
import time

import pytest
from test_faults_process import FIGURES, figures, held_outputs, wait_for  # noqa: F401 (fixture)
from test_worker_core import Loop
from test_worker_process import RESTARTED_WITHIN_MS

from backend.simulation.reference import Reference
from backend.worker import (
    Enable,
    HardwareWorker,
    ResetEStop,
    SelectController,
    StartRun,
    UpdateGains,
    WorkerConfig,
)
from backend.worker.ring import FIELD, FLAG_ESTOP
from backend.worker.supervisor import RESTART_TIMEOUT_S, RestartPolicy


def test_the_policy_allows_three_deaths_in_a_window_and_refuses_the_fourth():
    now = [0.0]
    policy = RestartPolicy(max_deaths=3, window_s=60.0, clock=lambda: now[0])
    for t in (0.0, 20.0, 40.0):
        now[0] = t
        assert policy.refusal() is None
    now[0] = 59.0
    assert "4 worker deaths within 60 s" in policy.refusal()


def test_the_policy_forgets_deaths_older_than_the_window():
    now = [0.0]
    policy = RestartPolicy(max_deaths=3, window_s=60.0, clock=lambda: now[0])
    for t in (0.0, 20.0, 40.0, 60.5):  # the first is 60.5 s old at the fourth
        now[0] = t
        assert policy.refusal() is None
    now[0] = 61.0
    assert policy.refusal() is not None  # 20, 40, 60.5, 61: four within 60 s


def worker_for(backend, policy=None, spare=False):
    safe_daq, zero = held_outputs(backend)
    config = WorkerConfig(
        backend=backend, realtime=False, watchdog_s=10.0, spare_worker=spare, spare_delay_s=0.0
    )
    worker = HardwareWorker(config, safe_daq=safe_daq, restart_policy=policy)
    return worker, zero


def kill_and_wait_for_restart(worker, restarts):
    """SIGKILL the worker; (ms to a new worker's first sample, the status then)."""
    old_pid, index = worker.pid, worker.write_index
    killed = time.monotonic()
    os.kill(old_pid, signal.SIGKILL)
    wait_for(
        lambda: (
            worker.status()["worker_restarts"] == restarts
            and worker.status()["alive"]
            and worker.write_index > index + 1
        ),
        timeout_s=RESTARTED_WITHIN_MS / 1e3,
        what="a new worker's samples",
        every_s=0.005,
    )
    return (time.monotonic() - killed) * 1e3, worker.status()


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_a_killed_worker_is_restarted_latched_and_a_run_works_after_a_reset(backend):
    """With the spare worker process the app keeps (FLEXLAB_WORKER_SPARE, on by default)."""
    worker, zero = worker_for(backend, spare=True)
    worker.start()
    try:
        wait_for(lambda: worker.spare_ready, what="the spare worker process")
        worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
        run_id = worker.start_run(Reference("step", 30.0))
        wait_for(lambda: worker.run(run_id) is not None, what="the run")
        old_pid = worker.pid
        restart_ms, status = kill_and_wait_for_restart(worker, 1)
        aborted = worker.wait_for_run(run_id, timeout_s=10.0)
        assert zero()  # the backend zeroed the held outputs before the restart
        wait_for(lambda: worker.status()["controller"] == "pd", what="the controller again")
        gains = worker.status()["gains"]
        refused = worker.start_run(Reference("step", 10.0), duration_s=0.3)
        wait_for(lambda: worker.status()["last_rejection"], what="the refusal")
        rejection = worker.status()["last_rejection"]
        worker.command(ResetEStop())
        wait_for(lambda: not worker.status()["estop"], what="the reset")
        after = worker.start_run(Reference("step", 10.0), duration_s=0.3)
        record = worker.wait_for_run(after, timeout_s=10.0)
    finally:
        worker.stop()
    assert aborted.status == "aborted" and "worker died" in aborted.reason
    assert status["pid"] != old_pid and status["estop"]
    assert status["estop_reason"] == (
        "worker restarted after hardware worker died (exit code -9, SIGKILL)"
    )
    assert status["worker_death"]["outputs_zeroed_by_backend"] is True
    assert "restarts_stopped" not in status["worker_death"]
    assert gains["kp"] == 2.9 and gains["kd"] == 1.4
    assert rejection["run_id"] == refused and "E-stop latched" in rejection["reason"]
    assert record.status == "completed" and len(record.samples) > 0 and record.lost == 0
    FIGURES[f"worker SIGKILL ({backend}): new worker's first sample (spare)"] = {
        "restart_ms": round(restart_ms, 1)
    }
    assert restart_ms < RESTARTED_WITHIN_MS  # a restart, not a hang (figure: bench stall)


def live(worker, name, gains):
    """The worker's status once its controller is `name` with exactly `gains`."""
    return wait_for(
        lambda: (s := worker.status())["controller"] == name and s["gains"] == gains and s,
        what=f"{name} {gains}",
    )


@pytest.mark.parametrize(("backend", "seed"), [("sim", 1), ("das1600-emulated", 2)])
def test_a_restart_restores_the_live_controller_as_it_was_not_a_runs_own(backend, seed):
    """The live LQR with its K given outright, its gains changed (a retune, a structural
    change: rebuilt), then a run with its own PD whose gains change during it: killed in
    the run, the new worker runs the live LQR with every change and that K."""
    rng = random.Random(seed)
    worker, _ = worker_for(backend)
    worker.start()
    try:
        worker.command(SelectController("lqr", {}))
        designed = live(worker, "lqr", {})["K"]
        lqr = {"K": [k * rng.uniform(0.9, 1.1) for k in designed], "observer": "difference"}
        worker.command(SelectController("lqr", lqr))
        lqr = {**lqr, "ki": rng.uniform(0.05, 0.3)}
        worker.command(UpdateGains({"ki": lqr["ki"]}))  # a retune
        lqr = {**lqr, "observer": "model", "e_window_rad": rng.uniform(0.02, 0.1)}
        worker.command(UpdateGains({"observer": "model", "e_window_rad": lqr["e_window_rad"]}))
        before = live(worker, "lqr", lqr)
        own = SelectController("pd", {"kp": rng.uniform(2.0, 3.5), "kd": rng.uniform(1.0, 1.8)})
        run_id = worker.start_run(Reference("step", rng.choice([-20.0, 20.0])), controller=own)
        live(worker, "pd", own.gains)
        wait_for(lambda: worker.status()["active_run"] == run_id, what="the run")
        changed = {**own.gains, "kd": own.gains["kd"] + 0.1}
        worker.command(UpdateGains({"kd": changed["kd"]}))  # the run's, not the live one's
        live(worker, "pd", changed)
        os.kill(worker.pid, signal.SIGKILL)
        wait_for(
            lambda: (s := worker.status())["worker_restarts"] == 1 and s["alive"],
            timeout_s=RESTART_TIMEOUT_S,
            what="a new worker",
        )
        after = live(worker, "lqr", lqr)
    finally:
        worker.stop()
    assert worker.run(run_id).status == "aborted"
    assert before["K"] == pytest.approx(lqr["K"]) and before["K"] != designed
    assert after["K"] == pytest.approx(before["K"])


def test_the_controller_events_say_which_controller_is_the_live_one():
    """The supervisor takes every "controller" event but a run's own (`run_own`) as the
    controller a restart selects again: a live selection and its gain changes, also during
    a run that drives it, and the one a run's end restores; not a run's own or its changes."""
    loop = Loop("sim", run_hold_s=0.03)
    own = SelectController("pd", {"kp": 2.9, "kd": 1.4})
    try:
        loop.send(SelectController("pd", {"kp": 2.7, "kd": 1.3}), UpdateGains({"kd": 1.2}))
        loop.run(2)
        loop.send(StartRun(1, Reference("step", 10.0), duration_s=0.03, controller=own))
        loop.run(2)
        loop.send(UpdateGains({"kp": 3.0}))
        loop.run(30)  # the run, its hold
        restored = loop.events[-1]
        loop.preparer.sync(restored["name"], restored["gains"])  # as the supervisor does
        loop.send(StartRun(2, Reference("step", 10.0), duration_s=0.03))
        loop.run(2)
        loop.send(UpdateGains({"kp": 2.6}))
        loop.run(2)
    finally:
        loop.close()
    changes = [(e["gains"], e["run_own"]) for e in loop.events if e["event"] == "controller"]
    assert changes == [
        ({"kp": 2.7, "kd": 1.3}, False),
        ({"kp": 2.7, "kd": 1.2}, False),
        ({"kp": 2.9, "kd": 1.4}, True),
        ({"kp": 3.0, "kd": 1.4}, True),
        ({"kp": 2.7, "kd": 1.2}, False),  # restored at the run's end
        ({"kp": 2.6, "kd": 1.2}, False),  # a change of the live one during a run on it
    ]


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_four_deaths_within_the_window_stop_the_restarts_and_the_status_says_why(backend):
    """Without a spare: each restart spawns (the cold path, timed for the figures)."""
    now = [100.0]  # frozen: the four deaths fall within the 60 s window
    worker, _ = worker_for(backend, RestartPolicy(clock=lambda: now[0]))
    worker.start()
    try:
        cold_ms = [kill_and_wait_for_restart(worker, n)[0] for n in (1, 2, 3)]
        os.kill(worker.pid, signal.SIGKILL)
        death = wait_for(
            lambda: (worker.status()["worker_death"] or {}).get("restarts_stopped"),
            timeout_s=10.0,
            what="the refusal",
        )
        status = worker.status()
    finally:
        worker.stop()
    FIGURES[f"worker SIGKILL ({backend}): new worker's first sample (no spare, spawned)"] = {
        "restart_ms": [round(ms, 1) for ms in cold_ms]
    }
    assert death.startswith("4 worker deaths within 60 s")
    assert not status["alive"] and status["worker_restarts"] == 3


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_a_loop_configured_with_a_start_estop_reason_starts_latched(backend):
    """The core the restarted worker runs (`WorkerConfig.start_estop_reason`), tick by tick."""
    loop = Loop(backend, start_estop_reason="worker restarted after a test")
    try:
        loop.send(SelectController("pd", {"kp": 2.9, "kd": 1.4}), Enable())
        samples = loop.run(5)
        loop.send(ResetEStop(), Enable())
        after = loop.run(5)
    finally:
        loop.close()
    estop = loop.events[0]
    assert estop == {"event": "estop", "tick": 0, "reason": "worker restarted after a test"}
    assert (samples[:, FIELD["flags"]].astype(int) & FLAG_ESTOP).all()
    assert (samples[:, FIELD["effort"]] == 0.0).all()
    rejected = [e for e in loop.events if e["event"] == "rejected"]
    assert len(rejected) == 1 and "E-stop latched (worker restarted" in rejected[0]["reason"]
    assert not (after[-1:, FIELD["flags"]].astype(int) & FLAG_ESTOP).any()
