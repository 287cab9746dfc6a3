"""Commissioning on the real app (worker process on the simulator with a payload the procedure
is not told, SQLite, the process pool): a commissioning over REST end to end -
completed with every result, its model offered as commissioned:<id>, its controller used,
its report self-contained, its verification untouched by gain changes refused meanwhile;
the rig it holds (every mutating route of the OpenAPI refused but the exempt ones); the
cancel (zero current, nothing stored); a step the quality gate rejects; the 409s; bad
input; the list.

The plans are the procedure's, shorter (`FAST`, the service's `overrides`). The simulator
runs at "max": a commissioning's result is the same at any speed; the cancel, which must
find its friction step in progress, switches to real time for itself."""

import re
import time

import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from sqlmodel import Session
from test_api import AUTH, TOKEN, wait_for

from backend.app.deps import RESERVATION_EXEMPT
from backend.app.main import create_app, prepare_database
from backend.app.routes.commissioning import RESULT_KEYS
from backend.app.settings import Settings
from backend.storage.commissionings import Commissioning, create_commissioning
from hardware.params import PAYLOADS

PAYLOAD_G = 150
FAST = {
    "friction": {"rate_a_per_s": 0.3},  # the procedure's ramps 3x as fast: 10 s
    "rigid": {"periods": 1, "settle_periods": 0},  # Algorithm I: one 10 s period
}
"""Shorter plans than the procedure's (its accuracy targets are cm-proc's offline tests):
about 45 s of rig time for a whole commissioning instead of about 80."""
START = {"payload_label": "150 g cup", "verify_step_deg": 60.0}
READING = {"GET", "HEAD", "OPTIONS"}
HELD = {
    ("PUT", "/api/controller"),
    ("PATCH", "/api/controller/gains"),
    ("POST", "/api/runs"),
    ("POST", "/api/runs/{run_id}/stop"),
    ("DELETE", "/api/runs/{run_id}"),
    ("POST", "/api/estop/reset"),
    ("POST", "/api/home"),
    ("POST", "/api/identifications"),
    ("POST", "/api/identifications/{identification_id}/cancel"),
    ("POST", "/api/identifications/{identification_id}/accept"),
    ("PUT", "/api/plant"),
    ("PUT", "/api/twin"),
    ("POST", "/api/commissioning"),
    ("POST", "/api/commissioning/{commissioning_id}/use"),
}
"""The routes a commissioning holding the rig refuses: each could change what the rig does
or what the commissioning works on (its runs, its identifications, the analysis model)."""
EXEMPT = {
    ("POST", "/api/estop"),
    ("POST", "/api/commissioning/{commissioning_id}/cancel"),
    ("POST", "/api/lease"),
    ("DELETE", "/api/lease"),
    ("POST", "/api/token"),
    ("POST", "/api/controller/preflight"),
    ("POST", "/api/design/pd-surface"),
    ("POST", "/api/design/lqr"),
    ("POST", "/api/analysis/margins"),
    ("POST", "/api/benchmark"),
    ("POST", "/api/presets"),
    ("DELETE", "/api/presets"),
    ("DELETE", "/api/presets/{preset_id}"),
    ("POST", "/api/runs/import"),
}
"""The mutating routes it lets through: the E-stop, its own cancel, the lease, the token's
check, computations on models, stored gain sets, imports."""


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("commissioning")
    settings = Settings(
        database_url=f"sqlite:///{tmp / 'flexlab.db'}",
        operator_token=TOKEN,
        data_dir=tmp,
        realtime=False,
        sim_payload_g=PAYLOAD_G,
        sim_speed="max",
    )
    with TestClient(create_app(settings)) as test_client:
        test_client.app.state.commissionings.overrides = FAST
        test_client.app.state.jobs.pool.submit(int)  # the pool starts while the arm moves
        yield test_client


def commissioning(client, commissioning_id):
    return client.get(f"/api/commissioning/{commissioning_id}").json()


def finished(client, commissioning_id, timeout_s=300.0):
    """The commissioning once it ended, and every (step, fraction) seen on the way; one
    that does not end in time is cancelled (the next tests find the rig free)."""
    seen = []

    def done():
        body = commissioning(client, commissioning_id)
        seen.append((body["step"], body["progress"]["fraction"]))
        return body if body["status"] != "running" else None

    try:
        return wait_for(done, timeout_s, f"commissioning {commissioning_id}"), seen
    except AssertionError:
        client.post(f"/api/commissioning/{commissioning_id}/cancel", headers=AUTH)
        raise AssertionError(f"commissioning {commissioning_id} still at {seen[-1]}") from None


def start(client, body=START):
    response = client.post("/api/commissioning", json=body, headers=AUTH)
    assert response.status_code == 202, response.text
    assert set(response.json()) == {"id"}
    return response.json()["id"]


def model_ids(client):
    return {m["id"] for m in client.get("/api/models").json()}


def routes(client, reading=False):
    """(method, path) of every route of the app's OpenAPI: the mutating ones, or the reading."""
    paths = client.app.openapi()["paths"]
    found = {(m.upper(), path) for path, methods in paths.items() for m in methods}
    return {(m, path) for m, path in found if (m in READING) == reading}


def assert_the_rig_is_held(client, commissioning_id):
    """While the commissioning holds the rig, every mutating route of the OpenAPI answers a
    body no route takes (so an exempt one refuses it as bad input, changing nothing): the
    HELD ones 409 naming the commissioning before they look at it, the EXEMPT ones not; each
    401 without the token first; no reading route refuses."""
    held = f"commissioning {commissioning_id} is running"
    for method, path in sorted(routes(client)):
        url = re.sub(r"\{\w+\}", "0", path)
        response = client.request(method, url, json=[], headers=AUTH)
        refused = response.status_code == 409 and held in response.json()["detail"]
        assert refused == ((method, path) in HELD), (method, path, response.text)
        assert refused or response.status_code in (204, 400, 422), (method, path, response.text)
        assert client.request(method, url, json=[]).status_code == 401, (method, path)
    for method, path in routes(client, reading=True):
        response = client.request(method, re.sub(r"\{\w+\}", "0", path))
        assert response.status_code != 409, (method, path, response.text)


def test_every_mutating_route_is_classified_held_or_exempt(client):
    """A new mutating route fails here until it is classified (HELD, or EXEMPT and in the
    app's RESERVATION_EXEMPT); no route outside the OpenAPI mutates."""
    assert routes(client) == HELD | EXEMPT
    assert RESERVATION_EXEMPT == EXEMPT
    hidden = [r for r in client.app.routes if isinstance(r, APIRoute) and not r.include_in_schema]
    assert hidden and all(r.methods <= READING for r in hidden)


def test_a_commissioning_completes_stores_its_model_and_its_controller_can_be_used(client):
    """At "max" (its rig time ~45 s); the gain changes refused while it holds the rig: the
    cancel's test (in real time), where they are sure to arrive in time."""
    began = time.monotonic()
    commissioning_id = start(client)
    body, seen = finished(client, commissioning_id)
    wall_s = time.monotonic() - began
    assert body["status"] == "completed", body["reason"]
    assert body["reason"] is None and body["ended_at"] is not None
    assert body["progress"]["fraction"] == 1.0 and body["progress"]["eta_s"] is None
    fractions = [f for _, f in seen]  # a step may pass between two polls at max
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    results = body["results"]
    assert set(results) >= set(RESULT_KEYS)
    assert all(results[key] is not None for key in RESULT_KEYS)
    model_id = f"commissioned:{commissioning_id}"
    assert results["model_id"] == model_id
    assert client.get("/api/twin").json()["model"] == model_id  # the twin follows it
    # The procedure found the payload it was not told: G_R's b1 near Table 2-1's.
    assert results["rigid"]["b1"] == pytest.approx(PAYLOADS[PAYLOAD_G].rigid.b1, rel=0.15)
    assert {"base_modes", "second_modes"} <= set(results["strain"])
    assert results["controller"]["type"] and results["controller"]["gains"]
    for key in ("predicted", "measured"):
        signals = results[key]["signals"]
        assert 0 < len(signals["t"]) <= 1000 and len(signals["angle"]) == len(signals["t"])
    assert set(results["agreement"]) >= {"angle_rms_deg", "angle_max_deg", "within_target"}
    # Rig time: the steps' own (each identification's experiment, homing, the run).
    steps = results["steps"]
    assert body["rig_time_s"] == pytest.approx(
        sum(s["rig_time_s"] for s in steps.values()), rel=0.05
    )
    assert 30.0 < body["rig_time_s"] <= 120.0
    for step in ("friction", "rigid", "strain"):
        identification = client.get(
            f"/api/identifications/{results[step]['identification_id']}"
        ).json()
        assert identification["status"] == "completed"
        assert identification["payload_label"] == START["payload_label"]
    run = client.get(f"/api/runs/{steps['verification']['run_id']}").json()
    assert "verification" in run["label"] and run["home_first"] and run["status"] == "completed"
    assert run["gain_changes"] == []
    assert run["controller_type"] == results["controller"]["type"]
    print(
        f"commissioning over REST ({PAYLOAD_G} g, FAST plans): wall {wall_s:.1f} s,"
        f" rig {body['rig_time_s']:.1f} s;"
        f" steps { ({k: round(v['rig_time_s'], 1) for k, v in steps.items()}) };"
        f" agreement {results['agreement']}"
    )

    # The model, stored as the procedure assembled it, offered by /api/models.
    model = body["model"]
    assert model["id"] == model_id and model["source"] == "commissioned"
    assert model["label"] == START["payload_label"] and model["payload_g"] is None
    assert model["rigid"]["b1"] == pytest.approx(results["rigid"]["b1"])
    assert set(model["identifications"]) == {"rigid", "strain", "friction"}
    assert model_id in model_ids(client)
    assert client.get(f"/api/models/{model_id}").json()["rigid"] == model["rigid"]

    # "Use this controller": the designed controller becomes the live one.
    used = client.post(f"/api/commissioning/{commissioning_id}/use", headers=AUTH)
    assert used.status_code == 200, used.text
    live = client.get("/api/controller").json()
    assert live["type"] == results["controller"]["type"]
    for name, value in results["controller"]["gains"].items():
        assert live["gains"][name] == pytest.approx(value), name
    assert used.json()["controller"] == live

    # The report: one self-contained HTML file.
    report = client.get(f"/api/commissioning/{commissioning_id}/report")
    assert report.status_code == 200 and report.headers["content-type"].startswith("text/html")
    assert (
        report.headers["content-disposition"]
        == f'attachment; filename="commissioning-{commissioning_id}.html"'
    )
    text = report.text
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", text)  # nothing fetched
    assert "Plotly.newPlot" in text and len(text) > 3_000_000  # plotly.min.js inlined
    for table in ("Table 2-1", "Table 2-2", "Table 2-3", "Eq 2-19", "Pre-flight", "Agreement"):
        assert table in text
    assert 'id="figure-angle"' in text and f"the thesis's {PAYLOAD_G} g payload" in text


@pytest.fixture
def real_time(client):
    """The simulator in real time for one test, then at "max" again."""
    assert client.put("/api/plant", json={"speed": 1}, headers=AUTH).status_code == 200
    yield
    assert client.put("/api/plant", json={"speed": "max"}, headers=AUTH).status_code == 200


def test_cancel_during_friction_zeroes_the_current_and_stores_no_model(client, real_time):
    commissioning_id = start(client)
    busy = client.post("/api/commissioning", json=START, headers=AUTH)
    assert busy.status_code == 409
    assert f"commissioning {commissioning_id} is running" in busy.json()["detail"]
    wait_for(
        lambda: (
            commissioning(client, commissioning_id)["step"] == "friction"
            and client.get("/api/status").json()["experiment"]
        ),
        30.0,
        "the friction experiment",
    )
    identification_id = client.get("/api/status").json()["experiment"]["identification_id"]
    # The rig is the commissioning's between and during its steps: another client's run,
    # homing, experiment or plant switch is refused naming it.
    held = f"commissioning {commissioning_id} is running"
    for method, path, body in (
        ("post", "/api/runs", {"controller": {"type": "pd"}, "duration_s": 1.0}),
        ("post", "/api/home", None),
        ("post", "/api/identifications", {"kind": "friction", "peak_a": 0.5, "rate_a_per_s": 0.1}),
        ("put", "/api/plant", {"model": "thesis:380"}),
    ):
        refused = getattr(client, method)(path, json=body, headers=AUTH)
        assert refused.status_code == 409 and held in refused.json()["detail"], (path, refused.text)
    assert_the_rig_is_held(client, commissioning_id)
    response = client.post(f"/api/commissioning/{commissioning_id}/cancel", headers=AUTH)
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["status"] == "cancelled" and body["step"] == "friction"
    assert body["reason"] and body["model"] is None and body["ended_at"] is not None
    assert body["results"]["model_id"] is None
    identification = client.get(f"/api/identifications/{identification_id}").json()
    assert identification["status"] == "cancelled"
    # Zero current: the experiment ended disabled; every sample since says effort 0.
    status = wait_for(lambda: (s := client.get("/api/status").json())["enabled"] is False and s)
    assert status["active_run"] is None and status["experiment"] is None
    worker = client.app.state.lab.worker
    since = worker.write_index
    wait_for(lambda: worker.write_index > since + 20, what="20 more ticks")
    assert not worker.read_samples(since).column("effort").any()
    assert f"commissioned:{commissioning_id}" not in model_ids(client)
    again = client.post(f"/api/commissioning/{commissioning_id}/cancel", headers=AUTH)
    assert again.status_code == 409 and "cancelled, not running" in again.json()["detail"]
    use = client.post(f"/api/commissioning/{commissioning_id}/use", headers=AUTH)
    assert use.status_code == 409
    report = client.get(f"/api/commissioning/{commissioning_id}/report")
    assert report.status_code == 200 and "cancelled" in report.text
    assert client.post("/api/home", headers=AUTH).status_code == 200  # the rig is free again


def test_a_commissioning_cancelled_midway_records_what_ran_and_offers_nothing(client):
    """Cancelled during the rigid identification (the friction one completed): each step
    that ran keeps its rig time and its identification / run links, the cancelled one
    included, and none of its identifications is offered as a model."""
    body = {**START, "payload_label": "150 g cup cancel test"}
    commissioning_id = start(client, body)

    def rigid_running():
        experiment = client.get("/api/status").json()["experiment"]
        step = commissioning(client, commissioning_id)["step"]
        return step == "rigid" and experiment and experiment["elapsed_s"] > 2.0 and experiment

    experiment = wait_for(rigid_running, 120.0, "the rigid experiment's first 2 s")
    response = client.post(f"/api/commissioning/{commissioning_id}/cancel", headers=AUTH)
    assert response.status_code == 200, response.text
    ended = response.json()
    assert ended["status"] == "cancelled" and ended["step"] == "rigid"
    steps = ended["results"]["steps"]
    friction, rigid = steps["friction"], steps["rigid"]
    assert friction["status"] == "completed" and friction["identification_id"] is not None
    assert friction["run_id"] is not None and friction["rig_time_s"] > 5.0
    assert rigid["status"] == "cancelled"
    assert rigid["identification_id"] == experiment["identification_id"]
    assert rigid["run_id"] == experiment["run_id"]
    assert rigid["rig_time_s"] >= experiment["elapsed_s"]
    ran = client.get(f"/api/runs/{rigid['run_id']}").json()
    assert rigid["rig_time_s"] >= ran["timing"]["ticks"] * 0.003 - 1e-9  # its homing and ticks
    assert ended["rig_time_s"] == pytest.approx(sum(s["rig_time_s"] for s in steps.values()))
    models = model_ids(client)
    assert not any("cancel test" in model for model in models), models
    assert client.put("/api/twin", json={"model": f"identified:{body['payload_label']}"},
                      headers=AUTH).status_code == 422  # fmt: skip


def test_a_step_the_quality_gate_rejects_fails_the_commissioning_with_its_reason(client):
    service = client.app.state.commissionings
    service.overrides = {**FAST, "multisine": {"min_fit_percent": 99.99}}  # no fit is that good
    try:
        commissioning_id = start(client)
        body, _ = finished(client, commissioning_id)
    finally:
        service.overrides = FAST
    assert body["status"] == "failed"
    assert "rejected by the quality gate" in body["reason"], body["reason"]
    assert body["model"] is None and body["results"]["model_id"] is None
    assert body["results"]["controller"] is None and body["results"]["measured"] is None
    assert f"commissioned:{commissioning_id}" not in model_ids(client)
    rejected = client.get("/api/identifications", params={"status": "rejected"}).json()
    assert rejected["total"] >= 1
    print(f"rejected: {body['reason']} after {body['rig_time_s']:.1f} s of rig time")


def test_409_while_a_run_an_identification_is_active_or_the_estop_latched(client):
    before = client.get("/api/commissioning").json()["total"]
    run = client.post(
        "/api/runs", json={"controller": {"type": "pd"}, "duration_s": 30.0}, headers=AUTH
    ).json()
    refused = client.post("/api/commissioning", json=START, headers=AUTH)
    assert refused.status_code == 409 and f"run {run['id']} is active" in refused.json()["detail"]
    client.post(f"/api/runs/{run['id']}/stop", headers=AUTH)
    wait_for(lambda: not client.get("/api/status").json()["holding"], what="the hold to end")

    friction = {"kind": "friction", "peak_a": 0.5, "rate_a_per_s": 0.1}
    identification = client.post("/api/identifications", json=friction, headers=AUTH).json()
    refused = client.post("/api/commissioning", json=START, headers=AUTH)
    assert refused.status_code == 409
    assert f"identification {identification['id']} is running" in refused.json()["detail"]
    client.post(f"/api/identifications/{identification['id']}/cancel", headers=AUTH)

    assert client.post("/api/estop", json={"reason": "test"}, headers=AUTH).status_code == 200
    refused = client.post("/api/commissioning", json=START, headers=AUTH)
    assert refused.status_code == 409 and "E-stop latched" in refused.json()["detail"]
    assert client.post("/api/estop/reset", headers=AUTH).status_code == 200
    assert client.get("/api/commissioning").json()["total"] == before
    assert client.post("/api/commissioning", json=START).status_code == 401


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({}, "payload_label"),
        ({"payload_label": ""}, "payload_label"),
        ({"payload_label": "   "}, "payload_label"),
        ({"payload_label": "x" * 101}, "payload_label"),
        ({"payload_label": "cup", "verify_step_deg": 4.9}, "verify_step_deg"),
        ({"payload_label": "cup", "verify_step_deg": -121}, "verify_step_deg"),
        ({"payload_label": "cup", "verify_step_deg": 0}, "verify_step_deg"),
        ({"payload_label": "cup", "verify_step_deg": "far"}, "verify_step_deg"),
        ({"payload_label": "cup", "payload_g": 150}, "payload_g"),
    ],
)
def test_bad_input_names_the_field_and_starts_nothing(client, body, field):
    before = client.get("/api/commissioning").json()["total"]
    response = client.post("/api/commissioning", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field
    assert client.get("/api/commissioning").json()["total"] == before


def test_the_list_is_newest_first_and_pages(client):
    listed = client.get("/api/commissioning").json()
    assert listed["total"] >= 3 and listed["limit"] == 50 and listed["offset"] == 0
    ids = [item["id"] for item in listed["items"]]
    assert ids == sorted(ids, reverse=True)
    statuses = {item["status"] for item in listed["items"]}
    assert {"completed", "cancelled", "failed"} <= statuses
    completed = next(item for item in listed["items"] if item["status"] == "completed")
    assert "signals" not in completed["results"]["measured"]  # GET one for the signals
    assert "signals" in commissioning(client, completed["id"])["results"]["measured"]
    page = client.get("/api/commissioning", params={"limit": 1, "offset": 1}).json()
    assert [item["id"] for item in page["items"]] == ids[1:2]
    only = client.get("/api/commissioning", params={"status": "cancelled"}).json()
    assert only["items"] and all(item["status"] == "cancelled" for item in only["items"])
    assert client.get("/api/commissioning", params={"limit": 0}).status_code == 422
    assert client.get("/api/commissioning/999999").status_code == 404
    assert client.post("/api/commissioning/999999/cancel", headers=AUTH).status_code == 404
    assert client.get("/api/commissioning/999999/report").status_code == 404


def test_a_commissioning_a_crash_left_running_is_failed_at_the_next_start(tmp_path):
    url = f"sqlite:///{tmp_path / 'crashed.db'}"
    engine = prepare_database(url)
    with Session(engine) as session:
        row = create_commissioning(session, Commissioning(payload_label="cup", verify_step_deg=100))
        left_running = row.id
    engine.dispose()
    engine = prepare_database(url)  # what the lifespan does at start-up
    with Session(engine) as session:
        row = session.get(Commissioning, left_running)
        assert row.status == "failed" and row.reason == "interrupted: flexlab restarted"
        assert row.ended_at is not None and row.model is None
    engine.dispose()
