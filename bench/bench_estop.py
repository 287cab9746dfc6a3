"""E-stop: request sent -> worker latched, while the server parses uploads, computes and streams.

Starts `flexlab serve` on the simulator (SQLite in a temporary folder) on a free local
port and loads it for FLEXLAB_BENCH_ESTOP_S seconds (default 60): the largest allowed
upload (a run file just under FLEXLAB_MAX_UPLOAD_MB, default 20 MB) posted to
`/api/runs/import` again and again, a benchmark job and a PD gain surface (each submitted
again when it ends), 50 /ws/live viewers reading every frame. Meanwhile an E-stop every
~1 s (then its reset). Figures: E-stop latency p50/p99/max, from the request being sent
to the first tick published latched (FLAG_ESTOP in the ring, as a viewer's frames carry
it; the tick clock is mapped onto this one by the fastest frame delivery, so a latency
reads at most that delivery high), the E-stop's answer time, /api/health latency
(polled every 100 ms), the longest gap between two frames at a viewer, and what the load
got done. Traffic stays on this machine, bounded in time.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import time

import httpx
import numpy as np
from websockets.asyncio.client import connect

from backend.app.body_limit import MB
from backend.storage.signals import CHANNELS
from backend.worker.ring import FLAG_ESTOP
from bench.served import AUTH, served_app

VIEWERS = 50
DURATION_S = float(os.environ.get("FLEXLAB_BENCH_ESTOP_S", "60"))
WARM_UP_S = 5.0
UPLOAD_MB = 20.0
"""The default FLEXLAB_MAX_UPLOAD_MB: the largest allowed upload is just under it."""
HEALTH_EVERY_S = 0.1
ESTOP_EVERY_S = (0.5, 1.5)
BENCHMARK = {"payloads": [0, 75, 150, 380], "steps_deg": [30.0, 100.0], "duration_s": 10.0}
PD_SURFACE = {"kp_points": 40, "kd_points": 40}
REASON = "bench E-stop"
KEEPALIVE_S = 2.0
"""Idle connections dropped before the server's keep-alive timeout (5 s) closes them."""


def run_file_csv(megabytes: float) -> bytes:
    """A valid run file of about `megabytes` MB (rows of a fixed width): a step response
    sampled at the loop's period, its other columns repeating every 1000 rows."""
    t = np.arange(1000) * 0.003
    others = {
        "reference": np.full(t.size, 0.5),
        "angle": 0.5 * (1.0 - np.exp(-t)),
        "speed": 0.5 * np.exp(-t),
        "base_strain": 0.01 * np.sin(20.0 * t),
        "second_strain": 0.02 * np.cos(15.0 * t),
        "effort": np.sin(t),
    }
    tails = [",".join(f"{others[c][i]:.9g}" for c in CHANNELS[1:]) for i in range(t.size)]
    rows = int(megabytes * MB / (13 + sum(map(len, tails)) / len(tails)))
    lines = (f"{i * 0.003:011.3f},{tails[i % 1000]}" for i in range(rows))
    return (",".join(CHANNELS) + "\n" + "\n".join(lines) + "\n").encode()


async def _viewer(url: str, stop_at: float, samples: list | None) -> float:
    """Reads every frame until `stop_at`; the longest gap between two frames [s]. With
    `samples`, appends (arrival, tick times, flags) of each samples frame to it."""
    longest, last = 0.0, None
    async with connect(url, max_size=None) as websocket:
        while time.monotonic() < stop_at:
            frame = json.loads(await websocket.recv())
            arrived = time.monotonic()
            if last is not None:
                longest = max(longest, arrived - last)
            last = arrived
            if samples is not None and frame["type"] == "samples":
                samples.append((arrived, frame["t"], frame["flags"]))
    return longest


async def _uploads(http: httpx.AsyncClient, body: bytes, stop_at: float) -> list[float]:
    """The run file posted until `stop_at`: the time of each answered import."""
    took = []
    while time.monotonic() < stop_at:
        started = time.monotonic()
        response = await http.post(
            "/api/runs/import", content=body, headers={"content-type": "text/csv"}
        )
        response.raise_for_status()
        took.append(time.monotonic() - started)
    return took


async def _jobs(http: httpx.AsyncClient, path: str, body: dict, stop_at: float) -> int:
    """The job of `path` kept running until `stop_at`; how many completed."""
    completed = 0
    while time.monotonic() < stop_at:
        response = await http.post(path, json=body)
        response.raise_for_status()
        job_id = response.json()["id"]
        while time.monotonic() < stop_at:
            await asyncio.sleep(1.0)
            job = (await http.get(f"/api/jobs/{job_id}")).json()
            if job["status"] != "running":
                completed += job["status"] == "completed"
                break
    return completed


async def _health(http: httpx.AsyncClient, stop_at: float) -> list[float]:
    latencies = []
    while time.monotonic() < stop_at:
        started = time.monotonic()
        (await http.get("/api/health")).raise_for_status()
        latencies.append(time.monotonic() - started)
        await asyncio.sleep(HEALTH_EVERY_S)
    return latencies


async def _estops(http: httpx.AsyncClient, stop_at: float) -> list[tuple[float, float, str]]:
    """An E-stop every ESTOP_EVERY_S (seeded), each reset after its answer: (sent at,
    answered after, the latched reason) of each."""
    rng = random.Random(0)
    await asyncio.sleep(WARM_UP_S)
    done = []
    while time.monotonic() < stop_at:
        sent = time.monotonic()
        response = await http.post("/api/estop", json={"reason": REASON})
        answered = time.monotonic() - sent
        response.raise_for_status()
        done.append((sent, answered, response.json()["estop_reason"]))
        await http.post("/api/estop/reset")
        await asyncio.sleep(rng.uniform(*ESTOP_EVERY_S))
    return done


def latch_latencies(sent: list[float], samples: list) -> list[float]:
    """For each E-stop sent (this clock), how long until the first tick published latched
    after it: the tick clock mapped onto this one by the fastest frame delivery."""
    arrivals = np.concatenate([[a] * len(t) for a, t, _ in samples])
    ticks = np.concatenate([t for _, t, _ in samples])
    latched = (np.concatenate([f for _, _, f in samples]).astype(int) & FLAG_ESTOP) != 0
    offset = float(np.min(arrivals - ticks))  # tick time -> this clock, at most that late
    at = ticks + offset
    latencies = []
    for when in sent:
        after = np.flatnonzero((at >= when) & latched)
        if len(after):
            latencies.append(float(at[after[0]] - when))
    return latencies


async def _measure(base: str) -> dict:
    body = run_file_csv(UPLOAD_MB * 0.995)
    stop_at = time.monotonic() + DURATION_S
    ws_url = base.replace("http", "ws") + "/ws/live"
    samples: list = []
    options = {
        "base_url": base,
        "headers": AUTH,
        "timeout": 120.0,
        "limits": httpx.Limits(keepalive_expiry=KEEPALIVE_S),
    }
    async with (
        httpx.AsyncClient(**options) as load,
        httpx.AsyncClient(**options) as probe,
        httpx.AsyncClient(**options) as stopper,
    ):
        results = await asyncio.gather(
            *(_viewer(ws_url, stop_at, samples if i == 0 else None) for i in range(VIEWERS)),
            _uploads(load, body, stop_at),
            _jobs(load, "/api/benchmark", BENCHMARK, stop_at),
            _jobs(load, "/api/design/pd-surface", PD_SURFACE, stop_at),
            _health(probe, stop_at),
            _estops(stopper, stop_at),
        )
    gaps = results[:VIEWERS]
    imports, benchmarks, surfaces, health, estops = results[VIEWERS:]
    ours = [e for e in estops if e[2] == REASON]
    latencies = latch_latencies([e[0] for e in ours], samples)
    return {
        "duration_s": DURATION_S,
        "viewers": VIEWERS,
        "upload_mb": round(len(body) / MB, 2),
        "imports_parsed": len(imports),
        "import_s_mean": _mean(imports),
        "benchmark_jobs_completed": benchmarks,
        "pd_surfaces_completed": surfaces,
        "estops": len(estops),
        "estops_latched_otherwise": len(estops) - len(ours),
        "estops_latch_seen": len(latencies),
        **_percentiles("estop_latency", latencies),
        **_percentiles("estop_answer", [e[1] for e in ours]),
        **_percentiles("health_latency", health),
        "ws_longest_gap_ms": float(max(gaps) * 1e3),
    }


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _percentiles(name: str, seconds: list[float]) -> dict[str, float | None]:
    """p50, p99 and max [ms] of `seconds` (None without any)."""
    ms = np.array(seconds) * 1e3
    return {
        f"{name}_{label}_ms": float(np.percentile(ms, q)) if len(ms) else None
        for label, q in (("p50", 50), ("p99", 99), ("max", 100))
    }


def run() -> dict:
    with served_app() as base:
        return asyncio.run(_measure(base))
