"""The app recovers from its own faults, on real processes: a SIGKILLed hardware worker is
replaced by a new one (E-stop latched, the live controller as it was, not the killed run's
own, the live stream resumes, a run works after a reset), and a server stopped by SIGTERM
during a run stores it `aborted` / `server shut down`."""

import json
import os
import signal
import sqlite3
import time

import httpx
import pytest
from test_access import AUTH, free_port, served_app
from test_faults_process import (  # noqa: F401 (figures: the fixture)
    FIGURES,
    LONG_RUN,
    figures,
    healthy,
    serve,
    start_long_run,
    stored_samples,
    wait_for,
)
from test_worker_process import RESTARTED_WITHIN_MS
from websockets.sync.client import connect

SHORT_RUN = {**LONG_RUN, "duration_s": 0.5, "label": "after restart"}


def next_samples_frame(websocket, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = json.loads(websocket.recv(timeout=timeout_s))
        if frame["type"] == "samples":
            return frame
    raise AssertionError("no samples frame")


@pytest.mark.parametrize("hardware", ["sim", "das1600-emulated"])
def test_a_killed_worker_is_replaced_the_stream_resumes_and_a_run_works_after_reset(
    tmp_path, hardware
):
    with (
        served_app(tmp_path, hardware=hardware, worker_spare=True, worker_spare_delay_s=0.0) as (
            base_url,
            app,
        ),
        httpx.Client(base_url=base_url, timeout=30.0) as client,
    ):
        worker = app.state.lab.worker
        # Started at once after the worker was ready (delay 0 here, 30 s by default).
        wait_for(lambda: worker.spare_ready, timeout_s=60.0, what="the spare worker process")
        # Unbounded: frames the test does not read would stop the client reading, so the
        # server's close frame would only arrive after close_timeout (10 s).
        with connect(base_url.replace("http", "ws") + "/ws/live", max_queue=None) as websocket:
            live = {"type": "pd", "kp": 2.7, "kd": 1.3}  # the long run has its own PD 2.9/1.4
            assert client.put("/api/controller", json=live, headers=AUTH).status_code == 200
            changed = client.patch("/api/controller/gains", json={"kd": 1.25}, headers=AUTH)
            run_id, _ = start_long_run(client)
            wait_for(lambda: stored_samples(client, run_id) > 0, what="a first flush")
            before = next_samples_frame(websocket)
            killed_pid = worker.pid
            killed = time.monotonic()
            os.kill(killed_pid, signal.SIGKILL)
            run = wait_for(
                lambda: (
                    (r := client.get(f"/api/runs/{run_id}").json())["status"] != "running" and r
                ),
                what="the run to be stored",
            )
            status = wait_for(
                lambda: (
                    (s := client.get("/api/status").json())["worker_alive"]
                    and s["worker_restarts"] == 1
                    and s
                ),
                timeout_s=10.0,
                what="a new worker",
                every_s=0.005,
            )
            restarted_ms = (time.monotonic() - killed) * 1e3
            restored = wait_for(
                lambda: (r := client.get("/api/controller")).status_code == 200 and r.json(),
                what="the live controller selected again",
            )
            refused = client.post("/api/runs", json=SHORT_RUN, headers=AUTH)
            resumed = wait_for(
                lambda: (
                    (f := next_samples_frame(websocket))["index"] > status["samples_written"] and f
                ),
                what="samples of the new worker",
            )
            reset = client.post("/api/estop/reset", headers=AUTH)
            after = client.post("/api/runs", json=SHORT_RUN, headers=AUTH)
            assert after.status_code == 201, after.text
            completed = wait_for(
                lambda: (
                    (r := client.get(f"/api/runs/{after.json()['id']}").json())["status"]
                    != "running"
                    and r
                ),
                what="the run after the restart",
            )
            pid = app.state.lab.worker.pid
    assert run["status"] == "aborted" and "worker died" in run["reason"]
    assert changed.status_code == 200 and restored == changed.json()  # the live PD, not the run's
    assert status["estop"] and status["estop_reason"].startswith("worker restarted after")
    assert "SIGKILL" in status["estop_reason"] and pid != killed_pid
    assert status["worker_death"]["outputs_zeroed_by_backend"] is True
    assert refused.status_code == 409 and "worker restarted after" in refused.json()["detail"]
    assert resumed["index"] > before["index"] and len(resumed["t"]) > 0
    assert reset.status_code == 200 and not reset.json()["estop"]
    assert completed["status"] == "completed"
    FIGURES[f"worker SIGKILL ({hardware}): app, /api/status shows the new worker"] = {
        "restart_ms": round(restarted_ms, 1)
    }
    assert restarted_ms < RESTARTED_WITHIN_MS  # a restart, not a hang (figure: bench stall)


def test_sigterm_during_a_run_stores_it_aborted_server_shut_down(tmp_path):
    port = free_port()
    server = serve(tmp_path, f"sigterm-{os.getpid()}", port)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
            wait_for(lambda: healthy(client), timeout_s=60.0, what="the server")
            run_id, _ = start_long_run(client)
            wait_for(lambda: stored_samples(client, run_id) > 0, what="a first flush")
        server.send_signal(signal.SIGTERM)
        assert server.wait(30.0) is not None
    finally:
        if server.poll() is None:
            server.kill()
    with sqlite3.connect(tmp_path / "flexlab.db") as db:
        row = db.execute("SELECT status, reason FROM run WHERE id = ?", (run_id,)).fetchone()
    assert tuple(row) == ("aborted", "server shut down")
