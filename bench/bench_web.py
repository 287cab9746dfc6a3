"""Web: 333 Hz x all channels to 8 websocket clients while scripted REST requests run.

Starts `flexlab serve` on the simulator (SQLite in a temporary folder) on a free local
port, connects 8 /ws/live clients for DURATION_S while a script starts runs, changes gains
and polls status and run lists. Figures: samples dropped over all clients (target 0),
sample-to-client latency p95 (target <= 100 ms; measured from the sample's tick time,
relative to the fastest delivery, so it can read up to ~1 ms low), and the loop's lateness
p99 during it (target <= 0.5 ms).
"""

from __future__ import annotations

import asyncio
import json
import time

import httpx
import numpy as np
from websockets.asyncio.client import connect

from bench.served import AUTH, served_app

CLIENTS = 8
DURATION_S = 12.0
RUN = {
    "controller": {"type": "pd", "kp": 2.9, "kd": 1.4},
    "reference": {"type": "square", "amplitude_deg": 30.0, "period_s": 1.0},
    "duration_s": 1.0,
    "label": "bench",
}


async def _client(url: str, stop_at: float) -> tuple[int, int, list[float], list[float]]:
    """Samples received, samples missing, arrival - tick time of each sample."""
    received = missing = 0
    expected = None
    arrivals, ticks = [], []
    async with connect(url, max_size=None) as websocket:
        while time.monotonic() < stop_at:
            frame = json.loads(await websocket.recv())
            arrived = time.monotonic()
            if frame["type"] != "samples":
                continue
            if expected is not None:
                missing += frame["index"] - expected + frame["lost"]
            expected = frame["index"] + len(frame["t"])
            received += len(frame["t"])
            arrivals.extend([arrived] * len(frame["t"]))
            ticks.extend(frame["t"])
    return received, missing, arrivals, ticks


async def _script(base: str, stop_at: float) -> int:
    """Runs, gain changes, status and list polls until `stop_at`; requests made."""
    requests = 0
    async with httpx.AsyncClient(base_url=base, headers=AUTH, timeout=10.0) as http:
        while time.monotonic() < stop_at:
            status = (await http.get("/api/status")).json()
            if status["active_run"] is None:
                await http.post("/api/runs", json=RUN)
            await http.patch("/api/controller/gains", json={"kp": 2.5 + requests % 10 * 0.1})
            await http.get("/api/runs?limit=20")
            requests += 4
            await asyncio.sleep(0.1)
    return requests


async def _measure(base: str) -> dict:
    stop_at = time.monotonic() + DURATION_S
    ws_url = base.replace("http", "ws") + "/ws/live"
    results = await asyncio.gather(
        *(_client(ws_url, stop_at) for _ in range(CLIENTS)), _script(base, stop_at)
    )
    *clients, requests = results
    delays = np.concatenate([np.subtract(c[2], c[3]) for c in clients])
    async with httpx.AsyncClient(base_url=base) as http:
        timing = (await http.get("/api/status")).json()["timing"]
    return {
        "clients": CLIENTS,
        "rest_requests": requests,
        "samples_received_per_client": int(np.mean([c[0] for c in clients])),
        "samples_dropped": int(sum(c[1] for c in clients)),
        "latency_p95_ms": float(np.percentile(delays - delays.min(), 95) * 1e3),
        "loop_lateness_p99_ms": timing["lateness_p99_ms"],
        "loop_overruns_last_10s": timing["overruns"],
    }


def run() -> dict:
    with served_app() as base:
        return asyncio.run(_measure(base))
