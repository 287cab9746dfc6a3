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
