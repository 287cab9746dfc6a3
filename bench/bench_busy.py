"""Busy host: the served app's loop beside two CPU-bound processes, 20 viewers and commands.

For each backend (the simulator, the emulated DAS-1600) starts `flexlab serve` (SQLite in
a temporary folder), two processes that spin in pure Python (each holds a core of its
own), 20 /ws/live viewers, and a script that keeps commanding the rig: controller changes
(PD, the scheduled move, LQR, LQG, PIDP), gain changes, runs with their own controller (the
scheduled 30 deg step first, after the worker's start, then PD and LQR steps) and twin
switches, for `seconds` (`python -m bench busy --seconds 600`; default 60). The status's
10 s timing window is read every 5 s, so every tick is in one. Figures per backend: the
loop's lateness max and p99 (target: max <= 5 ms), overruns, E-stops (any trip: target
none; the script resets one and goes on), commands sent and refused, and the first run's
lateness max (the scheduled move after the start) against the later runs' largest.
`realtime=False` (`--no-realtime`) runs the worker without SCHED_FIFO, as where the system
does not permit it.

Each late tick is attributed: a probe process (a bare 3 ms SCHED_FIFO sleep-then-spin
loop, nothing else in it, on the other CPU) logs its own late wake-ups, the bench samples
each CPU's steal time (/proc/stat: time the hypervisor ran something else), and one viewer
finds the loop's late ticks as gaps in the streamed tick times (a tick late by more than a
period skips deadlines). A loop gap the probe shared (within `COINCIDENT_S`) or with steal
on the loop's CPU is the VM's; the others are ours.

The loop is pinned to `LOOP_CPU` (FLEXLAB_WORKER_CPU): on a machine shared with other
flexlab workers, each pins its loop to the last CPU at the same priority, and real-time
loops queued behind each other on one CPU are not what this measures.
"""

from __future__ import annotations

import asyncio
import functools
import itertools
import json
import multiprocessing
import os
import time
from collections.abc import Callable

import httpx
import numpy as np
from websockets.asyncio.client import connect

from bench.bench_web import _client
from bench.served import AUTH, served_app

BACKENDS = ("sim", "das1600-emulated")
HOGS = 2
VIEWERS = 20
DURATION_S = 60.0
COMMAND_INTERVAL_S = 0.5
TIMING_POLL_S = 5.0
STEP_DEG = 30.0
CONTROLLERS = (
    {"type": "scheduled"},
    {"type": "pd", "kp": 2.9, "kd": 1.4},
    {"type": "lqr"},
    {"type": "lqg"},
    {"type": "pidp"},
)
RUN_CONTROLLERS = (
    {"type": "scheduled"},
    {"type": "pd", "kp": 2.9, "kd": 1.4},
    {"type": "lqr", "ki": 2.0},
)
TWINS = ("thesis:75", "thesis:0")
LOOP_CPU = 0
PROBE_CPU = 1
PERIOD_S = 0.003
PROBE_SPIN_S = 0.0002
LATE_S = 0.005
"""A tick (or a probe wake-up) later than this is late: the loop's target."""
COINCIDENT_S = 0.1
"""A loop gap and a probe wake-up this close are one event (the stream's timing is
estimated from arrivals to within a frame)."""
STEAL_POLL_S = 0.05


def _probe(until: float, out: multiprocessing.Queue) -> None:
    """A bare real-time periodic loop on PROBE_CPU: (monotonic, lateness) of each late wake."""
    try:
        os.sched_setaffinity(0, {PROBE_CPU})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        realtime = True
    except (OSError, AttributeError):
        realtime = False
    late = []
    deadline = time.monotonic() + PERIOD_S
    while time.time() < until:
        pause = deadline - PROBE_SPIN_S - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        while time.monotonic() < deadline:
            pass
        lateness = time.monotonic() - deadline
        if lateness > LATE_S:
            late.append((deadline, lateness))
        deadline += PERIOD_S
        if time.monotonic() > deadline:
            deadline = time.monotonic() + PERIOD_S
    out.put({"realtime": realtime, "late": late})


def _probe_result(out: multiprocessing.Queue) -> list:
    return out.get(timeout=30.0)["late"]


def _steal_jiffies() -> dict[int, int]:
    steal = {}
    with open("/proc/stat") as stat:
        for line in stat:
            name, *fields = line.split()
            if name.startswith("cpu") and name != "cpu":
                steal[int(name[3:])] = int(fields[7])
    return steal


async def _steal(stop_at: float) -> list[tuple[float, int, int]]:
    """(monotonic, cpu, jiffies) each time a CPU's steal time grew."""
    grown, last = [], _steal_jiffies()
    while time.monotonic() < stop_at:
        await asyncio.sleep(STEAL_POLL_S)
        now, steal = time.monotonic(), _steal_jiffies()
        grown.extend((now, cpu, steal[cpu] - last[cpu]) for cpu in steal if steal[cpu] > last[cpu])
        last = steal
    return grown


async def _tick_gaps(url: str, stop_at: float) -> list[tuple[float, float]]:
    """(estimated monotonic, ms) of each gap in the streamed tick times longer than LATE_S:
    a tick's monotonic time is its loop time plus the smallest arrival - loop time seen."""
    times, arrivals = [], []
    async with connect(url, max_size=None) as websocket:
        while time.monotonic() < stop_at:
            frame = json.loads(await websocket.recv())
            if frame["type"] == "samples" and frame["t"]:
                arrivals.append((time.monotonic(), frame["t"][-1]))
                times.extend(frame["t"])
    offset = min(arrived - t for arrived, t in arrivals)
    t = np.asarray(times)
    gaps = np.flatnonzero(np.diff(t) > PERIOD_S + LATE_S)
    return [(float(t[i] + offset), float((t[i + 1] - t[i] - PERIOD_S) * 1e3)) for i in gaps]


def _attribute(gaps: list, probe_late: list, steal: list) -> dict:
    """Each loop gap as the VM's (the probe was late with it, or the loop's CPU had steal
    time within COINCIDENT_S) or ours."""
    vm, ours = [], []
    for at, ms in gaps:
        shared = any(abs(p - at) < COINCIDENT_S for p, _ in probe_late)
        stolen = any(cpu == LOOP_CPU and abs(s - at) < COINCIDENT_S for s, cpu, _ in steal)
        (vm if shared or stolen else ours).append(round(ms, 1))
    return {
        "late_ticks": len(gaps),
        "late_ticks_vm": vm,
        "late_ticks_ours": ours,
        "probe_late_wakes": len(probe_late),
        "probe_lateness_max_ms": round(max((x for _, x in probe_late), default=0.0) * 1e3, 1),
        "steal_jiffies": {cpu: sum(j for _, c, j in steal if c == cpu) for cpu in (0, 1)},
    }


def _spin(until: float) -> None:
    x = 0
    while time.time() < until:
        x = (x * 1103515245 + 12345) % 2147483648


def _run_body(controller: dict, k: int) -> dict:
    return {
        "controller": controller,
        "reference": {"type": "step", "amplitude_deg": STEP_DEG if k % 2 == 0 else 0.0},
        "duration_s": 2.5,
        "label": "bench busy",
    }


async def _commands(http: httpx.AsyncClient, stop_at: float) -> dict:
    """Commands every COMMAND_INTERVAL_S until `stop_at`: a run, a controller change, a gain
    change, a twin switch, in turn (a run's first: the scheduled move right after the
    start). Counts sent and refused (4xx: a run still active, a pre-flight refusal)."""
    sent = refused = 0
    errors: list[str] = []
    run_ids: list[int] = []
    runs = itertools.count()
    controllers = itertools.cycle(CONTROLLERS)
    twins = itertools.cycle(TWINS)
    kinds = itertools.cycle(("run", "controller", "gains", "run", "twin", "controller"))
    while time.monotonic() < stop_at:
        kind = next(kinds)
        if kind == "run":
            k = next(runs)
            body = _run_body(RUN_CONTROLLERS[k // 2 % len(RUN_CONTROLLERS)], k)
            response = await http.post("/api/runs", json=body)
            if response.status_code < 300:
                run_ids.append(response.json()["id"])
        elif kind == "controller":
            response = await http.put("/api/controller", json=next(controllers))
        elif kind == "gains":
            response = await http.patch("/api/controller/gains", json={"dither_a": 0.0})
        else:
            response = await http.put("/api/twin", json={"model": next(twins)})
        sent += 1
        if response.status_code >= 500:
            errors.append(f"{kind}: {response.status_code} {response.text[:200]}")
        refused += 400 <= response.status_code < 500
        await asyncio.sleep(COMMAND_INTERVAL_S)
    return {"sent": sent, "refused": refused, "errors": errors, "run_ids": run_ids}


async def _watch(http: httpx.AsyncClient, stop_at: float) -> dict:
    """The status every TIMING_POLL_S: its timing windows, and every E-stop (reset so the
    script goes on)."""
    windows, trips = [], []
    while time.monotonic() < stop_at:
        await asyncio.sleep(min(TIMING_POLL_S, max(stop_at - time.monotonic(), 0.0)))
        status = (await http.get("/api/status")).json()
        windows.append(status["timing"])
        if status["estop"]:
            trips.append(status["estop_reason"])
            await http.post("/api/estop/reset")
    return {"windows": windows, "trips": trips}


async def _measure(base: str, seconds: float, probe_late: Callable[[], list]) -> dict:
    stop_at = time.monotonic() + seconds
    ws_url = base.replace("http", "ws") + "/ws/live"
    async with httpx.AsyncClient(base_url=base, headers=AUTH, timeout=30.0) as http:
        results = await asyncio.gather(
            _commands(http, stop_at),
            _watch(http, stop_at),
            _tick_gaps(ws_url, stop_at),
            _steal(stop_at),
            *(_client(ws_url, stop_at) for _ in range(VIEWERS - 1)),
        )
        commands, watch, gaps, steal = results[:4]
        run_timing = []
        for run_id in commands["run_ids"]:
            run = (await http.get(f"/api/runs/{run_id}")).json()
            if run["timing"] is not None:
                run_timing.append(run["timing"]["lateness_max_ms"])
    windows = [w for w in watch["windows"] if w.get("ticks")]
    return {
        "lateness_max_ms": max(w["lateness_max_ms"] for w in windows),
        "lateness_p99_ms_worst_10s": max(w["lateness_p99_ms"] for w in windows),
        "overruns_worst_10s": max(w["overruns"] for w in windows),
        "estops": len(watch["trips"]),
        "estop_reasons": sorted(set(watch["trips"])),
        "commands_sent": commands["sent"],
        "commands_refused": commands["refused"],
        "command_errors": commands["errors"][:5],
        "viewer_samples_min": int(min(r[0] for r in results[4:])),
        "runs": len(run_timing),
        "first_run_lateness_max_ms": run_timing[0] if run_timing else None,
        "later_runs_lateness_max_ms": max(run_timing[1:]) if len(run_timing) > 1 else None,
        **_attribute(gaps, probe_late(), steal),
    }


def run(seconds: float = DURATION_S, realtime: bool = True) -> dict:
    figures: dict = {"seconds": seconds, "realtime": realtime, "cpu_hogs": HOGS}
    for backend in BACKENDS:
        env = {
            "FLEXLAB_HARDWARE": backend,
            "FLEXLAB_REALTIME": str(realtime).lower(),
            "FLEXLAB_WORKER_CPU": str(LOOP_CPU),
        }
        with served_app(settings=env) as base:
            until = time.time() + seconds + 5.0
            context = multiprocessing.get_context("spawn")
            hogs = [context.Process(target=_spin, args=(until,), daemon=True) for _ in range(HOGS)]
            probed = context.Queue()
            hogs.append(context.Process(target=_probe, args=(until, probed), daemon=True))
            for hog in hogs:
                hog.start()
            try:
                late = functools.partial(_probe_result, probed)
                result = asyncio.run(_measure(base, seconds, late))
            finally:
                for hog in hogs:
                    hog.kill()
                    hog.join()
        for key, value in result.items():
            figures[f"{backend}_{key}"] = value
        print(f"  {backend}: {result}", flush=True)
    return figures
