"""Trustworthy runs on the real app (a real worker on the simulator): a run uses the gains the
operator set (items 1), says where it started and can start from home (2), experiments
refuse a travel across a soft limit (3), and the pre-flight refuses a predicted-unstable
controller unless forced (4). The REST journeys of the issue are tests here."""

import re
import time

import pytest
from fastapi.testclient import TestClient
from test_api import AUTH, TOKEN, finished_run, make_client, start_run, wait_for
from test_worker_homing import START_READING_DEG

from backend.app.main import create_app
from backend.app.settings import Settings
from backend.control.homing import HOME_SPEED_RAD_S

STILL = {"reference": {"type": "step", "amplitude_deg": 0.0}, "duration_s": 0.03}
DIFFERENCE_LQR = {"type": "lqr", "observer": "difference"}
"""The thesis's LQR with backward differences: predicted unstable on the full 0 g model."""
"""A short run that holds the arm where it is (0 deg): its end hold is over at once."""
STABLE_LQR_K = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
"""An LQR gain predicted stable on thesis:0 (the thesis's K is not, on the full model)."""
SWEEP_RUN_S = 1.0
"""The sweep's runs: the arm is near 100 deg by then and the end hold stills it there, so
each next homing starts from ~100 deg as in the issue's 3 s runs."""


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("run-semantics")) as test_client:
        yield test_client


def live(client):
    return client.get("/api/controller").json()


def move_to(client, angle_deg):
    """Drive the arm to `angle_deg` with the live PD and wait until the hold has stilled it
    (the run's end hold keeps the reference until the arm is still: the run need not)."""
    body = {"reference": {"type": "step", "amplitude_deg": angle_deg}, "duration_s": 1.5}
    return finished_run(client, start_run(client, body))


def test_a_gain_patched_just_before_the_start_is_the_runs_gain_50_times(client):
    """PATCH then POST with no wait: every run stores the patched kp, runs with it and
    leaves it live (the issue saw the old kp stored and put back)."""
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    for n in range(50):
        kp = round(2.0 + 0.1 * (n % 17), 1)
        patched = client.patch("/api/controller/gains", json={"kp": kp}, headers=AUTH)
        assert patched.status_code == 200, patched.text
        response = client.post("/api/runs", json=STILL, headers=AUTH)
        assert response.status_code == 201, response.text
        assert response.json()["gains"]["kp"] == kp, f"run {n}"
        run = finished_run(client, response.json()["id"])
        assert run["gains"]["kp"] == kp and run["gain_changes"] == []
        assert live(client)["gains"]["kp"] == kp


def test_put_an_lqr_k_then_run_stores_that_k(client):
    put = client.put("/api/controller", json={"type": "lqr", "K": STABLE_LQR_K}, headers=AUTH)
    assert put.status_code == 200, put.text
    run = finished_run(client, start_run(client, STILL))
    assert run["controller_type"] == "lqr" and run["gains"]["K"] == STABLE_LQR_K
    assert run["forced"] is False
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)


def test_a_given_controller_runs_and_the_live_one_is_back_after_the_run(client):
    client.put("/api/controller", json={"type": "pd", "kp": 3.0, "kd": 1.4}, headers=AUTH)
    body = {**STILL, "controller": {"type": "pid", "kp": 2.0}}
    run = finished_run(client, start_run(client, body))
    assert run["controller_type"] == "pid" and run["gains"]["kp"] == 2.0
    assert live(client)["type"] == "pd" and live(client)["gains"]["kp"] == 3.0


def test_preflight_verdicts_change_nothing(client):
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    before = live(client)

    def verdict(body):
        response = client.post("/api/controller/preflight", json=body, headers=AUTH)
        assert response.status_code == 200, response.text
        return response.json()

    lqr = verdict({"type": "lqr", "observer": "difference"})
    assert lqr["verdict"] == "predicted unstable" and lqr["detail"].startswith("predicted")
    assert lqr["analysis"]["gain_margin"] == pytest.approx(0.29, abs=0.01)
    assert set(lqr["analysis"]) == {"stable", "gain_margin", "phase_margin_deg", "unstable_modes"}
    pd = verdict({"type": "pd", "kp": 2.9, "kd": 1.4})
    assert pd["verdict"] == "stable" and pd["analysis"]["stable"] is True
    vssmc = verdict({"type": "vssmc"})
    assert vssmc["verdict"] == "not analysable" and vssmc["analysis"] is None
    partial = verdict({"kp": 11.0})  # merged with the live PD
    assert partial["verdict"] == "predicted unstable"
    bad = client.post("/api/controller/preflight", json={"kp": 99.0}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["field"] == "kp"
    assert client.post("/api/controller/preflight", json={"type": "pd"}).status_code == 401
    assert live(client) == before


def test_a_predicted_unstable_controller_is_refused_unless_forced(client):
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    before, total = live(client), client.get("/api/runs").json()["total"]
    refused = [
        client.put("/api/controller", json=DIFFERENCE_LQR, headers=AUTH),
        client.patch("/api/controller/gains", json={"kp": 11.0}, headers=AUTH),
        client.post("/api/runs", json={**STILL, "controller": DIFFERENCE_LQR}, headers=AUTH),
    ]
    for response in refused:
        assert response.status_code == 409, response.text
        body = response.json()
        assert body["detail"].startswith("predicted unstable")
        assert body["analysis"]["stable"] is False and body["analysis"]["unstable_modes"]
        assert '"force": true' in body["detail"]
    assert live(client) == before and client.get("/api/runs").json()["total"] == total

    # Forced: the gain applies; a run of it must be forced too, and says so.
    forced = client.patch("/api/controller/gains", json={"kp": 11.0, "force": True}, headers=AUTH)
    assert forced.status_code == 200 and forced.json()["gains"]["kp"] == 11.0
    assert "force" not in forced.json()["gains"]
    again = client.post("/api/runs", json=STILL, headers=AUTH)
    assert again.status_code == 409 and again.json()["detail"].startswith("predicted unstable")
    run = finished_run(client, start_run(client, {**STILL, "force": True}))
    assert run["forced"] is True and run["gains"]["kp"] == 11.0
    bad = client.patch("/api/controller/gains", json={"kp": 2.9, "force": "yes"}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["field"] == "force"
    client.patch("/api/controller/gains", json={"kp": 2.9}, headers=AUTH)
    # Not analysable (no linear form) is allowed: selected (not run: its sgn(S) chatters at
    # rest, which the oscillation watchdog trips on in a run's end hold).
    vssmc = client.put("/api/controller", json={"type": "vssmc"}, headers=AUTH)
    assert vssmc.status_code == 200, vssmc.text
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    # A stable controller is not marked forced although the request said force.
    stable = finished_run(client, start_run(client, {**STILL, "force": True}))
    assert stable["forced"] is False


def test_home_brings_the_arm_to_zero_and_is_refused_with_the_estop(client):
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    moved = move_to(client, 30.0)
    assert moved["start_angle_deg"] == pytest.approx(0.0, abs=1.0)
    assert client.post("/api/home").status_code == 401
    response = client.post("/api/home", headers=AUTH)
    assert response.status_code == 200, response.text
    home = response.json()
    assert set(home) == {"angle_deg", "speed_rad_s", "elapsed_s"}
    assert abs(home["angle_deg"]) <= 0.5 and abs(home["speed_rad_s"]) <= HOME_SPEED_RAD_S
    assert 0.0 < home["elapsed_s"] < 15.0
    print(f"homing from 30 deg: {home['elapsed_s']:.2f} s, at {home['angle_deg']:.2f} deg")

    assert client.post("/api/estop", json={"reason": "test"}, headers=AUTH).status_code == 200
    refused = client.post("/api/home", headers=AUTH)
    assert refused.status_code == 409 and "E-stop" in refused.json()["detail"]
    assert client.post("/api/estop/reset", headers=AUTH).status_code == 200


def test_scripted_gain_sweep_with_home_first_starts_every_run_at_zero(client):
    """The issue's journey: a 5-run 100 deg step sweep over kp; without homing runs 2-5
    started where the last left the arm. With home_first each starts within 0.5 deg of 0,
    stores its own kp and is judged as the 100 deg step it made. Three runs here (kp from
    the issue's first, middle and last): the first homes from where the module left the
    arm, the next two from ~100 deg as the issue's runs 2-5 did (each homing ~5-10 s)."""
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    homing_s = []
    for kp in (2.0, 2.8, 3.6):
        body = {
            "controller": {"type": "pd", "kp": kp, "kd": 1.4},
            "reference": {"type": "step", "amplitude_deg": 100.0},
            "duration_s": SWEEP_RUN_S,
            "home_first": True,
            "label": f"sweep kp {kp}",
        }
        started = time.monotonic()
        run_id = start_run(client, body)
        homing_s.append(time.monotonic() - started)
        run = finished_run(client, run_id)
        assert run["gains"]["kp"] == kp and run["home_first"] is True
        assert abs(run["start_angle_deg"]) <= START_READING_DEG, run["start_angle_deg"]
        assert run["metrics"]["step_deg"] == pytest.approx(100.0, abs=0.6)
        assert run["metrics"]["complete"] is True
        assert run["metrics"]["duration_s"] >= SWEEP_RUN_S - 0.003  # more if ticks were late
    print(
        "sweep: start to first tick (homing from ~100 deg) "
        + ", ".join(f"{s:.2f}" for s in homing_s)
    )
    # Without home_first the next run starts where the last one left the arm (~100 deg),
    # and its metrics judge the few degrees it travelled, not a 100 deg step.
    body = {"reference": {"type": "step", "amplitude_deg": 100.0}, "duration_s": 1.0}
    run = finished_run(client, start_run(client, body))
    assert run["home_first"] is False and run["start_angle_deg"] > 90.0
    assert abs(run["metrics"]["step_deg"]) < 10.0


def test_experiments_refuse_a_travel_across_a_soft_limit(client):
    """The default friction experiment started at 100 deg is refused, naming the start
    angle and that it fits from no start; one whose ramps fit is refused there, naming the
    start angles it fits from and POST /api/home, and accepted from 0."""
    client.put("/api/controller", json={"type": "pd", "kp": 2.9, "kd": 1.4}, headers=AUTH)
    move_to(client, 100.0)
    total = client.get("/api/identifications").json()["total"]
    fitting = {"kind": "friction", "peak_a": 0.7, "rate_a_per_s": 0.2}  # ~115 deg of travel
    for body, remedy in (({"kind": "friction"}, "from any start"), (fitting, "POST /api/home")):
        refused = client.post("/api/identifications", json=body, headers=AUTH)
        assert refused.status_code == 409, refused.text
        detail = refused.json()["detail"]
        assert remedy in detail and "soft limit 180 deg" in detail
        start = float(re.search(r"start angle (-?[\d.]+) deg", detail).group(1))
        assert start == pytest.approx(100.0, abs=6.0)  # PD 2.9/1.4 stops short by friction
    first, last = re.search(r"fits from start angles (-?\d+)\.\.(-?\d+) deg", detail).groups()
    assert int(first) < 0 < int(last) < 100
    assert client.get("/api/identifications").json()["total"] == total

    assert client.post("/api/home", headers=AUTH).status_code == 200
    # From 0 deg the default ramps (to 0.8 A at 0.02 A/s) are refused too: past the
    # 0.32 A breakaway they spin the arm at up to 1 rad/s for ~50 s, far past 180 deg.
    default = client.post("/api/identifications", json={"kind": "friction"}, headers=AUTH)
    assert default.status_code == 409, default.text
    start = float(re.search(r"start angle (-?[\d.]+) deg", default.json()["detail"]).group(1))
    assert abs(start) <= 0.5
    accepted = client.post("/api/identifications", json=fitting, headers=AUTH)
    assert accepted.status_code == 202, accepted.text
    identification_id = accepted.json()["id"]
    wait_for(lambda: client.get("/api/status").json()["experiment"], what="the experiment")
    cancel = client.post(f"/api/identifications/{identification_id}/cancel", headers=AUTH)
    assert cancel.status_code == 200
    wait_for(lambda: client.get("/api/status").json()["active_run"] is None, what="the stop")


def test_a_run_the_server_shutdown_ends_is_aborted_and_incomplete(tmp_path):
    """Item 5 (the app's side): a SIGTERM-like shutdown during a run stored it as
    `stopped` / "stop requested"; it is `aborted`, reason `server shut down`, and its metrics
    say it covers less than the requested duration."""
    body = {"reference": {"type": "step", "amplitude_deg": 10.0}, "duration_s": 60.0}
    with make_client(tmp_path) as first:
        run_id = start_run(first, body)
        wait_for(lambda: first.get(f"/api/runs/{run_id}/signals").json()["t"], what="samples")
    with make_client(tmp_path) as second:
        run = second.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "aborted" and run["reason"] == "server shut down"
    assert run["metrics"]["complete"] is False and run["metrics"]["duration_s"] < 60.0


def test_home_not_reached_in_time_is_a_504_naming_the_timeout(tmp_path):
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'flexlab.db'}",
        operator_token=TOKEN,
        data_dir=tmp_path,
        realtime=False,
        home_timeout_s=0.1,
    )
    with TestClient(create_app(settings)) as client:
        move_to(client, 30.0)
        response = client.post("/api/home", headers=AUTH)
        assert response.status_code == 504, response.text
        assert response.json()["detail"].startswith("not home within 0.1 s")
        wait_for(lambda: not client.get("/api/status").json()["homing"], what="homing to end")
        assert not client.get("/api/status").json()["enabled"]  # the state found: disabled


def test_a_script_runs_the_scheduled_move_on_the_live_worker(client):
    """The benchmark from a REST script: a home-first 30 deg run of the scheduled controller on
    the real worker (3 ms loop, simulator at 0 g) moves the arm there and holds it; the
    record names the controller and its gains, the hold leaves the arm within a degree.
    Offline the same move settles in 1.5 s, overshoot 10 % (tests/test_scheduled.py)."""
    body = {
        "reference": {"type": "step", "amplitude_deg": 30.0},
        "duration_s": 3.0,
        "home_first": True,
        "controller": {"type": "scheduled"},
    }
    run = finished_run(client, start_run(client, body))
    assert run["status"] == "completed" and run["controller_type"] == "scheduled"
    assert run["gains"]["move_current_a"] == 4.0
    assert run["metrics"]["overshoot"] < 0.2
    assert abs(run["metrics"]["steady_state_error_deg"]) < 1.0
    assert live(client)["type"] == "pd"
