"""The simulated plant switched over REST: PUT /api/plant restarts the worker on a thesis
payload or an identified model (the live controller kept, reported in /api/status and
GET /api/plant); refused during a run (409), for an unknown model (422) and without the
token (401); its speed (1, N or "max") switched the same way, refused when bad (422) and on
the emulated card (409). Also the SimConfig's explicit model reaches the plant."""

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlmodel import Session
from test_api import AUTH, finished_run, make_client, start_run

from backend.storage.identifications import Identification, IdentificationStatus
from hardware.daq import DaqConfig, SimConfig
from hardware.daq.config import MAX_START_DEG
from hardware.daq.sim import build_plant
from hardware.params import PAYLOADS, RigidBody, payload_model
from hardware.sensors import SensorCalibration


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("plant")) as test_client:
        yield test_client


def test_the_plant_starts_as_the_simulated_payload(client):
    assert client.get("/api/plant").json()["model"] == "thesis:0"
    assert client.get("/api/status").json()["plant"] == "thesis:0"


def test_switching_to_a_thesis_payload_restarts_the_worker_keeping_the_controller(client):
    client.put("/api/controller", json={"type": "pd", "kp": 3.1, "kd": 1.2}, headers=AUTH)
    samples_before = client.get("/api/status").json()["samples_written"]
    response = client.put("/api/plant", json={"model": "thesis:380"}, headers=AUTH)
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["model"] == "thesis:380" and body["payload_g"] == 380
    status = client.get("/api/status").json()
    assert status["plant"] == "thesis:380" and status["worker_alive"]
    assert status["controller"]["type"] == "pd"
    assert status["controller"]["gains"]["kp"] == 3.1 and status["controller"]["gains"]["kd"] == 1.2
    assert status["samples_written"] < samples_before + 2000  # a new worker, a new ring
    # Runs now go on the 380 g plant (and say so).
    run_id = start_run(
        client,
        {"controller": {"type": "pd"}, "duration_s": 0.2, "payload_g": 380, "label": "380"},
    )
    assert finished_run(client, run_id)["status"] == "completed"
    assert client.get("/api/health").json()["status"] == "ok"


def test_an_identified_model_becomes_the_plant(client):
    engine = client.app.state.lab.engine
    with Session(engine) as session:
        session.add(
            Identification(
                kind="rigid",
                payload_label="rig 0 g",
                payload_g=0,
                status=IdentificationStatus.completed,
                parameters={"second_order": {"b1": 9.0, "a2": 4.5, "a3": 4.0}},
            )
        )
        session.commit()
    response = client.put("/api/plant", json={"model": "identified:rig 0 g"}, headers=AUTH)
    assert response.status_code == 200, response.text
    assert response.json()["rigid"]["b1"] == 9.0
    assert client.get("/api/status").json()["plant"] == "identified:rig 0 g"
    assert client.get("/api/plant").json()["rigid"]["source"].startswith("identification ")
    client.put("/api/plant", json={"model": "thesis:0"}, headers=AUTH)


def test_bad_switches_are_refused_and_change_nothing(client):
    before = client.get("/api/status").json()["plant"]
    unknown = client.put("/api/plant", json={"model": "thesis:7"}, headers=AUTH)
    assert unknown.status_code == 422 and unknown.json()["field"] == "model"
    assert client.put("/api/plant", json={"model": "thesis:75"}).status_code == 401
    run_id = start_run(client, {"controller": {"type": "pd"}, "duration_s": 2.0, "label": "busy"})
    busy = client.put("/api/plant", json={"model": "thesis:75"}, headers=AUTH)
    assert busy.status_code == 409 and "run" in busy.json()["detail"]
    client.post(f"/api/runs/{run_id}/stop", headers=AUTH)
    assert client.get("/api/status").json()["plant"] == before


def test_an_explicit_sim_model_is_the_plants_linear_part():
    rigid = RigidBody(7.0, 4.0, 3.0, "test")
    model = PAYLOADS[0].__class__(0, rigid, PAYLOADS[0].base_modes, PAYLOADS[0].second_modes)
    plant = build_plant(SimConfig(model=model), SensorCalibration())
    assert plant.model.rigid.b1 == 7.0
    assert build_plant(SimConfig(payload_g=150), SensorCalibration()).model == payload_model(150)
    with pytest.raises(ValueError, match=r"sim\.model"):
        DaqConfig(sim=SimConfig(model="thesis:0"))


def test_a_forced_controller_stays_live_across_a_plant_switch(client):
    """The live controller is kept as the operator forced it, whatever the new plant's
    pre-flight says; a run with it is then judged (and refused) on the new plant."""
    forced = {"type": "lqr", "observer": "difference", "force": True}  # predicted unstable
    assert client.put("/api/controller", json=forced, headers=AUTH).status_code == 200
    response = client.put("/api/plant", json={"model": "thesis:150"}, headers=AUTH)
    assert response.status_code == 200, response.text
    assert client.get("/api/status").json()["controller"]["type"] == "lqr"
    refused = client.post("/api/runs", json={"duration_s": 0.2}, headers=AUTH)
    assert refused.status_code == 409 and refused.json()["detail"].startswith("predicted unstable")
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)
    client.put("/api/plant", json={"model": "thesis:0"}, headers=AUTH)


@settings(max_examples=25, deadline=None)
@given(start_deg=st.floats(-MAX_START_DEG, MAX_START_DEG))
def test_the_simulated_arm_rests_where_the_plant_starts_it(start_deg):
    calibration = SensorCalibration()
    plant = build_plant(SimConfig(start_deg=start_deg), calibration)
    angle_v = plant.volts[0]
    assert angle_v == pytest.approx(calibration.angle_v_per_rad * math.radians(start_deg), abs=0.05)


@pytest.mark.parametrize("start_deg", [True, "5", 270.5, -300.0, math.nan])
def test_a_start_angle_the_pot_cannot_read_is_refused(client, start_deg):
    before = client.get("/api/status").json()["samples_written"]
    body = {"model": "thesis:0", "start_deg": start_deg}
    headers = {**AUTH, "Content-Type": "application/json"}
    response = client.put("/api/plant", content=json.dumps(body), headers=headers)
    assert response.status_code == 422 and response.json()["field"] == "start_deg", response.text
    assert client.get("/api/status").json()["samples_written"] > before  # the same worker
    with pytest.raises(ValueError, match=r"sim\.start_deg"):
        SimConfig(start_deg=start_deg)


def test_an_arm_started_beyond_a_soft_limit_trips_then_only_home_brings_it_back(client):
    """Both sides: the first drive trips the soft limit, the reset enters recovery, Home
    ends it inside the limits, and a plant started inside them runs from there."""
    for start_deg in (-200.0, 185.0):
        response = client.put(
            "/api/plant", json={"model": "thesis:0", "start_deg": start_deg}, headers=AUTH
        )
        assert response.status_code == 200, response.text
        run_id = start_run(client, {"controller": {"type": "pd"}, "duration_s": 0.5})
        tripped = finished_run(client, run_id)
        assert tripped["status"] == "aborted" and "soft limit" in tripped["reason"], tripped
        assert client.post("/api/estop/reset", headers=AUTH).status_code == 200
        recovery = client.get("/api/status").json()["recovery"]
        assert recovery.startswith("the arm is at "), recovery
        assert float(recovery.split()[4]) == pytest.approx(start_deg, abs=1.0), recovery
        home = client.post("/api/home", headers=AUTH)
        assert home.status_code == 200, home.text
        assert abs(home.json()["angle_deg"]) < 1.0
        assert client.get("/api/status").json()["recovery"] is None
    inside = {"model": "thesis:0", "start_deg": -40.0}
    response = client.put("/api/plant", json=inside, headers=AUTH)
    assert response.status_code == 200, response.text
    run_id = start_run(client, {"controller": {"type": "pd"}, "duration_s": 0.3})
    run = finished_run(client, run_id)
    assert run["status"] == "completed" and run["start_angle_deg"] == pytest.approx(-40.0, abs=0.5)
    client.put("/api/plant", json={"model": "thesis:0"}, headers=AUTH)


def test_a_speed_switch_keeps_the_plant_and_a_run_at_max_is_stored_whole(client):
    plant = client.get("/api/status").json()["plant"]
    response = client.put("/api/plant", json={"speed": "max"}, headers=AUTH)
    assert response.status_code == 200, response.text
    assert response.json()["speed"] == "max" and response.json()["model"] == plant
    assert client.get("/api/plant").json()["speed"] == "max"
    status = client.get("/api/status").json()
    assert status["speed"] == "max" and status["plant"] == plant and status["worker_alive"]
    run_id = start_run(client, {"controller": {"type": "pd"}, "duration_s": 10.0, "label": "max"})
    assert finished_run(client, run_id)["status"] == "completed"
    t = client.get(f"/api/runs/{run_id}/signals").json()["t"]
    assert len(t) == 3334 and t == pytest.approx([k * 0.003 for k in range(3334)], abs=1e-5)
    back = client.put("/api/plant", json={"speed": 1}, headers=AUTH).json()
    assert back["speed"] == 1 and back["model"] == plant
    assert client.get("/api/status").json()["speed"] == 1


@pytest.mark.parametrize("bad", ["fast", 0, -2, 0.5, True, "", None])
def test_a_bad_speed_is_a_422_naming_it_and_changes_nothing(client, bad):
    before = client.get("/api/status").json()
    body = {"speed": bad} if bad is not None else {}
    response = client.put("/api/plant", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    detail = response.json()
    if bad is None:  # nothing to switch
        assert '"model", "speed" or both' in detail["detail"]
    else:
        assert detail["field"] == "speed" and "simulator speed must be" in detail["detail"]
    after = client.get("/api/status").json()
    assert (after["speed"], after["plant"]) == (before["speed"], before["plant"])
    assert after["samples_written"] >= before["samples_written"]  # the same worker


def test_the_emulated_card_refuses_a_speed_with_a_409_naming_it(tmp_path):
    with make_client(tmp_path, hardware="das1600-emulated") as emulated:
        for speed in (20, "max"):
            response = emulated.put("/api/plant", json={"speed": speed}, headers=AUTH)
            assert response.status_code == 409
            assert response.json()["detail"] == (
                f"the das1600-emulated backend runs in real time only: speed must be 1,"
                f" got {speed!r}"
            )
        assert emulated.get("/api/plant").json()["speed"] == 1
        assert emulated.get("/api/status").json()["speed"] == 1
