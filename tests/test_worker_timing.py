"""The loop's clock and real-time settings: the sleep-then-spin wait keeps the busy part
bounded, and every real-time setting the system refuses becomes a notice, not an error."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from backend.worker import WorkerConfig
from backend.worker.config import MAX_SPIN_S
from backend.worker.timing import MonotonicClock

ROOT = Path(__file__).resolve().parents[1]


def test_the_wait_sleeps_and_spins_only_its_last_part():
    """A 30 ms wait with a 0.5 ms spin: it returns at or after the deadline, and the
    thread's CPU time is a small part of the wall time (a pure spin would use all of it;
    ratio measured in this run, not an absolute time)."""
    clock = MonotonicClock(spin_ns=500_000)
    waits = []
    for _ in range(5):
        deadline = clock.now_ns() + 30_000_000
        cpu_before, wall_before = time.thread_time_ns(), time.monotonic_ns()
        clock.wait_until(deadline)
        assert time.monotonic_ns() >= deadline
        waits.append((time.thread_time_ns() - cpu_before, time.monotonic_ns() - wall_before))
    cpu, wall = (sum(column) for column in zip(*waits, strict=True))
    assert cpu < 0.25 * wall, (cpu, wall)


@pytest.mark.parametrize("spin_s", [MAX_SPIN_S * 1.01, 0.002, -1e-6])
def test_a_spin_beyond_a_millisecond_is_refused(spin_s):
    with pytest.raises(ValueError, match="spin_s must be in"):
        WorkerConfig(spin_s=spin_s)


def test_refused_realtime_settings_are_notices_and_the_loop_goes_on():
    """In a child process (the settings apply to the calling thread and the whole process's
    memory): an impossible priority and a CPU that does not exist are refused by the system;
    each becomes a notice saying why."""
    code = (
        "import json; from backend.worker import WorkerConfig;"
        "from backend.worker.timing import apply_realtime;"
        "print(json.dumps(apply_realtime(WorkerConfig(fifo_priority=1000, cpu=4095))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout
    notices = json.loads(out.splitlines()[-1])
    assert notices[0].startswith("SCHED_FIFO not permitted, normal scheduling:")
    assert notices[1].startswith("CPU affinity 4095 not permitted:")
    assert len(notices) == 3  # the memory lock: applied or refused, said either way
