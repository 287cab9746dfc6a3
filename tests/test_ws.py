"""WS /ws/live against the real app on the simulator: frame format, every sample once with
its tick time, and a client that falls behind loses frames without slowing the others."""

import asyncio
import itertools
import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app.live import LiveClient
from backend.app.main import create_app
from backend.app.settings import Settings

SIGNALS = ["t", "reference", "angle", "speed", "base_strain", "second_strain", "effort"]
PERIOD_S = 0.003


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("ws")
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'flexlab.db'}",
        operator_token="test-operator-token",
        data_dir=tmp_path,
        realtime=False,
    )
    with TestClient(create_app(settings)) as test_client:
        yield test_client


def sample_frames(websocket, count):
    frames, statuses = [], []
    while len(frames) < count:
        frame = json.loads(websocket.receive_text())
        (frames if frame["type"] == "samples" else statuses).append(frame)
    return frames, statuses


def test_frames_carry_every_sample_with_its_tick_time(client):
    with client.websocket_connect("/ws/live") as websocket:
        first = json.loads(websocket.receive_text())
        frames, _ = sample_frames(websocket, 40)
    assert first["type"] == "status" and first["backend"] == "sim"
    for frame in frames:
        lengths = {len(frame[name]) for name in SIGNALS}
        assert len(lengths) == 1 and lengths.pop() > 0 and frame["lost"] == 0
    for before, after in itertools.pairwise(frames):
        assert after["index"] == before["index"] + len(before["t"])
    slots = np.diff(np.concatenate([frame["t"] for frame in frames])) / PERIOD_S
    # Tick times are deadline slots: one apart, more where a loaded machine skipped one.
    np.testing.assert_allclose(slots, np.round(slots), atol=1e-6)
    assert np.round(slots).min() == 1 and np.median(np.round(slots)) == 1


def test_a_slow_client_loses_frames_and_never_slows_a_fast_one(client):
    fanout = client.app.state.fanout
    slow = LiveClient(capacity=3, max_behind_s=60.0, clock=time.monotonic)
    fanout.clients.add(slow)
    try:
        with client.websocket_connect("/ws/live") as websocket:
            frames, _ = sample_frames(websocket, 30)
    finally:
        fanout.unsubscribe(slow)
    assert all(frame["lost"] == 0 for frame in frames)
    for before, after in itertools.pairwise(frames):
        assert after["index"] == before["index"] + len(before["t"])
    assert slow.queued == 3 and slow.lost > 0


def test_a_client_behind_for_too_long_is_told_to_go_and_counts_its_loss():
    now = [0.0]
    client = LiveClient(capacity=2, max_behind_s=10.0, clock=lambda: now[0])
    frame = '{"type": "samples", "index": 0, "lost": 0, "t": [0.0]}'
    for _ in range(3):
        client.offer(frame, 5)
    assert client.queued == 2 and client.lost == 5
    assert json.loads(asyncio.run(client.next_frame()))["lost"] == 5
    client.offer(frame, 5)
    now[0] = 11.0
    client.offer(frame, 5)
    assert asyncio.run(client.next_frame()) is None


def test_samples_carry_the_stored_run_id_and_tick_so_a_script_lines_the_stream_up(client):
    """`run_id` / `run_tick` beside `t`: null outside runs, the stored run's id and the
    index of its stored sample inside (the stream and the stored signals agree there)."""
    auth = {"Authorization": "Bearer test-operator-token"}
    run = {
        "controller": {"type": "pd", "kp": 2.9, "kd": 1.4},
        "reference": {"type": "step", "amplitude_deg": 20.0},
        "duration_s": 0.5,
    }
    with client.websocket_connect("/ws/live") as websocket:
        before, _ = sample_frames(websocket, 3)
        response = client.post("/api/runs", json=run, headers=auth)
        assert response.status_code == 201, response.text
        run_id = response.json()["id"]
        frames = []
        while run_id not in frames_ids(frames) or frames[-1]["run_id"][-1] == run_id:
            frames.extend(sample_frames(websocket, 1)[0])
    deadline = time.monotonic() + 15.0
    while (stored := client.get(f"/api/runs/{run_id}").json())["status"] == "running":
        assert time.monotonic() < deadline, "the run was not stored"
        time.sleep(0.05)
    signals = client.get(f"/api/runs/{run_id}/signals").json()
    for frame in before + frames:
        assert len(frame["run_id"]) == len(frame["run_tick"]) == len(frame["t"])
    assert all(i is None for frame in before for i in frame["run_id"] + frame["run_tick"])
    ids = [i for frame in frames for i in frame["run_id"]]
    ticks = [k for frame in frames for k in frame["run_tick"]]
    angles = [a for frame in frames for a in frame["angle"]]
    inside = [(k, a) for i, k, a in zip(ids, ticks, angles, strict=True) if i == run_id]
    assert set(ids) <= {None, run_id} and ids[-1] is None  # the stream went on after the run
    assert all(k is None for i, k in zip(ids, ticks, strict=True) if i is None)
    assert [k for k, _ in inside] == list(range(len(signals["t"])))  # every stored sample
    np.testing.assert_allclose([a for _, a in inside], signals["angle"], rtol=1e-6, atol=1e-9)
    assert stored["status"] == "completed"


def frames_ids(frames):
    return {i for frame in frames for i in frame["run_id"]}
