"""The digital twin in the real app: a real worker process on the emulated
DAS-1600 (the simulated plant behind it, noise on), SQLite in a temporary folder.

The issue's three targets: a 60 s run on a matching plant is no mismatch; the plant switched
to 380 g under a 0 g twin is a mismatch within 1 s of the next 30 deg step, naming the
signals; a strain input stuck on the emulated card is a mismatch within 0.5 s naming it.
Times are the samples' (the run's t, the ticks), not the wall clock; the waits on the worker
are bounded polls. The 60 s run is the simulator's at "max" (a result, the same at any
speed: the emulated card runs in real time only). Also PUT /api/twin's bad input, status
and WS fields, run.twin and the predicted channels of a stored run. The measured times go
to test-output/twin-figures.json."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from test_api import AUTH, TOKEN, start_run, wait_for

from backend.app.main import create_app
from backend.app.settings import Settings
from backend.control.twin import PREDICTED_FIELDS, TWIN_SIGNALS
from backend.worker import InjectFault
from hardware.daq import DaqConfig

PERIOD_S = 0.003
FRAMES_TO_SEE_THE_TWIN = 500
"""Stream frames read for one status with the start-up twin (samples: 50 a second)."""
CHANNELS = ["t", "reference", "angle", "speed", "base_strain", "second_strain", "effort"]
PD = {"type": "pd", "kp": 2.9, "kd": 1.4}
BASE_STRAIN_INPUT = DaqConfig().das1600.channels.base_strain
FIGURES: dict[str, dict] = {}


@pytest.fixture(scope="module", autouse=True)
def figures():
    yield
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "twin-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


def twin_app(tmp_path, **settings_fields):
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'flexlab.db'}",
        operator_token=TOKEN,
        data_dir=tmp_path,
        realtime=False,
        **settings_fields,
    )
    return TestClient(create_app(settings))


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with twin_app(tmp_path_factory.mktemp("twin"), hardware="das1600-emulated") as test_client:
        yield test_client


@pytest.fixture(scope="module")
def fast_client(tmp_path_factory):
    """The simulator at "max", for the long run."""
    with twin_app(tmp_path_factory.mktemp("twin-max"), sim_speed="max") as test_client:
        yield test_client


def finished_run(client, run_id, timeout_s=20.0):
    """The stored run once it ended and the end hold is over."""

    def ended():
        run = client.get(f"/api/runs/{run_id}").json()
        return run if run["status"] != "running" else None

    run = wait_for(ended, timeout_s, f"run {run_id} to end")
    wait_for(lambda: not client.get("/api/status").json()["holding"], what="the hold to end")
    return run


def twin_status(client):
    return client.get("/api/status").json()["twin"]


def use(client, plant, twin):
    """The simulated plant `plant` with the twin of `twin` beside it, the arm at home."""
    if client.get("/api/plant").json()["model"] != plant:
        response = client.put("/api/plant", json={"model": plant}, headers=AUTH)
        assert response.status_code == 200, response.text
    response = client.put("/api/twin", json={"model": twin}, headers=AUTH)
    assert response.status_code == 200, response.text
    assert response.json()["model"] == twin and response.json()["mismatch"] is False
    assert client.post("/api/home", headers=AUTH).status_code == 200


def test_the_twin_starts_as_the_default_model_and_shows_in_status_and_ws(client):
    twin = wait_for(lambda: twin_status(client), what="the start-up twin (designed once serving)")
    assert twin["model"] == "thesis:0"  # no commissioning, no identification: the thesis's
    assert twin["residual_rms"].keys() == set(TWIN_SIGNALS) and twin["mismatch"] is False
    assert twin["reason"] is None
    got = client.get("/api/twin").json()
    assert got["model"] == "thesis:0" and got.keys() == twin.keys()
    assert got["thresholds"].keys() == set(TWIN_SIGNALS) and got["window_s"] > 0.0
    with client.websocket_connect("/ws/live") as websocket:
        samples = status = None
        for _ in range(FRAMES_TO_SEE_THE_TWIN):  # the first status may predate the twin
            frame = json.loads(websocket.receive_text())
            if frame["type"] == "samples":
                samples = frame
            else:
                status = frame
            if samples is not None and status is not None and status["twin"] is not None:
                break
    for name in PREDICTED_FIELDS:
        values = samples[name]
        assert len(values) == len(samples["t"])
        assert all(isinstance(v, float) for v in values)  # a twin runs: no nulls
    assert len(samples["flags"]) == len(samples["t"])
    assert status["twin"]["model"] == "thesis:0"


def test_the_start_up_twin_never_replaces_a_twin_set_meanwhile(client):
    response = client.put("/api/twin", json={"model": "thesis:150"}, headers=AUTH)
    assert response.status_code == 200, response.text
    assert client.app.state.lab.set_default_twin()["model"] == "thesis:150"
    assert twin_status(client)["model"] == "thesis:150"


def test_put_twin_refuses_bad_input_and_changes_nothing(client):
    before = client.get("/api/twin").json()["model"]
    unknown = client.put("/api/twin", json={"model": "thesis:7"}, headers=AUTH)
    assert unknown.status_code == 422 and unknown.json()["field"] == "model"
    assert "thesis:7" in unknown.json()["detail"] and "thesis:380" in unknown.json()["detail"]
    extra = client.put("/api/twin", json={"model": "thesis:0", "gain": 2}, headers=AUTH)
    assert extra.status_code == 422
    empty = client.put("/api/twin", json={"model": ""}, headers=AUTH)
    assert empty.status_code == 422
    assert client.put("/api/twin", json={"model": "thesis:0"}).status_code == 401
    assert client.get("/api/twin").json()["model"] == before


def test_a_60_s_run_on_a_matching_plant_with_noise_is_no_mismatch(fast_client):
    client = fast_client
    use(client, "thesis:0", "thesis:0")
    body = {
        "controller": PD,
        "reference": {"type": "square", "amplitude_deg": 30.0, "period_s": 12.0},
        "duration_s": 60.0,
        "label": "twin 60 s",
    }
    run = finished_run(client, start_run(client, body), timeout_s=120.0)
    assert run["status"] == "completed"
    twin = run["twin"]
    assert twin["model"] == "thesis:0"
    assert twin["mismatch"] is False and twin["events"] == [], twin
    thresholds = client.get("/api/twin").json()["thresholds"]
    FIGURES["60 s matching run"] = {
        "events": twin["events"],
        "residual_over_threshold_max": {
            s: twin["residual_rms_max"][s] / thresholds[s] for s in TWIN_SIGNALS
        },
    }
    for signal in TWIN_SIGNALS:
        assert 0.0 < twin["residual_rms_max"][signal] < thresholds[signal]
    signals = client.get(f"/api/runs/{run['id']}/signals").json()
    assert list(signals) == CHANNELS + list(PREDICTED_FIELDS)
    n = len(signals["t"])
    assert n == pytest.approx(60.0 / PERIOD_S, abs=2)
    predicted = np.array([signals[name] for name in PREDICTED_FIELDS], dtype=float)
    assert predicted.shape == (3, n) and np.isfinite(predicted).all()
    error_deg = np.degrees(predicted[0] - np.array(signals["angle"]))
    assert np.sqrt(np.mean(error_deg**2)) < 1.0  # the twin follows the arm
    header = client.get(f"/api/runs/{run['id']}/signals?format=csv").text.splitlines()[0]
    assert header.split(",") == CHANNELS + list(PREDICTED_FIELDS)  # extras appended


def test_a_380_g_plant_under_a_0_g_twin_is_a_mismatch_within_1_s_of_a_30_deg_step(client):
    use(client, "thesis:0", "thesis:0")
    response = client.put("/api/plant", json={"model": "thesis:380"}, headers=AUTH)
    assert response.status_code == 200, response.text
    assert response.json()["status"]["twin"]["model"] == "thesis:0"  # the switch keeps it
    assert twin_status(client)["mismatch"] is False  # at rest: nothing to tell yet
    body = {
        "controller": PD,
        "reference": {"type": "step", "amplitude_deg": 30.0},
        "duration_s": 2.0,
        "label": "twin 380 g",
    }
    run_id = start_run(client, body)
    wait_for(lambda: twin_status(client)["mismatch"], what="the twin's mismatch")
    status = twin_status(client)
    assert status["signals"] and all(s in status["reason"] for s in status["signals"])
    twin = finished_run(client, run_id)["twin"]
    assert twin["mismatch"] is True
    first = twin["events"][0]
    FIGURES["380 g plant, 0 g twin, 30 deg step"] = {"mismatch_after_s": first["t"], **first}
    assert first["t"] <= 1.0, twin  # within 1 s of the step (the run's first tick)
    assert first["signals"] and set(first["signals"]) <= set(TWIN_SIGNALS)
    assert all(s in first["reason"] for s in first["signals"])
    # its CSV (the predicted channels appended) imports again, as the seven channels
    csv = client.get(f"/api/runs/{run_id}/signals?format=csv").content
    imported = client.post("/api/runs/import?label=twin%20csv", content=csv, headers=AUTH)
    assert imported.status_code == 201, imported.text
    again = client.get(f"/api/runs/{imported.json()['id']}/signals").json()
    assert list(again) == CHANNELS and len(again["t"]) == len(csv.splitlines()) - 1


def test_a_stuck_strain_input_on_the_card_is_a_mismatch_within_half_a_second(client):
    use(client, "thesis:0", "thesis:0")  # a new worker: a fresh card
    body = {
        "controller": PD,
        "reference": {"type": "sine", "amplitude_deg": 30.0, "period_s": 2.0},
        "duration_s": 3.0,
        "label": "twin stuck strain",
    }
    lab = client.app.state.lab
    index = lab.worker.write_index
    run_id = start_run(client, body)
    worker_run_id = lab.persister.tracked(run_id).worker_run_id
    wait_for(lambda: lab.worker.write_index > index + round(1.0 / PERIOD_S), what="1 s of run")
    lab.worker.command(InjectFault("stick_channel", (BASE_STRAIN_INPUT,)))
    fault = wait_for(lambda: lab.worker.status()["last_fault"], what="the fault")
    wait_for(lambda: twin_status(client)["mismatch"], what="the twin's mismatch")
    status = twin_status(client)
    assert status["signals"] == ["base_strain"] and "base_strain" in status["reason"]
    first_tick = lab.worker.run(worker_run_id).first_tick
    twin = finished_run(client, run_id)["twin"]
    assert twin["mismatch"] is True and twin["events"][0]["signals"] == ["base_strain"]
    signals = client.get(f"/api/runs/{run_id}/signals").json()
    stuck = fault["tick"] - first_tick  # every tick of the run is stored: its index
    stuck_t = signals["t"][stuck]  # the samples' time
    FIGURES["base strain stuck"] = {
        "mismatch_after_s": twin["events"][0]["t"] - stuck_t,
        **twin["events"][0],
    }
    assert 0.0 < twin["events"][0]["t"] - stuck_t <= 0.5, (twin, stuck_t)
    strain = np.array(signals["base_strain"][stuck:])
    assert len(strain) > 100 and np.ptp(strain) == 0.0  # the code last converted, forever
    assert math.isfinite(signals["predicted_base_strain"][-1])
