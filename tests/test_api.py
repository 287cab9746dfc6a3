"""The REST API against the real app: a real worker process on the simulator, SQLite in a
temporary folder. One app for the module; waits on the worker are bounded polls."""

import io
import time

import numpy as np
import pytest
import scipy.io
from fastapi.testclient import TestClient

from backend.app.main import create_app
from backend.app.settings import Settings
from backend.control.registry import CONTROLLERS

TOKEN = "test-operator-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
CHANNELS = ["t", "reference", "angle", "speed", "base_strain", "second_strain", "effort"]
RUN = {
    "controller": {"type": "pd", "kp": 2.9, "kd": 1.4},
    "reference": {"type": "step", "amplitude_deg": 20.0},
    "duration_s": 0.3,
    "label": "api step",
    "tags": ["api", "step"],
}


def make_client(tmp_path, database_url=None, **settings_fields):
    settings = Settings(
        **{
            "database_url": database_url or f"sqlite:///{tmp_path / 'flexlab.db'}",
            "operator_token": TOKEN,
            "data_dir": tmp_path,
            "realtime": False,
            **settings_fields,
        }
    )
    return TestClient(create_app(settings))


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("api")) as test_client:
        yield test_client


def wait_for(predicate, timeout_s=15.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)
    return value


def finished_run(client, run_id):
    """The stored run once it ended and the end hold is over (the lab is back in
    the state the run found)."""

    def ended():
        run = client.get(f"/api/runs/{run_id}").json()
        return run if run["status"] != "running" else None

    run = wait_for(ended, what=f"run {run_id} to end")
    wait_for(lambda: not client.get("/api/status").json()["holding"], what="the hold to end")
    return run


def start_run(client, body=RUN, headers=AUTH):
    response = client.post("/api/runs", json=body, headers=headers)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def test_health_and_status_fields(client):
    assert client.get("/api/health").json() == {
        "status": "ok",
        "worker_alive": True,
        "database": "ok",
    }
    status = client.get("/api/status").json()
    assert status["backend"] == "sim" and status["worker_alive"] and not status["estop"]
    assert status["controller"]["type"] == "pd" and status["active_run"] is None
    assert set(status["timing"]) == {
        "lateness_p50_ms",
        "lateness_p99_ms",
        "lateness_max_ms",
        "overruns",
        "ticks",
    }
    assert status["lease"] == {"held": False, "expires_in_s": None}


def test_every_mutating_route_needs_the_token(client):
    paths = client.get("/openapi.json").json()["paths"]
    mutating = [
        (method.upper(), path)
        for path, operations in paths.items()
        for method in operations
        if method != "get"
    ]
    assert len(mutating) >= 11
    before = client.get("/api/status").json()
    for method, path in mutating:
        url = path.replace("{run_id}", "1").replace("{preset_id}", "1")
        for headers in ({}, {"Authorization": "Bearer wrong-token"}):
            response = client.request(method, url, json={}, headers=headers)
            assert response.status_code == 401, (method, path, response.text)
            assert response.headers["www-authenticate"] == "Bearer"
    after = client.get("/api/status").json()
    assert after["controller"] == before["controller"] and not after["estop"]


def test_run_lifecycle_signals_in_three_formats_and_delete(client):
    run_id = start_run(client)
    run = finished_run(client, run_id)
    assert run["status"] == "completed" and run["label"] == "api step"
    assert run["controller_type"] == "pd" and run["gains"]["kp"] == 2.9
    assert run["reference"] == {"type": "step", "amplitude_deg": 20.0, "period_s": None}
    assert run["payload_g"] == 0 and run["backend"] == "sim"
    assert run["metrics"]["peak_current_a"] > 0 and run["timing"]["ticks"] == 101
    signals = client.get(f"/api/runs/{run_id}/signals").json()
    assert list(signals)[: len(CHANNELS)] == CHANNELS  # then the twin's predicted channels
    assert {len(v) for v in signals.values()} == {101}
    # t from the first sample, on the 3 ms grid (a loaded machine may skip a deadline: the
    # loop never catches up, so a step of 6 ms is a skipped slot, counted as an overrun).
    steps = np.diff(signals["t"]) / 0.003
    assert signals["t"][0] == 0.0 and (steps >= 0.999).all()
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-4)
    assert signals["reference"][0] == pytest.approx(np.radians(20.0), rel=1e-6)

    csv = client.get(f"/api/runs/{run_id}/signals?format=csv")
    assert csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.splitlines()
    assert lines[0].startswith(",".join(CHANNELS) + ",predicted_") and len(lines) == 102
    table = np.loadtxt(io.StringIO(csv.text), delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 2], signals["angle"], rtol=1e-6)

    mat = scipy.io.loadmat(io.BytesIO(client.get(f"/api/runs/{run_id}/signals?format=mat").content))
    np.testing.assert_allclose(mat["effort"].ravel(), signals["effort"], rtol=1e-6)

    bad = client.get(f"/api/runs/{run_id}/signals?format=xls")
    assert bad.status_code == 422 and bad.json()["field"] == "format"
    assert client.delete(f"/api/runs/{run_id}", headers=AUTH).status_code == 204
    assert client.get(f"/api/runs/{run_id}").status_code == 404
    assert client.get(f"/api/runs/{run_id}/signals").status_code == 404
    assert client.delete(f"/api/runs/{run_id}", headers=AUTH).status_code == 404


def test_a_second_run_while_one_executes_is_409_and_stop_stores_it_stopped(client):
    run_id = start_run(client, {**RUN, "duration_s": 60.0, "label": "long"})
    status = client.get("/api/status").json()
    assert status["active_run"] == {"id": run_id, "label": "long", "duration_s": 60.0}
    busy = client.post("/api/runs", json=RUN, headers=AUTH)
    assert busy.status_code == 409 and f"run {run_id} is active" in busy.json()["detail"]
    assert client.delete(f"/api/runs/{run_id}", headers=AUTH).status_code == 409
    stopped = client.post(f"/api/runs/{run_id}/stop", headers=AUTH)
    assert stopped.status_code == 200 and stopped.json()["status"] == "stopped"
    assert client.post(f"/api/runs/{run_id}/stop", headers=AUTH).status_code == 409


def test_runs_filter_and_paginate(client):
    for label, tags in (("filter pd one", ["x"]), ("filter pd two", ["y"])):
        finished_run(
            client, start_run(client, {**RUN, "duration_s": 0.03, "label": label, "tags": tags})
        )
    # An LQR with a K predicted stable, whatever its observer (the difference and Kalman
    # observers' thesis LQR is predicted unstable).
    stable_lqr = {"type": "lqr", "K": [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
    lqr = {**RUN, "controller": stable_lqr, "duration_s": 0.03, "label": "filter lqr"}
    finished_run(client, start_run(client, lqr))

    def labels(query):
        page = client.get(f"/api/runs?{query}").json()
        return [run["label"] for run in page["items"]], page["total"]

    assert labels("label=filter") == (["filter lqr", "filter pd two", "filter pd one"], 3)
    assert labels("label=filter&controller=pd") == (["filter pd two", "filter pd one"], 2)
    assert labels("label=filter&tag=x") == (["filter pd one"], 1)
    assert labels("label=filter&limit=1&offset=1") == (["filter pd two"], 3)
    assert labels("label=filter&status=completed")[1] == 3
    bad = client.get("/api/runs?limit=0")
    assert bad.status_code == 422 and bad.json()["field"] == "limit"
    assert "limit" in bad.json()["detail"]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"duration_s": -1}, "duration_s"),
        ({"duration_s": None}, "duration_s"),
        ({"controller": {"type": "pd", "kp": -1}}, "controller.kp"),
        ({"controller": {"type": "pd", "ki": 1}}, "controller.ki"),
        ({"controller": {"type": "pd", "kp": "fast"}}, "controller.kp"),
        ({"controller": {"type": "nope"}}, "controller.type"),
        ({"reference": {"type": "square", "amplitude_deg": 10}}, "reference"),
        ({"reference": {"type": "ramp"}}, "reference.type"),
        ({"payload_g": 380}, "payload_g"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_bad_run_requests_name_the_field_and_change_nothing(client, change, field):
    before = client.get("/api/status").json()
    total = client.get("/api/runs").json()["total"]
    response = client.post("/api/runs", json={**RUN, **change}, headers=AUTH)
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["field"] == field and field.split(".")[-1] in body["detail"]
    after = client.get("/api/status").json()
    assert after["controller"] == before["controller"] and after["active_run"] is None
    assert client.get("/api/runs").json()["total"] == total


def test_a_body_that_is_not_json_is_named_as_the_body(client):
    total = client.get("/api/runs").json()["total"]
    headers = {**AUTH, "Content-Type": "application/json"}
    response = client.post("/api/runs", content=b'{"duration_s": 1,', headers=headers)
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["field"] == "body" and body["detail"].startswith("body: the body is not valid JSON")
    assert client.get("/api/runs").json()["total"] == total


def test_controller_put_and_patch_apply_live(client):
    response = client.put("/api/controller", json={"type": "pid", "kp": 3.0}, headers=AUTH)
    assert response.status_code == 200
    assert response.json() == {
        "type": "pid",
        "gains": {
            "kp": 3.0,
            "kd": 1.2,
            "ki": 1.5,
            "e_window_rad": 0.11,
            "dither_a": 0.0,
            "dither_hz": 11.0,
        },
    }
    patched = client.patch("/api/controller/gains", json={"ki": 2.5}, headers=AUTH).json()
    assert patched["gains"]["ki"] == 2.5 and patched["gains"]["kp"] == 3.0
    assert client.get("/api/status").json()["controller"] == patched | {"K": None}  # no LQR
    assert client.get("/api/controller").json() == patched
    bad = client.patch("/api/controller/gains", json={"kb": 1.0}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["field"] == "kb"
    assert client.get("/api/controller").json() == patched
    entries = {c["type"]: c for c in client.get("/api/controllers").json()}
    catalogue = {name: c["gains"] for name, c in entries.items()}
    assert set(catalogue) == set(CONTROLLERS)
    assert catalogue["pd"]["kp"] == {"default": 2.9, "min": 0.0, "max": 20.0}
    shaper = {"shaper": ["none", "zv", "zvd", "ei"]}  # every controller's
    assert entries["lqr"]["choices"] == {"observer": ["model", "difference", "kalman"], **shaper}
    assert entries["pd"]["choices"] == shaper
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)


def test_gain_change_during_a_run_is_stored_by_tick(client):
    run_id = start_run(client, {**RUN, "duration_s": 60.0})
    client.patch("/api/controller/gains", json={"kp": 3.5}, headers=AUTH)
    client.post(f"/api/runs/{run_id}/stop", headers=AUTH)
    run = client.get(f"/api/runs/{run_id}").json()
    assert [(c["controller_type"], c["gains"]["kp"]) for c in run["gain_changes"]] == [("pd", 3.5)]
    assert run["gain_changes"][0]["tick"] > 0


def test_estop_aborts_refuses_runs_until_reset(client):
    run_id = start_run(client, {**RUN, "duration_s": 60.0})
    status = client.post("/api/estop", json={"reason": "test"}, headers=AUTH).json()
    assert status["estop"] and status["estop_reason"] == "test"
    run = finished_run(client, run_id)
    assert run["status"] == "aborted" and "test" in run["reason"]
    refused = client.post("/api/runs", json=RUN, headers=AUTH)
    assert refused.status_code == 409 and "E-stop" in refused.json()["detail"]
    reset = client.post("/api/estop/reset", headers=AUTH)
    assert reset.status_code == 200 and not reset.json()["estop"]
    finished_run(client, start_run(client, {**RUN, "duration_s": 0.03}))


def test_presets_create_list_conflict_delete(client):
    preset = {"name": "thesis pd", "controller_type": "pd", "gains": {"kp": 2.9, "kd": 1.4}}
    created = client.post("/api/presets", json=preset, headers=AUTH)
    assert created.status_code == 201
    preset_id = created.json()["id"]
    assert client.get("/api/presets").json() == [{**preset, "id": preset_id}]
    assert client.get(f"/api/presets/{preset_id}").json()["name"] == "thesis pd"
    taken = client.post("/api/presets", json=preset, headers=AUTH)
    assert taken.status_code == 409 and "name" in taken.json()["detail"]
    bad = client.post(
        "/api/presets", json={**preset, "name": "b", "gains": {"kp": 99}}, headers=AUTH
    )
    assert bad.status_code == 422 and bad.json()["field"] == "gains.kp"
    assert client.delete(f"/api/presets/{preset_id}", headers=AUTH).status_code == 204
    assert client.get("/api/presets").json() == []
    client.post("/api/presets", json=preset, headers=AUTH)
    missing = client.delete("/api/presets", params={"name": "other"}, headers=AUTH)
    assert missing.status_code == 404 and "'other'" in missing.json()["detail"]
    assert len(client.get("/api/presets").json()) == 1
    assert (
        client.delete("/api/presets", params={"name": "thesis pd"}, headers=AUTH).status_code == 204
    )
    assert client.get("/api/presets").json() == []
    assert client.delete("/api/presets", headers=AUTH).json()["field"] == "name"


def test_the_control_lease_admits_one_operator_until_released(client):
    mine = client.post("/api/lease", headers=AUTH).json()
    lease_id = mine["lease_id"]
    assert mine["expires_in_s"] == 15.0 and client.get("/api/lease").json()["held"]
    theirs = client.post("/api/lease", headers=AUTH)
    assert theirs.status_code == 409 and "lease" in theirs.json()["detail"]
    refused = client.put("/api/controller", json={"type": "pd"}, headers=AUTH)
    assert refused.status_code == 409
    assert client.post("/api/runs", json=RUN, headers=AUTH).status_code == 409
    held = {**AUTH, "X-Lease-Id": lease_id}
    assert client.put("/api/controller", json={"type": "pd"}, headers=held).status_code == 200
    renewed = client.post("/api/lease", headers=held).json()
    assert renewed["lease_id"] == lease_id
    estop = client.post("/api/estop", headers=AUTH)  # E-stop never waits for the lease
    assert estop.status_code == 200
    assert client.post("/api/estop/reset", headers=held).status_code == 200
    assert client.delete("/api/lease", headers=AUTH).status_code == 409
    assert client.delete("/api/lease", headers=held).status_code == 204
    assert client.get("/api/lease").json() == {"held": False, "expires_in_s": None}
    assert client.put("/api/controller", json={"type": "pd"}, headers=AUTH).status_code == 200


def test_static_pages_and_plotly_from_the_package(client):
    plotly_js = client.get("/static/vendor/plotly.min.js")
    assert plotly_js.status_code == 200 and "javascript" in plotly_js.headers["content-type"]
    assert len(plotly_js.content) > 1_000_000
    index = client.get("/")
    assert index.status_code == 200 and "text/html" in index.headers["content-type"]
    assert client.get("/static/index.html").text == index.text
    assert client.get("/docs").status_code == 200
