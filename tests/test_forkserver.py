"""Workers start as forks of the workers' forkserver: the real-time settings still apply in
the fork (what its notices say is what the kernel holds), and the chain stays sound both
ways - the forkserver dying alone leaves the worker driving and the next start works (a
new forkserver), the backend dying zeroes the worker (test_worker_process,
test_faults_process: through the forkserver, the default)."""

from __future__ import annotations

import os
import re
import signal
from pathlib import Path

from test_worker_process import config, wait_for

from backend.worker import HardwareWorker
from backend.worker.forkserver import start_forkserver


def forkserver_pid() -> int:
    """The pid of this process's workers' forkserver (started if it is not)."""
    start_forkserver()
    import multiprocessing.forkserver

    return multiprocessing.forkserver._forkserver._forkserver_pid


def parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def tasks(pid: int) -> list[int]:
    return [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]


def test_a_forked_worker_holds_the_real_time_settings_its_notices_report():
    """Where permitted (SCHED_FIFO, pinning, mlockall) a thread of the fork runs FIFO at the
    loop's priority pinned to the CPU named, and its memory is locked; where refused, the
    notice says so and no thread runs FIFO at that priority."""
    with HardwareWorker(config(realtime=True)) as worker:
        wait_for(lambda: worker.write_index > 0, what="samples")
        pid, notices = worker.pid, worker.status()["notices"]
        assert parent_of(pid) == forkserver_pid() != os.getpid()
        loop_priority = worker.config.fifo_priority
        fifo = [
            tid
            for tid in tasks(pid)
            if os.sched_getscheduler(tid) == os.SCHED_FIFO
            and os.sched_getparam(tid).sched_priority == loop_priority
        ]
        locked_kb = int(re.search(r"VmLck:\s+(\d+)", Path(f"/proc/{pid}/status").read_text())[1])
        affinities = [os.sched_getaffinity(tid) for tid in fifo]
    if f"SCHED_FIFO priority {loop_priority}" in notices:
        assert len(fifo) == 1  # the loop thread
    else:
        assert fifo == []
    pinned = [n for n in notices if n.startswith("loop thread pinned to CPU")]
    if pinned and fifo:
        assert affinities == [{int(pinned[0].split()[5])}]
    assert (locked_kb > 0) == ("memory locked (mlockall)" in notices), (locked_kb, notices)


def test_the_forkserver_dying_alone_leaves_the_worker_running_and_the_next_starts():
    with HardwareWorker(config()) as worker:
        wait_for(lambda: worker.write_index > 0, what="samples")
        server = forkserver_pid()
        os.kill(server, signal.SIGKILL)
        wait_for(lambda: not Path(f"/proc/{server}").exists() or _zombie(server), what="exit")
        index = worker.write_index
        wait_for(lambda: worker.write_index > index + 100, what="the loop to go on")
        assert worker.status()["alive"] and worker.status()["worker_death"] is None
        with HardwareWorker(config()) as second:
            wait_for(lambda: second.write_index > 0, what="the next worker's samples")
            assert parent_of(second.pid) == forkserver_pid() != server


def _zombie(pid: int) -> bool:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
