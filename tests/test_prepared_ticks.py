"""Nothing slow inside a tick, nothing heavy in the worker's process while its loop runs.

Structural, not timed: in a fresh process that did only the worker's start-up warm-up
(`warm_kernels`), a freshly prepared controller of every kind - as the worker gets it, built
by another preparer (the backend's) and sent through a pickle - runs its first ticks, moves
both ways included, without numba compiling or loading a kernel (numba's compiler-lock
event fires for both), without importing a module and allocating at most a few hundred
bytes a tick (tracemalloc). The same through the loop core on both backends: a scheduled
move as the first run after the start, a twin switch, a homing. Then the worker's threads'
scheduling, and that the worker takes the backend's builds instead of building again.

Run as a script, this file is the probe (`python tests/test_prepared_ticks.py`): it prints
one JSON line of findings.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from backend.control.scheduled import interpolated_rigid
from backend.control.twin import design_twin
from backend.simulation.reference import Reference
from backend.worker import HardwareWorker, SelectController, WorkerConfig
from backend.worker.commands import (
    CommandPreparer,
    Home,
    SetTwin,
    StartRun,
    UpdateGains,
)
from hardware.params import FRICTION, payload_model

PERIOD_S = 0.003
FIXED_160 = {f"model_{k}": getattr(interpolated_rigid(160.0), k) for k in ("b1", "a2", "a3")}
VARIANTS = (
    ("pd", {}),
    ("pid", {"ki": 1.5}),
    ("pidp", {}),
    ("lqr", {}),
    ("lqr", {"observer": "difference"}),
    ("lqr", {"observer": "kalman", "ki": 2.0}),
    ("vssmc", {}),
    ("lqg", {}),
    ("scheduled", {}),
    ("scheduled", {"move_current_a": 4, "shaper_hz": 6.5}),
    ("scheduled", FIXED_160),
    ("pd", {"shaper": "zvd", "dither_a": 0.1, "prefilter": ["angle", "speed"]}),
    ("pid", {"shaper": "ei", "shaper_payload": 380}),
)
STEPS = ((5, 30.0), (450, -70.0))
"""(tick, reference [deg]): a 30 deg step up, then 100 deg down."""
TICKS = 900
PEAK_BYTES = 4096
"""Largest tracemalloc peak of one tick: floats, numpy scalars, the plan's three durations
(a kernel loaded in the tick peaks at ~0.7 MB, a plan built of array expressions at 100 KB)."""


def shipped(prepared: object) -> object:
    """Through a pickle, as the command queue carries it to the worker."""
    return pickle.loads(pickle.dumps(prepared))


def kernel_loads() -> list[int]:
    """A counter (its one item) of numba's compiler-lock acquisitions from now on: a kernel
    loaded from its cache or compiled."""
    from numba.core import event

    count = [0]

    class Listener(event.Listener):
        def on_start(self, event) -> None:
            count[0] += 1

        def on_end(self, event) -> None:
            pass

    event.register("numba:compiler_lock", Listener())
    return count


def probe_controllers(compiles: list[int]) -> dict:
    """Per variant: kernel loads, new modules and the largest per-tick allocation peak of
    its first TICKS steps on the simulated plant."""
    from hardware.plant import Plant

    backend = CommandPreparer(PERIOD_S, 5.0, payload_model(0))
    worker = CommandPreparer(PERIOD_S, 5.0, payload_model(0))
    found = {}
    for name, gains in VARIANTS:
        command = SelectController(name, gains)
        prebuilt = shipped(backend.prepare(command))
        controller = worker.prepare(command, prebuilt).controller
        plant = Plant(payload_model(75), PERIOD_S, seed=1)
        sample = np.zeros(5)
        steps = dict(STEPS)
        modules, loads, peak = set(sys.modules), compiles[0], 0
        tracemalloc.start()
        for k in range(TICKS):
            if k in steps:
                sample[0] = math.radians(steps[k])
            sample[1:] = plant.measured
            tracemalloc.reset_peak()
            before = tracemalloc.get_traced_memory()[0]
            u = controller.step(sample)
            peak = max(peak, tracemalloc.get_traced_memory()[1] - before)
            plant.step(u)
        tracemalloc.stop()
        found[f"{name} {json.dumps(gains)}"] = {
            "kernel_loads": compiles[0] - loads,
            "new_modules": sorted(set(sys.modules) - modules),
            "peak_bytes": peak,
        }
    return found


def probe_core(compiles: list[int], backend_name: str) -> dict:
    """The loop core on `backend_name`: a twin switch, a homing and the scheduled move as
    the first run after the start, every command prepared by another preparer and shipped
    as the worker gets it; kernel loads and new modules over all ticks."""
    from backend.worker.core import LoopCore
    from backend.worker.ring import SampleRing
    from hardware.daq import create_daq

    config = WorkerConfig(backend=backend_name, realtime=False, ring_capacity=4096)
    daq = create_daq(backend_name, config.daq).open()
    ring = SampleRing.create(config.ring_capacity)
    core = LoopCore(config, daq, ring, lambda event: None)
    backend, worker = config.command_preparer(), config.command_preparer()
    twin = design_twin("thesis:75", payload_model(75), FRICTION, PERIOD_S)
    commands = {
        0: SelectController("pd", {"kp": 2.9, "kd": 1.4}),
        1: SetTwin(twin),
        2: Home(timeout_s=3.0),
        1200: StartRun(1, Reference("step", 30.0), 2.0, SelectController("scheduled")),
    }
    loads, modules = compiles[0], set(sys.modules)
    for k in range(2400):
        if k in commands:
            command = commands[k]
            core.sync(worker)
            core.submit(worker.prepare(command, shipped(backend.prepare(command))))
        core.cycle(k * PERIOD_S, 1e-5)
        core.publish(1e-4, False)
    found = {
        "kernel_loads": compiles[0] - loads,
        "new_modules": sorted(set(sys.modules) - modules),
        "estop": core.estop_reason,
    }
    core.shutdown("probe over")
    ring.close()
    return found


def probe() -> dict:
    """The findings, in a process that did only the worker's start-up."""
    from backend.worker.process import warm_kernels

    warm_kernels(PERIOD_S)
    compiles = kernel_loads()
    return {
        "controllers": probe_controllers(compiles),
        "core": {b: probe_core(compiles, b) for b in ("sim", "das1600-emulated")},
    }


@pytest.fixture(scope="module")
def findings() -> dict:
    result = subprocess.run(
        [sys.executable, __file__],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("variant", [f"{n} {json.dumps(g)}" for n, g in VARIANTS])
def test_a_prepared_controllers_first_ticks_load_no_kernel_import_and_allocate_nothing(
    findings, variant
):
    assert findings["controllers"][variant] == {
        "kernel_loads": 0,
        "new_modules": [],
        "peak_bytes": findings["controllers"][variant]["peak_bytes"],
    }
    assert findings["controllers"][variant]["peak_bytes"] <= PEAK_BYTES


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_the_first_move_after_a_start_loads_no_kernel_and_imports_nothing(findings, backend):
    assert findings["core"][backend] == {"kernel_loads": 0, "new_modules": [], "estop": None}


def test_the_worker_takes_the_backends_builds():
    """A change built in the backend is the one the loop gets (no second build); an
    UpdateGains the backend prepared on another live controller than the worker's is built
    again on the worker's (the loop's) view."""
    backend = CommandPreparer(PERIOD_S, 5.0)
    worker = CommandPreparer(PERIOD_S, 5.0)
    select = SelectController("scheduled", {"kp": 5.0})
    prebuilt = shipped(backend.prepare(select))
    assert worker.prepare(select, prebuilt).controller is prebuilt.controller
    backend.sync("pd", {"kp": 2.0})  # the backend's view lags: a run's end restored PD
    update = UpdateGains({"kd": 0.5})
    stale = backend.prepare(update)
    fresh = worker.prepare(update, stale)
    assert stale.base == ("pd", {"kp": 2.0})
    assert fresh.base == ("scheduled", {"kp": 5.0})
    assert fresh.controller is not stale.controller
    assert fresh.controller.gains.kp == 5.0 and fresh.controller.gains.kd == 0.5
    run = StartRun(3, controller=SelectController("lqr"), home_first=True)
    prebuilt_run = shipped(backend.prepare(run))
    prepared_run = worker.prepare(run, prebuilt_run)
    assert prepared_run.change.controller is prebuilt_run.change.controller
    assert prepared_run.home is prebuilt_run.home


def _threads(pid: int) -> list[tuple[int, int, int]]:
    """(tid, policy, priority) of each thread of process `pid`."""
    tids = sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))
    return [(t, os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in tids]


def _cpu_s(pid: int, tid: int) -> float:
    """User + system CPU time [s] of thread `tid` of process `pid` (clock ticks)."""
    stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
    fields = stat.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _started(config: WorkerConfig) -> HardwareWorker:
    worker = HardwareWorker(config)
    worker.start(timeout_s=120.0)  # a loaded machine's spawn and imports
    return worker


def _confirmed(worker: HardwareWorker, name: str) -> None:
    deadline = time.monotonic() + 60.0
    while worker.status()["controller"] != name and time.monotonic() < deadline:
        time.sleep(0.05)
    assert worker.status()["controller"] == name


@pytest.fixture(scope="module")
def realtime_worker():
    worker = _started(WorkerConfig(ring_capacity=4096))
    yield worker
    worker.stop()


def test_the_workers_other_threads_run_real_time_below_the_loop(realtime_worker):
    """Real-time (here, as root, permitted): the loop at its priority, the main thread
    that prepares commands and the events' feeder at 1, above every normal process, so the
    host cannot preempt them while they hold the interpreter lock the loop waits for."""
    realtime_worker.command(SelectController("pd"))  # the events' feeder thread runs
    _confirmed(realtime_worker, "pd")
    pid = realtime_worker.pid
    threads = _threads(pid)
    fifo = [(t, p) for t, policy, p in threads if policy == os.SCHED_FIFO]
    assert (pid, 1) in fifo, threads
    assert [p for _, p in fifo].count(realtime_worker.config.fifo_priority) == 1, threads
    assert len([p for _, p in fifo if p == 1]) >= 2, threads  # main and the feeder


def test_without_real_time_no_worker_thread_is():
    worker = _started(WorkerConfig(realtime=False, ring_capacity=4096))
    try:
        worker.command(SelectController("pd"))
        _confirmed(worker, "pd")
        threads = _threads(worker.pid)
    finally:
        worker.stop()
    assert [t for t in threads if t[1] == os.SCHED_FIFO] == []


def test_a_controller_change_is_not_built_in_the_workers_process(realtime_worker):
    """The scheduled controller's build (77 discretisations, its kernels warmed: a few
    hundred ms of CPU in a fresh process) runs in the backend: the worker's main thread
    only loads what was built (CPU time, not wall time: the host's load does not count)."""
    pid = realtime_worker.pid
    before = _cpu_s(pid, pid)
    realtime_worker.command(SelectController("scheduled", {"kp": 5.5}))
    _confirmed(realtime_worker, "scheduled")
    realtime_worker.command(SelectController("lqg"))
    _confirmed(realtime_worker, "lqg")
    assert _cpu_s(pid, pid) - before <= 0.05


if __name__ == "__main__":
    print(json.dumps(probe()))
