"""The simulator at N x real time or as fast as the CPU allows ("max"): simulated time is
exact (t = tick * period, nothing skipped), a run at `max` stores the same samples as one
in real time (bit for bit without sensor noise: the noise is drawn per tick since the
worker started, and a run's first tick depends on when its command arrived), the loop
never writes over samples the backend has not consumed, a host stall is a timing event
and never a trip; bad speeds and a speed on the DAS-1600 backends are refused."""

import contextlib
import dataclasses
import os
import signal
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_faults_process import wait_for
from test_worker_core import PERIOD_NS, FakeClock, Loop

from backend.app.settings import Settings
from backend.simulation.reference import Reference
from backend.worker import Enable, HardwareWorker, SelectController, StartRun, WorkerConfig
from backend.worker.config import sim_speed
from backend.worker.ring import FIELD, FLAG_OVERRUN, SampleRing
from backend.worker.timing import run_loop
from hardware.daq import DaqConfig, SimConfig
from hardware.daq.sim import sim_plant_options
from hardware.sensors import SensorCalibration

PD = SelectController("pd", {"kp": 2.9, "kd": 1.4})
START_TIMEOUT_S = 120.0
"""A worker's start (a spawn and its imports) on a loaded 2-core machine: a deadline for the
process's "ready", not a pause."""
COMPARED = ("reference", "angle", "speed", "base_strain", "second_strain", "effort")
"""The deterministic columns of a tick (not its lateness or compute time, nor its t, which
counts from the worker's start; its flags but for the overrun)."""


def quiet_config(speed, payload_g, **fields):
    """The simulator without sensor noise (the loop is deterministic) at `speed`."""
    options = sim_plant_options(SimConfig(payload_g=payload_g), SensorCalibration())
    sim = SimConfig(payload_g=payload_g, plant_options=dataclasses.replace(options, noise=False))
    return WorkerConfig(sim_speed=speed, realtime=False, daq=DaqConfig(sim=sim), **fields)


@contextlib.contextmanager
def started(config, poll_s=0.02):
    worker = HardwareWorker(config, poll_s=poll_s)
    worker.start(START_TIMEOUT_S)
    try:
        yield worker
    finally:
        worker.stop()


def one_run(config, reference, duration_s, poll_s=0.02):
    """A fresh worker's first run; (its record, the wall time it took, the final status)."""
    with started(config, poll_s) as worker:
        worker.command(PD)
        began = time.monotonic()
        run_id = worker.start_run(reference, duration_s=duration_s)
        record = worker.wait_for_run(run_id, timeout_s=60.0)
        return record, time.monotonic() - began, worker.status()


def assert_complete(record, period_s):
    """Every tick of the run, in order, its t the simulated one."""
    ticks = record.samples[:, FIELD["tick"]]
    assert record.lost == 0 and np.all(np.diff(ticks) == 1)
    assert np.array_equal(record.samples[:, FIELD["t"]], ticks * period_s)


def test_a_run_at_max_stores_what_real_time_stores_bit_for_bit():
    """150 g, a square wave: a step out and one back (its switch between two ticks)."""
    reference, duration_s = Reference("square", -40.0, period_s=0.5), 0.6
    # In real time a loaded host's stall would trip the run (as on the rig): the watchdog
    # is generous here, what is compared is the samples.
    real_config = quiet_config(1, 150, watchdog_s=5.0)
    real, real_s, real_status = one_run(real_config, reference, duration_s)
    fast, fast_s, fast_status = one_run(quiet_config("max", 150), reference, duration_s)
    assert real.status == fast.status == "completed"
    assert len(real.samples) == len(fast.samples) == round(duration_s / 0.003) + 1
    for name in COMPARED:
        assert np.array_equal(real.samples[:, FIELD[name]], fast.samples[:, FIELD[name]]), name
    flags = [
        record.samples[:, FIELD["flags"]].astype(int) & ~FLAG_OVERRUN for record in (real, fast)
    ]
    assert np.array_equal(*flags)
    assert_complete(fast, 0.003)
    assert real_status["speed"] == 1 and fast_status["speed"] == "max"
    assert fast_s < real_s  # 0.6 s of rig time against a few ms of ticks (and a start)


def test_at_n_times_real_time_a_tick_takes_a_period_over_n_of_wall_time():
    """At 20x, 3 s of rig time take at least 0.15 s of wall time (the pacing), the run is
    whole and its t the simulated one (no deadline skipped)."""
    record, wall_s, status = one_run(quiet_config(20, 150), Reference("step", 20.0), 3.0)
    assert record.status == "completed" and len(record.samples) == 1001
    assert wall_s >= 0.95 * 3.0 / 20
    assert_complete(record, 0.003)
    assert status["speed"] == 20 and status["timing"]["mean_period_ms"] == pytest.approx(3.0)


def test_a_slow_consumer_makes_the_loop_wait_and_loses_nothing():
    """A ring of 512 samples drained every 0.25 s, a run of 2001 ticks at max: the loop
    waits for the backend (timing events), never writes over what it has not read."""
    config = quiet_config("max", 0, ring_capacity=512)
    record, _, status = one_run(config, Reference("step", 30.0), 6.0, poll_s=0.25)
    assert record.status == "completed" and len(record.samples) == 2001
    assert_complete(record, 0.003)
    assert status["timing_events"] >= 1 and status["last_stall"]["outcome"] == "waited"
    assert not status["estop"] and status["worker_restarts"] == 0


def test_a_host_stall_at_max_is_a_timing_event_not_a_trip():
    """The worker SIGSTOPped for several watchdogs while it drives the motor: recorded,
    not killed; the run goes on and stores every tick (at speed 1 the same stall trips:
    tests/test_worker_stall.py)."""
    config = WorkerConfig(sim_speed="max", realtime=False, watchdog_s=0.05)
    with started(config) as worker:
        worker.command(PD)
        worker.command(Enable())
        run_id = worker.start_run(Reference("step", 20.0))
        wait_for(lambda: worker.run(run_id) is not None, what="the run")
        pid = worker.pid
        os.kill(pid, signal.SIGSTOP)
        try:
            stalled = wait_for(
                lambda: (
                    (s := worker.status())["last_stall"]
                    and s["last_stall"]["no_tick_ms"] > 4 * 50
                    and s
                ),
                what="the stall seen",
            )
        finally:
            os.kill(pid, signal.SIGCONT)
        index = worker.write_index
        wait_for(lambda: worker.write_index > index + 100, what="ticks after the stall")
        worker.stop_run()
        record = worker.wait_for_run(run_id, timeout_s=30.0)
        after = worker.status()
    assert stalled["last_stall"]["driven"] and stalled["last_stall"]["outcome"] == "waited"
    assert not stalled["estop"] and stalled["timing_events"] >= 1
    assert record.status == "stopped" and after["pid"] == pid
    assert after["worker_death"] is None and after["worker_restarts"] == 0
    assert not after["estop"] and after["last_stall"]["outcome"] == "waited"
    assert_complete(record, 0.003)


BAD_SPEEDS = ["fast", 0, -2, 0.5, True, False, "0.99", float("nan"), float("inf"), None, [2]]


@pytest.mark.parametrize("bad", BAD_SPEEDS)
def test_a_bad_speed_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match="the simulator speed must be 1"):
        WorkerConfig(sim_speed=bad)
    with pytest.raises(ValueError, match="FLEXLAB_SIM_SPEED / --sim-speed"):
        Settings(sim_speed=bad)


@settings(max_examples=60, deadline=None)
@given(st.one_of(st.floats(min_value=1.0, max_value=1e6), st.integers(1, 10**6)))
def test_every_number_from_one_up_is_a_speed_as_a_number_or_text(speed):
    assert sim_speed(speed) == speed == sim_speed(repr(speed))
    assert WorkerConfig(sim_speed=speed).tick_wall_ns == round(3_000_000 / speed)


@pytest.mark.parametrize("backend", ["das1600-emulated", "das1600"])
@pytest.mark.parametrize("speed", [20, "max"])
def test_the_das1600_backends_run_in_real_time_only(backend, speed):
    with pytest.raises(ValueError, match=f"the {backend} backend runs in real time only"):
        WorkerConfig(backend=backend, sim_speed=speed)
    with pytest.raises(ValueError, match=f"the {backend} hardware runs in real time only"):
        Settings(hardware=backend, sim_speed=speed)
    assert WorkerConfig(backend=backend, sim_speed="1").sim_speed == 1


def loop_run(loop, ticks, tick_wall_ns, consume_at=None):
    """`ticks` ticks of the in-process loop (test_worker_core's) at `tick_wall_ns` (None:
    real time); with `consume_at`, the backend takes the samples only once that many wait
    (and says so in the ring's consumed index)."""

    def should_stop():
        if consume_at is not None and loop.ring.backlog() >= consume_at:
            loop.collect()
            loop.ring.consume(loop.ring.write_index)
        return loop.core.tick >= ticks

    run_loop(loop.core, loop.clock, PERIOD_NS, should_stop, tick_wall_ns)
    loop.collect()


@settings(max_examples=15, deadline=None)
@given(
    stalls=st.dictionaries(st.integers(1, 150), st.integers(40_000_000, 3_000_000_000), max_size=3),
    speed=st.one_of(st.integers(2, 1000), st.just("max")),
)
def test_a_host_stall_costs_a_faster_loop_no_tick_and_no_trip(stalls, speed):
    """Wall-clock stalls of 40 ms to 3 s (the host, not the loop) in a run of 201 ticks: at
    N x or "max" every tick is there at t = tick * period and the run completes; in real
    time the first stall trips the loop's watchdog (as on the rig) and ends the run."""
    config = WorkerConfig(sim_speed=speed)
    for tick_wall_ns, completes in ((config.tick_wall_ns, True), (None, not stalls)):
        loop = Loop(clock=FakeClock(delays_ns=stalls))
        try:
            loop.send(PD, StartRun(1, Reference("step", 20.0), 0.6))
            loop_run(loop, 205, tick_wall_ns)
            record = loop.recorder.runs[1]
        finally:
            loop.close()
        assert (record.status == "completed") == completes, record.reason
        if completes:
            assert len(record.samples) == 201 and not loop.core.estopped
            assert_complete(record, 0.003)
        else:
            assert "watchdog: no tick completed" in record.reason


@pytest.mark.parametrize("speed", [20, "max"])
def test_the_loop_waits_for_the_backend_rather_than_overwrite_a_sample(speed):
    """A ring of 64 samples, a backend that reads only when 62 wait: 600 ticks, every one
    read, none overwritten (the loop waited each time)."""
    loop = Loop(clock=FakeClock(), sim_speed=speed)
    loop.config = dataclasses.replace(loop.config, ring_capacity=64)
    loop.ring.close()
    loop.ring = loop.core.ring = SampleRing.create(64)
    try:
        loop.send(PD, StartRun(1, Reference("step", 20.0), 1.5))
        loop_run(loop, 600, loop.config.tick_wall_ns, consume_at=62)
        record = loop.recorder.runs[1]
        assert loop.ring.write_index == 600 and loop.ring.backlog() <= 62
    finally:
        loop.close()
    assert record.status == "completed" and len(record.samples) == 501
    assert_complete(record, 0.003)
