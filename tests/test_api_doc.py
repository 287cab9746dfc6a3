"""API.md's facts checked against the live API, so the document cannot drift: the controller
list and ranges, the run's keys, the request example, the 422 bodies it promises (strict
types, `errors` never empty, the payload refusal naming the plant) and imported runs'
metrics. One app for the module (a real worker on the simulator)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from test_api import AUTH, finished_run, make_client, wait_for

API_MD = (Path(__file__).resolve().parents[1] / "backend" / "app" / "API.md").read_text()
CSV = "t,reference,angle,speed,base_strain,second_strain,effort\n" + "".join(
    f"{i * 0.003:.3f},0.1,0.0,0.0,0.0,0.0,0.0\n" for i in range(50)
)


def after(marker: str) -> str:
    """The text of API.md from `marker` on."""
    assert marker in API_MD, marker
    return API_MD[API_MD.index(marker) :]


def first_json_block(text: str) -> str:
    return text.split("```json\n", 1)[1].split("```", 1)[0]


def keys(value) -> set[str]:
    """Every key of a JSON value, at any depth."""
    if isinstance(value, dict):
        return set(value) | {k for v in value.values() for k in keys(v)}
    if isinstance(value, list):
        return {k for v in value for k in keys(v)}
    return set()


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("api-doc")) as test_client:
        yield test_client


def test_the_controller_list_is_the_apis(client):
    listed = re.search(r"→ `\[\{\"type\".*?for `([a-z, ]+)`", after("`GET /api/controllers`"), re.S)
    live = [c["type"] for c in client.get("/api/controllers").json()]
    assert listed is not None and listed.group(1).split(", ") == live


def test_the_documented_gain_range_is_the_apis(client):
    example = re.search(
        r'"type": "(\w+)", "gains": \{"(\w+)": \{"default": ([\d.]+), "min": ([\d.]+),\s*"max": '
        r"([\d.]+)\}",
        after("`GET /api/controllers`"),
    )
    assert example is not None
    kind, gain, *documented = example.groups()
    live = next(c for c in client.get("/api/controllers").json() if c["type"] == kind)
    ranges = live["gains"][gain]
    assert [ranges["default"], ranges["min"], ranges["max"]] == [float(v) for v in documented]


def test_the_run_request_example_runs_and_its_run_has_the_documented_keys(client):
    body = json.loads(first_json_block(after("`POST /api/runs`\n")))
    response = client.post("/api/runs", json=body, headers=AUTH)
    assert response.status_code == 201, response.text
    run_id = response.json()["id"]
    patched = client.patch("/api/controller/gains", json={"kp": 3.0}, headers=AUTH)
    assert patched.status_code == 200, patched.text  # a gain change for `gain_changes`
    client.post(f"/api/runs/{run_id}/stop", headers=AUTH)
    run = finished_run(client, run_id)
    documented = set(re.findall(r'"(\w+)":', first_json_block(after("A run (`GET /api/runs/"))))
    assert documented - keys(run) == set()


NOT_NUMBERS = [True, False, "5", "1.5", [1.0], {"s": 1}]
NOT_FLAGS = [1, 0, "true", "false", [True]]
WRONG_TYPES = [
    ("/api/runs", {"duration_s": None}, "duration_s", NOT_NUMBERS),
    (
        "/api/runs",
        {"duration_s": 1.0, "reference": {"amplitude_deg": None}},
        "reference",
        NOT_NUMBERS,
    ),
    ("/api/runs", {"duration_s": 1.0, "payload_g": None}, "payload_g", NOT_NUMBERS),
    ("/api/runs", {"duration_s": 1.0, "home_first": None}, "home_first", NOT_FLAGS),
    ("/api/design/lqr", {"R": None}, "R", NOT_NUMBERS),
    ("/api/design/pd-surface", {"kp_points": None}, "kp_points", NOT_NUMBERS),
    ("/api/benchmark", {"seeds": None}, "seeds", NOT_NUMBERS),
]


def filled(spec: dict, value) -> dict:
    """`spec` with `value` where it has None."""
    return {
        k: filled(v, value) if isinstance(v, dict) else value if v is None else v
        for k, v in spec.items()
    }


@pytest.mark.parametrize(
    ("path", "body", "field", "value"),
    [(p, b, f, v) for p, b, f, values in WRONG_TYPES for v in values],
)
def test_a_value_of_the_wrong_json_type_is_refused_naming_it(client, path, body, field, value):
    """A number is a JSON number and a flag a JSON boolean: `true` is not 1 s, "5" not 5."""
    sent = filled(body, value)
    runs_before = client.get("/api/runs").json()["total"]
    response = client.post(path, json=sent, headers=AUTH)
    assert response.status_code == 422, (sent, response.text)
    error = response.json()
    assert error["field"].startswith(field) and error["errors"], error
    assert client.get("/api/runs").json()["total"] == runs_before


@pytest.mark.parametrize(
    ("path", "body", "field"),
    [
        ("/api/controller/preflight", {"type": "pd", "kp": 25.0}, "kp"),
        ("/api/controller/preflight", {"type": "pd", "kp": -1.0}, "kp"),
        ("/api/controller/preflight", {"type": "pid", "gamma": 1.0}, "gamma"),
        ("/api/runs", {"duration_s": 1.0, "controller": {"type": "pd", "kd": 99}}, "controller.kd"),
        ("/api/runs", {"duration_s": 1.0, "controller": {"type": "nope"}}, "controller.type"),
    ],
)
def test_a_range_422_lists_the_bad_value(client, path, body, field):
    response = client.post(path, json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    error = response.json()
    assert error["field"] == field
    assert [e["loc"] for e in error["errors"]] == [field.split(".")], error
    assert error["errors"][0]["msg"] in error["detail"]


def test_an_imported_run_has_no_requested_duration(client):
    response = client.post(
        "/api/runs/import?label=doc",
        content=CSV,
        headers=AUTH | {"content-type": "text/csv"},
    )
    assert response.status_code == 201, response.text
    metrics = response.json()["metrics"]
    assert "iae" in metrics and not {"duration_s", "complete"} & set(metrics)


def test_the_payload_refusal_names_the_plant_put_chose(client):
    """Runs last: it switches the plant (a worker restart)."""
    response = client.put("/api/plant", json={"model": "thesis:380"}, headers=AUTH)
    assert response.status_code == 200, response.text
    wait_for(lambda: client.get("/api/status").json()["worker_alive"], what="the new worker")
    response = client.post("/api/runs", json={"duration_s": 1.0, "payload_g": 0}, headers=AUTH)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert "thesis:380" in detail and "380 g" in detail and "FLEXLAB_SIM_PAYLOAD_G" not in detail
    assert client.get("/api/status").json()["active_run"] is None
