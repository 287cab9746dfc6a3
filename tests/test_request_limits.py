"""Request bodies and the E-stop at the edges, against the app served by uvicorn on
127.0.0.1 (a real worker on the simulator): a body over FLEXLAB_MAX_UPLOAD_MB is a 413
before anything parses it (by its Content-Length, or counted while a chunked one arrives)
and stores nothing; no error body quotes more than 200 characters of a huge invalid body,
on every route that takes one (enumerated from the OpenAPI); the E-stop reaches the worker
while a large import is being parsed, before the import is answered."""

import re
import socket
import threading
import time

import httpx
import pytest
from test_access import AUTH, served_app

from backend.app.errors import QUOTE_CHARS
from backend.storage.signals import CHANNELS
from backend.worker.ring import FLAG_ESTOP
from bench.bench_estop import run_file_csv

MB = 1_000_000
LIMIT_MB = 20  # the default
QUOTED = "Q"
"""The huge bodies' filler: its longest run in an answer is what the answer quotes."""
HUGE = MB // 4


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    with (
        served_app(tmp_path_factory.mktemp("limits")) as (base_url, app),
        httpx.Client(base_url=base_url, headers=AUTH, timeout=120.0) as client,
    ):
        yield client, app


def runs_stored(client: httpx.Client) -> int:
    return client.get("/api/runs").json()["total"]


def assert_refused_for_size(response: httpx.Response) -> None:
    assert response.status_code == 413, response.text[:500]
    detail = response.json()["detail"]
    assert f"{LIMIT_MB} MB" in detail and "FLEXLAB_MAX_UPLOAD_MB" in detail, detail


def test_a_48_mb_upload_is_413_and_stores_nothing(served):
    client, _ = served
    before = runs_stored(client)
    body = run_file_csv(48)
    assert 49 * MB > len(body) > 47 * MB
    response = client.post("/api/runs/import", content=body, headers={"content-type": "text/csv"})
    assert_refused_for_size(response)
    assert "MB sent" in response.json()["detail"]
    assert runs_stored(client) == before
    assert client.get("/api/health").status_code == 200  # the connection and app carry on


@pytest.mark.parametrize(
    "path,media",
    [("/api/runs/import", "text/csv"), ("/api/runs", "application/json")],
)
def test_a_chunked_body_over_the_limit_is_413_while_it_arrives(served, path, media):
    client, _ = served
    before = runs_stored(client)
    chunk = b"x" * MB

    def chunks():  # no Content-Length: counted as it comes
        for _ in range(LIMIT_MB + 2):
            yield chunk

    response = client.post(path, content=chunks(), headers={"content-type": media})
    assert "content-length" not in response.request.headers
    assert_refused_for_size(response)
    assert runs_stored(client) == before


def test_a_body_at_the_limit_is_not_refused_for_its_size(served):
    client, _ = served
    body = b"t,reference\n" + b"1" * (LIMIT_MB * MB - 20)
    response = client.post("/api/runs/import", content=body, headers={"content-type": "text/csv"})
    assert response.status_code == 422  # judged as a file (a bad header), not refused
    assert response.json()["field"] == "file"


def body_routes(spec: dict) -> list[tuple[str, str, str, dict]]:
    """(method, path, media type, body schema) of every operation that takes a body."""
    routes = []
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            for media, content in operation.get("requestBody", {}).get("content", {}).items():
                routes.append((method.upper(), path, media, content.get("schema", {})))
    return routes


def field_names(schema: dict, spec: dict) -> list[str]:
    """The top-level properties of a body schema ($ref and anyOf followed)."""
    if "$ref" in schema:
        schema = spec["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
    names = list(schema.get("properties", {}))
    for option in schema.get("anyOf", []):
        names += field_names(option, spec)
    return names


def huge_bodies(media: str, fields: list[str]) -> list[bytes]:
    """Invalid bodies of about HUGE characters of QUOTED, in the shapes a message could
    quote: the raw text, every field (and an unknown one) a huge string, a huge list, a
    dict with a huge key; for a file, a huge header and a huge value in a row."""
    q = QUOTED * HUGE
    if media != "application/json":
        header = ",".join(CHANNELS)
        return [
            q.encode(),
            f"{header}\n0,0,0,0,0,0,{q}\n".encode(),
            f"{header},{q}\n0,0,0,0,0,0,0\n".encode(),
            b"MATLAB" + q.encode(),
        ]
    names = [*fields, "kp", q]
    big_list = "[" + ",".join([f'"{QUOTED * 1000}"'] * (HUGE // 1000)) + "]"
    return [
        q.encode(),
        ("{" + ",".join(f'"{n}": "{q}"' for n in names) + "}").encode(),
        ("{" + ",".join(f'"{n}": {big_list}' for n in names) + "}").encode(),
        ("{" + ",".join(f'"{n}": {{"{q}": "{q}"}}' for n in names) + "}").encode(),
        f'["{q}"]'.encode(),
    ]


def longest_run(text: str) -> int:
    return max((len(m) for m in re.findall(f"{QUOTED}+", text)), default=0)


def test_no_error_body_quotes_more_than_200_characters_of_a_huge_body(served):
    client, _ = served
    spec = client.get("/openapi.json").json()
    routes = body_routes(spec)
    assert len(routes) >= 16
    before = client.get("/api/status").json()
    runs_before = runs_stored(client)
    for method, path, media, schema in routes:
        url = re.sub(r"\{[^}]+\}", "1", path)
        for body in huge_bodies(media, field_names(schema, spec)):
            response = client.request(method, url, content=body, headers={"content-type": media})
            where = (method, path, body[:40])
            assert 400 <= response.status_code < 500, (where, response.text[:300])
            assert len(response.content) < 20_000, (where, len(response.content))
            assert longest_run(response.text) <= QUOTE_CHARS, (where, response.text[:400])
    after = client.get("/api/status").json()
    assert after["controller"] == before["controller"] and not after["estop"]
    assert after["active_run"] is None and runs_stored(client) == runs_before


def post_raw(base_url: str, path: str, body: bytes, sent: threading.Event) -> int:
    """POST `body` on a socket of its own; `sent` is set once all of it is sent; the
    answer's status code."""
    host, port = base_url.removeprefix("http://").split(":")
    head = (
        f"POST {path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: {AUTH['Authorization']}\r\n"
        f"Content-Type: text/csv\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n"
    )
    with socket.create_connection((host, int(port)), timeout=120.0) as sock:
        sock.sendall(head.encode() + body)
        sent.set()
        answer = sock.makefile("rb").readline()
    return int(answer.split()[1])


def test_the_estop_reaches_the_worker_while_a_large_import_is_parsed(served):
    client, app = served
    worker = app.state.lab.worker
    body = run_file_csv(19)
    assert LIMIT_MB * MB > len(body) > 18 * MB
    run = {"reference": {"type": "step", "amplitude_deg": 10.0}, "duration_s": 60.0}
    started = client.post("/api/runs", json=run)
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    answered: dict[str, float] = {}
    sent = threading.Event()

    def upload() -> None:
        answered["import_status"] = post_raw(str(client.base_url), "/api/runs/import", body, sent)
        answered["import"] = time.monotonic()

    index = worker.write_index
    uploading = threading.Thread(target=upload)
    uploading.start()
    assert sent.wait(60.0)
    asked = time.monotonic()
    response = client.post("/api/estop", json={"reason": "stop during an upload"})
    answered["estop"] = time.monotonic()
    uploading.join(120.0)
    assert response.status_code == 200 and response.json()["estop"]
    assert answered["import_status"] == 201
    assert answered["estop"] < answered["import"]  # the E-stop did not wait for the import
    assert answered["estop"] - asked < 10.0  # generous: a loaded machine
    flags = worker.read_samples(index).column("flags").astype(int)
    assert (flags & FLAG_ESTOP).any()  # latched in the loop
    deadline = time.monotonic() + 10.0
    while (stored := client.get(f"/api/runs/{run_id}").json())["status"] == "running":
        assert time.monotonic() < deadline  # a real process's store: bounded
        time.sleep(0.05)
    assert stored["status"] == "aborted" and "stop during an upload" in stored["reason"]
    assert client.post("/api/estop/reset").status_code == 200
