"""The simulator at "max": a 10 s run's wall time, and a 150 g commissioning's over REST.

- `HardwareWorker` on the simulator at `max` (no sensor noise: the loop is deterministic),
  FLEXLAB_BENCH_SIMSPEED_TRIES times (default 5): the wall time of a 10 s PD step run from
  its StartRun to its record (target <= 1 s), the ticks per second of wall time, and
  whether its samples are bit for bit those of the same run in real time (one real-time
  run of 10 s).
- `flexlab serve` with FLEXLAB_SIM_SPEED=max and FLEXLAB_SIM_PAYLOAD_G=150: a whole
  commissioning (the procedure's own plans) from POST /api/commissioning to its end, its
  rig time and whether it met its targets (target: <= 15 s of wall time on 2 cores).
"""

from __future__ import annotations

import dataclasses
import os
import time

import httpx
import numpy as np

from backend.simulation.reference import Reference
from backend.worker import HardwareWorker, SelectController, WorkerConfig
from backend.worker.ring import FIELD
from bench.served import AUTH, serve
from hardware.daq import DaqConfig, SimConfig
from hardware.daq.sim import sim_plant_options
from hardware.sensors import SensorCalibration

TRIES = int(os.environ.get("FLEXLAB_BENCH_SIMSPEED_TRIES", "5"))
RUN_S = 10.0
COMPARED = ("reference", "angle", "speed", "base_strain", "second_strain", "effort")
COMMISSIONING_TIMEOUT_S = 600.0


def _quiet(speed: int | str) -> WorkerConfig:
    options = sim_plant_options(SimConfig(), SensorCalibration())
    sim = SimConfig(plant_options=dataclasses.replace(options, noise=False))
    return WorkerConfig(sim_speed=speed, daq=DaqConfig(sim=sim))


def _runs(speed: int | str, tries: int) -> tuple[list[float], np.ndarray]:
    """Wall times of `tries` 10 s runs on one worker, and the first run's samples."""
    walls, first = [], None
    with HardwareWorker(_quiet(speed)) as worker:
        worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
        for _ in range(tries):
            began = time.monotonic()
            run_id = worker.start_run(Reference("step", 30.0), duration_s=RUN_S)
            record = worker.wait_for_run(run_id, timeout_s=RUN_S * 10)
            walls.append(time.monotonic() - began)
            first = record.samples if first is None else first
            worker.home()  # the next run from rest
    return walls, first


def _commissioning() -> dict[str, float | bool | str]:
    settings = {"FLEXLAB_SIM_SPEED": "max", "FLEXLAB_SIM_PAYLOAD_G": "150"}
    with serve(**settings) as (base, _), httpx.Client(base_url=base, timeout=60.0) as client:
        began = time.monotonic()
        response = client.post("/api/commissioning", json={"payload_label": "150 g"}, headers=AUTH)
        response.raise_for_status()
        url = f"/api/commissioning/{response.json()['id']}"
        while (body := client.get(url).json())["status"] == "running":
            if time.monotonic() - began > COMMISSIONING_TIMEOUT_S:
                raise TimeoutError(
                    f"the commissioning still runs after {COMMISSIONING_TIMEOUT_S} s"
                )
            time.sleep(0.05)
        wall_s = time.monotonic() - began
    agreement = (body["results"] or {}).get("agreement") or {}
    return {
        "commissioning_150g_max_status": body["status"],
        "commissioning_150g_max_wall_s": wall_s,
        "commissioning_150g_max_rig_s": float(body["rig_time_s"] or 0.0),
        "commissioning_150g_max_within_target": bool(agreement.get("within_target")),
    }


def run() -> dict:
    fast, fast_samples = _runs("max", TRIES)
    _, real_samples = _runs(1, 1)
    identical = len(fast_samples) == len(real_samples) and all(
        np.array_equal(fast_samples[:, FIELD[name]], real_samples[:, FIELD[name]])
        for name in COMPARED
    )
    ticks = len(fast_samples)
    return {
        "run_10s_max_wall_p50_s": float(np.median(fast)),
        "run_10s_max_wall_max_s": float(max(fast)),
        "run_10s_max_ticks_per_wall_s": ticks / float(np.median(fast)),
        "run_10s_max_identical_to_real_time": identical,
        **_commissioning(),
    }
