"""Load: 50 websocket viewers and 20 REST requests/s against `flexlab serve` on 127.0.0.1.

Starts `flexlab serve` on the simulator (SQLite in a temporary folder) on a free local
port; 50 /ws/live viewers read every frame while 3 more read one frame every 0.5 s (slow
clients), and a script sends 20 REST requests a second (status, run list, gain changes,
runs) for FLEXLAB_BENCH_LOAD_S seconds (default 60). Figures: samples dropped for the
connected fast viewers (target 0), what the slow clients lost or whether they were closed
(they must not slow the others), sample-to-viewer latency p95/p99 (relative to the
fastest delivery), REST latency p95, and the loop's lateness p99 (worst 10 s window,
target <= 0.5 ms) and overruns, first for FLEXLAB_BENCH_BASELINE_S seconds (default 20)
with no viewers and no requests on the same server, so "p99 unchanged" is a ratio within
one run. Traffic stays on this machine, bounded in time.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import socket
import time

import httpx
import numpy as np
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from bench.bench_web import RUN, _client
from bench.served import AUTH, served_app

VIEWERS = 50
SLOW_VIEWERS = 3
SLOW_READ_INTERVAL_S = 0.5
SLOW_RCVBUF_BYTES = 4096
REST_PER_S = 20.0
DURATION_S = float(os.environ.get("FLEXLAB_BENCH_LOAD_S", "60"))
BASELINE_S = float(os.environ.get("FLEXLAB_BENCH_BASELINE_S", "20"))


async def _slow_client(url: str, port: int, stop_at: float) -> dict:
    """Reads one frame every SLOW_READ_INTERVAL_S through a small socket buffer (so the
    server, not the kernel, holds the backlog): samples received and lost, the tick time
    of its last frame, how it ended."""
    received = lost = 0
    closed, last_t, closed_after_s = None, 0.0, None
    started = time.monotonic()
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SLOW_RCVBUF_BYTES)
    sock.connect(("127.0.0.1", port))
    sock.setblocking(False)
    try:
        async with connect(url, sock=sock, max_size=None, max_queue=1) as websocket:
            while time.monotonic() < stop_at:
                frame = json.loads(await websocket.recv())
                if frame["type"] == "samples":
                    received += len(frame["t"])
                    lost += frame["lost"]
                    last_t = frame["t"][-1]
                await asyncio.sleep(SLOW_READ_INTERVAL_S)
    except ConnectionClosed as exc:  # 1013 if the close frame came through, else 1006
        closed = exc.rcvd.code if exc.rcvd else 1006
        closed_after_s = round(time.monotonic() - started, 1)
    return {
        "received": received,
        "lost": lost,
        "closed_code": closed,
        "closed_after_s": closed_after_s,
        "last_t": last_t,
    }


async def _rest(base: str, stop_at: float) -> tuple[int, list[float], int]:
    """REST_PER_S requests a second until `stop_at`: (requests, latencies, errors >= 500)."""
    latencies, errors, sent = [], 0, 0
    period = 1.0 / REST_PER_S
    kinds = itertools.cycle(["status", "runs", "gains", "status", "run"])
    async with httpx.AsyncClient(base_url=base, headers=AUTH, timeout=10.0) as http:
        next_at = time.monotonic()
        while time.monotonic() < stop_at:
            kind = next(kinds)
            started = time.monotonic()
            if kind == "status":
                response = await http.get("/api/status")
            elif kind == "runs":
                response = await http.get("/api/runs?limit=20")
            elif kind == "gains":
                response = await http.patch(
                    "/api/controller/gains", json={"kp": 2.5 + sent % 10 * 0.1}
                )
            else:  # a 1 s run when none is active (409 otherwise: counted, not an error)
                response = await http.post("/api/runs", json=RUN)
            latencies.append(time.monotonic() - started)
            errors += response.status_code >= 500
            sent += 1
            next_at += period
            await asyncio.sleep(max(next_at - time.monotonic(), 0.0))
    return sent, latencies, errors


async def _loop_timing(base: str, stop_at: float) -> list[dict]:
    """The status timing (last 10 s of ticks) every 5 s."""
    windows = []
    async with httpx.AsyncClient(base_url=base, timeout=10.0) as http:
        while time.monotonic() < stop_at:
            await asyncio.sleep(min(5.0, max(stop_at - time.monotonic(), 0.0)))
            windows.append((await http.get("/api/status")).json()["timing"])
    return windows


async def _measure(base: str) -> dict:
    baseline = await _loop_timing(base, time.monotonic() + BASELINE_S)
    stop_at = time.monotonic() + DURATION_S
    ws_url = base.replace("http", "ws") + "/ws/live"
    fast = [_client(ws_url, stop_at) for _ in range(VIEWERS)]
    port = int(base.rsplit(":", 1)[1])
    slow = [_slow_client(ws_url, port, stop_at) for _ in range(SLOW_VIEWERS)]
    results = await asyncio.gather(*fast, *slow, _rest(base, stop_at), _loop_timing(base, stop_at))
    viewers = results[:VIEWERS]
    slow_results = results[VIEWERS : VIEWERS + SLOW_VIEWERS]
    (requests, latencies, errors), windows = results[-2:]
    delays = np.concatenate([np.subtract(c[2], c[3]) for c in viewers])
    relative = delays - delays.min()
    received = [c[0] for c in viewers]
    loaded_p99 = max(w["lateness_p99_ms"] for w in windows)
    baseline_p99 = max(w["lateness_p99_ms"] for w in baseline)
    print(
        f"loop lateness p99 (worst 10 s): {baseline_p99:.3f} ms without load,"
        f" {loaded_p99:.3f} ms under load (x{loaded_p99 / baseline_p99:.2f})"
    )
    return {
        "duration_s": DURATION_S,
        "viewers": VIEWERS,
        "samples_received_per_viewer_min": int(min(received)),
        "samples_expected_per_viewer": int(DURATION_S / 0.003),
        "samples_dropped_fast_viewers": int(sum(c[1] for c in viewers)),
        "viewer_latency_p95_ms": float(np.percentile(relative, 95) * 1e3),
        "viewer_latency_p99_ms": float(np.percentile(relative, 99) * 1e3),
        "slow_viewers": SLOW_VIEWERS,
        "slow_viewer_samples_received": [s["received"] for s in slow_results],
        "slow_viewer_samples_lost": [s["lost"] for s in slow_results],
        "slow_viewers_closed_codes": [s["closed_code"] for s in slow_results],
        "slow_viewers_closed_after_s": [s["closed_after_s"] for s in slow_results],
        "slow_viewer_behind_live_s_at_end": [
            round(max(c[3][-1] for c in viewers) - s["last_t"], 1)
            for s in slow_results
            if s["closed_code"] is None
        ],
        "rest_requests": requests,
        "rest_requests_per_s": requests / DURATION_S,
        "rest_latency_p95_ms": float(np.percentile(latencies, 95) * 1e3),
        "rest_5xx": errors,
        "baseline_s": BASELINE_S,
        "loop_lateness_p99_ms_baseline_worst_10s": baseline_p99,
        "loop_lateness_max_ms_baseline": max(w["lateness_max_ms"] for w in baseline),
        "loop_lateness_p99_ms_worst_10s": loaded_p99,
        "loop_lateness_p99_load_over_baseline": round(loaded_p99 / baseline_p99, 2),
        "loop_lateness_max_ms": max(w["lateness_max_ms"] for w in windows),
        "loop_overruns_worst_10s": max(w["overruns"] for w in windows),
    }


def run() -> dict:
    with served_app() as base:
        return asyncio.run(_measure(base))
