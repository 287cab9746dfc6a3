"""The 3 ms loop against a CPU-bound Python competitor: worker process vs thread in the parent.

Ticks per mode: `python -m bench loop --ticks N` (default 20 000, about a minute at 3 ms). The sim
backend runs PD on a step in both modes; the competitor is a Python thread in the parent
spinning on pure-Python arithmetic (it holds the GIL as a busy web server would). Targets:
lateness p99 <= 0.5 ms, no tick later than one period, mean period within 0.1 % of 3 ms.
"""

from __future__ import annotations

import threading
import time

from backend.simulation.reference import Reference
from backend.worker import (
    Enable,
    HardwareWorker,
    LoopCore,
    MonotonicClock,
    SampleRing,
    SelectController,
    SetReference,
    WorkerConfig,
    run_loop,
    timing_summary,
)
from hardware.daq import open_daq

TICKS = 20_000
COMMANDS = (SelectController("pd", {"kp": 2.9, "kd": 1.4}), SetReference(Reference("step", 30.0)))


class Competitor:
    """A CPU-bound Python thread in this process while the `with` block runs."""

    def __enter__(self) -> Competitor:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._burn, daemon=True)
        self._thread.start()
        return self

    def _burn(self) -> None:
        while not self._stop.is_set():
            sum(i * i for i in range(2000))

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._thread.join()


def _config(ticks: int) -> WorkerConfig:
    return WorkerConfig(backend="sim", ring_capacity=max(65536, 2 * ticks))


def in_process(ticks: int) -> dict:
    """The hardware worker process (real-time settings where permitted)."""
    with HardwareWorker(_config(ticks)) as worker:
        for command in (*COMMANDS, Enable()):
            worker.command(command)
        with Competitor():
            first = worker.write_index + 10
            deadline = time.monotonic() + ticks * 0.003 * 3 + 30.0
            while worker.write_index < first + ticks and time.monotonic() < deadline:
                time.sleep(0.2)
            batch = worker.read_samples(first)
        notices = worker.status()["notices"]
    figures = _figures(batch.data[:ticks])
    figures["realtime"] = "; ".join(notices)
    return figures


def in_thread(ticks: int) -> dict:
    """The same loop core as a plain thread of this process."""
    config = _config(ticks)
    ring = SampleRing.create(config.ring_capacity)
    with open_daq(config.backend, config.daq) as daq:
        core = LoopCore(config, daq, ring, lambda event: None)
        preparer = config.command_preparer()
        for command in (*COMMANDS, Enable()):
            core.submit(preparer.prepare(command))
        clock = MonotonicClock(round(config.spin_s * 1e9))
        with Competitor():
            loop = threading.Thread(
                target=run_loop,
                args=(core, clock, config.period_ns, lambda: core.tick >= ticks + 10),
            )
            loop.start()
            loop.join()
    figures = _figures(ring.read_since(10).data)
    ring.close()
    return figures


def _figures(samples) -> dict:
    summary = timing_summary(samples, 0.003)
    return {
        "ticks": summary["ticks"],
        "lateness_p50_ms": summary["lateness_p50_ms"],
        "lateness_p99_ms": summary["lateness_p99_ms"],
        "lateness_max_ms": summary["lateness_max_ms"],
        "ticks_later_than_one_period": summary["late_ticks"],
        "overruns": summary["overruns"],
        "mean_period_ms": summary["mean_period_ms"],
        "mean_period_error_pct": (summary["mean_period_ms"] / 3.0 - 1.0) * 100.0,
    }


def run(ticks: int = TICKS) -> dict:
    results = {}
    for mode, measure in (("process", in_process), ("thread", in_thread)):
        for key, value in measure(ticks).items():
            results[f"{mode}_{key}"] = value
    return results
