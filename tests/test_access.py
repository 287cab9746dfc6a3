"""Access, against the app served by uvicorn on 127.0.0.1 (a real worker on the simulator):
every mutating route — enumerated from the app itself, so a new one cannot slip through —
refuses a missing or wrong token; a websocket viewer receives but cannot command; CORS
is closed; two operators racing for the control lease: exactly one wins."""

import contextlib
import json
import socket
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import uvicorn
from fastapi.routing import APIRoute, APIWebSocketRoute
from websockets.sync.client import connect

from backend.app.main import create_app
from backend.app.settings import Settings

TOKEN = "test-operator-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextlib.contextmanager
def served_app(tmp_path, **settings_fields) -> Iterator[tuple[str, object]]:
    """The app under uvicorn in a thread on 127.0.0.1:<free port>; (base URL, app)."""
    fields = {
        "database_url": f"sqlite:///{tmp_path / 'flexlab.db'}",
        "operator_token": TOKEN,
        "data_dir": tmp_path,
        "realtime": False,
        "port": free_port(),
    }
    settings = Settings(**{**fields, **settings_fields})
    app = create_app(settings)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 60.0
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise AssertionError("the app did not start")
        time.sleep(0.05)
    try:
        yield f"http://{settings.host}:{settings.port}", app
    finally:
        server.should_exit = True
        thread.join(30.0)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    with (
        served_app(tmp_path_factory.mktemp("access")) as (base_url, app),
        httpx.Client(base_url=base_url, timeout=30.0) as client,
    ):
        yield client, app


def test_the_app_listens_on_loopback_by_default():
    assert Settings().host == "127.0.0.1"


def app_routes(routes, prefix=""):
    """Every route of the app, into included routers (FastAPI keeps them as their
    original router plus the include's prefix), schema-listed or not."""
    for route in routes:
        if hasattr(route, "original_router"):
            extra = getattr(route.include_context, "prefix", "") or ""
            yield from app_routes(route.original_router.routes, prefix + extra)
        elif isinstance(route, APIRoute | APIWebSocketRoute):
            yield prefix, route


def mutating_routes(app) -> list[tuple[str, str]]:
    """Every (method, path) of the app that is not a read."""
    return [
        (method, prefix + route.path)
        for prefix, route in app_routes(app.routes)
        if isinstance(route, APIRoute)
        for method in sorted(route.methods)
        if method not in ("GET", "HEAD")
    ]


def test_every_mutating_route_refuses_a_missing_or_wrong_token(served):
    client, app = served
    routes = mutating_routes(app)
    documented = {
        (method.upper(), path)
        for path, ops in client.get("/openapi.json").json()["paths"].items()
        for method in ops
        if method != "get"
    }
    assert set(routes) >= documented and len(routes) >= 11
    before = client.get("/api/status").json()
    for method, path in routes:
        url = path.replace("{run_id}", "1").replace("{preset_id}", "1")
        for headers in (
            {},
            {"Authorization": "Bearer wrong-token"},
            {"Authorization": f"Basic {TOKEN}"},
            {"Authorization": f"Bearer {TOKEN}x"},
            {"Authorization": "Bearer"},
        ):
            response = client.request(method, url, json={"reason": "x"}, headers=headers)
            assert response.status_code == 401, (method, path, headers, response.text)
    after = client.get("/api/status").json()
    assert after["controller"] == before["controller"] and not after["estop"]
    assert after["lease"]["held"] is False and after["active_run"] is None


def test_reads_need_no_token(served):
    client, app = served
    reads = [
        prefix + route.path
        for prefix, route in app_routes(app.routes)
        if isinstance(route, APIRoute) and "GET" in route.methods and "{" not in route.path
    ]
    assert len(reads) >= 6
    empty = {"/api/benchmark/latest"}  # 404 until a benchmark has run (API.md)
    for path in reads:
        assert client.get(path).status_code == (404 if path in empty else 200), path


def test_a_websocket_viewer_receives_but_cannot_command(served):
    client, app = served
    sockets = [p + r.path for p, r in app_routes(app.routes) if isinstance(r, APIWebSocketRoute)]
    assert sockets == ["/ws/live"]
    before = client.get("/api/status").json()
    url = str(client.base_url).replace("http", "ws", 1) + "/ws/live"
    commands = [
        {"type": "estop", "reason": "from a viewer"},
        {"type": "controller", "controller": {"type": "pid", "kp": 9.0}},
        {"type": "run", "duration_s": 5.0},
        {"method": "PUT", "path": "/api/controller", "body": {"type": "lqr"}},
    ]
    with connect(url, additional_headers=AUTH) as websocket:
        assert json.loads(websocket.recv(timeout=10))["type"] == "status"
        for command in commands:
            websocket.send(json.dumps(command))
        websocket.send(b"\x00\xff binary garbage")
        websocket.send("not json at all")
        kinds = {json.loads(websocket.recv(timeout=10))["type"] for _ in range(30)}
    assert kinds == {"samples", "status"}  # still streaming after all that
    after = client.get("/api/status").json()
    assert not after["estop"] and after["controller"] == before["controller"]
    assert after["active_run"] is None and not after["enabled"]
    assert client.get("/api/runs").json()["total"] == 0


@pytest.mark.parametrize("method", ["GET", "POST", "OPTIONS"])
def test_cors_is_closed_to_a_foreign_origin(served, method):
    client, _ = served
    headers = {
        "Origin": "http://evil.example",
        "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "authorization,content-type",
    }
    response = client.request(method, "/api/status", headers=headers)
    assert "access-control-allow-origin" not in response.headers
    assert "access-control-allow-credentials" not in response.headers
    if method == "OPTIONS":  # no preflight approval either
        assert response.status_code >= 400


def test_two_operators_racing_for_the_lease_exactly_one_wins(served):
    client, _ = served
    for _round in range(5):
        barrier = threading.Barrier(2)

        def take(barrier):
            barrier.wait()
            return client.post("/api/lease", headers=AUTH)

        with ThreadPoolExecutor(2) as pool:
            responses = list(pool.map(take, [barrier, barrier]))
        codes = sorted(r.status_code for r in responses)
        assert codes == [200, 409], [r.text for r in responses]
        winner = next(r for r in responses if r.status_code == 200).json()["lease_id"]
        loser = next(r for r in responses if r.status_code == 409)
        assert "lease" in loser.json()["detail"]
        # The loser cannot command; the winner can, then releases.
        refused = client.put("/api/controller", json={"type": "pd"}, headers=AUTH)
        assert refused.status_code == 409
        held = {**AUTH, "X-Lease-Id": winner}
        assert client.put("/api/controller", json={"type": "pd"}, headers=held).status_code == 200
        assert client.delete("/api/lease", headers=held).status_code == 204


def test_control_requests_racing_under_a_lease_only_the_holder_passes(served):
    client, _ = served
    lease_id = client.post("/api/lease", headers=AUTH).json()["lease_id"]
    held = {**AUTH, "X-Lease-Id": lease_id}
    barrier = threading.Barrier(8)

    def command(n):
        barrier.wait()
        headers = held if n % 2 == 0 else {**AUTH, "X-Lease-Id": f"guess-{n}"}
        return n, client.patch("/api/controller/gains", json={"kp": 3.0 + n / 10}, headers=headers)

    try:
        with ThreadPoolExecutor(8) as pool:
            results = list(pool.map(command, range(8)))
    finally:
        client.delete("/api/lease", headers=held)
    assert all((r.status_code == 200) == (n % 2 == 0) for n, r in results)
    assert all(r.status_code == 409 for n, r in results if n % 2)
    kp = client.get("/api/controller").json()["gains"]["kp"]
    assert kp in {3.0 + n / 10 for n in range(0, 8, 2)}
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)
