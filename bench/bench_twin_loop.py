"""The 3 ms loop with and without the digital twin beside it: lateness and compute time.

The hardware worker process on the sim backend runs PD on a 30 deg square wave (its moves
both ways) for `ticks` ticks per mode (`python -m bench twin_loop --ticks N`, default
20 000: a minute at 3 ms), first without a twin, then with the twin of the thesis's 0 g
model (`SetTwin`), a CPU-bound Python thread in the parent as in the loop benchmark. The
twin steps inside the tick after the write, so its cost is in `compute_s`. Target: lateness
p99 <= 0.5 ms with the twin. The `_no_rt` modes repeat both without the
real-time settings (normal scheduling, no pinning: as the tests run the app).
"""

from __future__ import annotations

import time

import numpy as np

from backend.app.plant_models import thesis_models
from backend.control.twin import design_twin
from backend.simulation.reference import Reference
from backend.worker import (
    Enable,
    HardwareWorker,
    SelectController,
    SetReference,
    SetTwin,
    WorkerConfig,
    timing_summary,
)
from backend.worker.ring import FIELD, FLAG_TWIN_MISMATCH
from bench.bench_loop import Competitor

TICKS = 20_000
PERIOD_S = 0.003


def measure(ticks: int, twin: bool, realtime: bool = True) -> dict:
    config = WorkerConfig(backend="sim", ring_capacity=max(65536, 2 * ticks), realtime=realtime)
    model = {m.id: m for m in thesis_models()}["thesis:0"]
    design = design_twin(model.id, model.model, model.friction, PERIOD_S) if twin else None
    with HardwareWorker(config) as worker:
        commands = [
            SelectController("pd", {"kp": 2.9, "kd": 1.4}),
            SetReference(Reference("square", 30.0, 6.0)),
            Enable(),
        ]
        if design is not None:
            commands.append(SetTwin(design))
        for command in commands:
            worker.command(command)
        with Competitor():
            first = worker.write_index + 50
            deadline = time.monotonic() + ticks * PERIOD_S * 3 + 30.0
            while worker.write_index < first + ticks and time.monotonic() < deadline:
                time.sleep(0.2)
            samples = worker.read_samples(first).data[:ticks]
        notices = worker.status()["notices"]
    summary = timing_summary(samples, PERIOD_S)
    compute_ms = samples[:, FIELD["compute_s"]] * 1e3
    predicted = samples[:, FIELD["predicted_angle"]]
    flags = samples[:, FIELD["flags"]].astype(np.int64)
    return {
        "ticks": summary["ticks"],
        "lateness_p50_ms": summary["lateness_p50_ms"],
        "lateness_p99_ms": summary["lateness_p99_ms"],
        "lateness_max_ms": summary["lateness_max_ms"],
        "compute_p50_ms": float(np.percentile(compute_ms, 50.0)),
        "compute_p99_ms": float(np.percentile(compute_ms, 99.0)),
        "overruns": summary["overruns"],
        "ticks_later_than_one_period": summary["late_ticks"],
        "ticks_predicted": int(np.count_nonzero(np.isfinite(predicted))),
        "ticks_flagged_mismatch": int(np.count_nonzero(flags & FLAG_TWIN_MISMATCH)),
        "realtime": "; ".join(notices),
    }


def run(ticks: int = TICKS) -> dict:
    results = {}
    modes = (
        ("no_twin", False, True),
        ("twin", True, True),
        ("no_twin_no_rt", False, False),
        ("twin_no_rt", True, False),
    )
    for mode, twin, realtime in modes:
        for key, value in measure(ticks, twin, realtime).items():
            results[f"{mode}_{key}"] = value
    return results
