"""Honest records on the real app (a worker on the simulator): every run carries a verdict
and findings (on the run and in the list), no settling time it did not have, what ran (an
LQR's K and observer, the shaper, forced, the plant), run times that never overlap, an
imported run's verdict, and the twin's residual recomputed from the stored channels."""

import io
import itertools
import math
from datetime import datetime

import numpy as np
import pytest
from scipy import signal
from test_api import AUTH, finished_run, make_client, start_run, wait_for

from backend.control.twin import LOWPASS_HZ, TWIN_SIGNALS, adc_rails

STABLE_LQR_K = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
SCHEDULED = {"type": "scheduled"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("records")) as test_client:
        yield test_client


def step(amplitude_deg, duration_s, controller=SCHEDULED, **extra):
    return {
        "controller": controller,
        "reference": {"type": "step", "amplitude_deg": amplitude_deg},
        "duration_s": duration_s,
        **extra,
    }


def listed(client, run_id):
    items = client.get("/api/runs", params={"limit": 500}).json()["items"]
    return next(item for item in items if item["id"] == run_id)


@pytest.mark.parametrize("amplitude_deg", [40.0, -40.0])
def test_a_step_that_settles_is_ok_and_says_what_ran(client, amplitude_deg):
    """Both ways: the scheduled move settles within +-1 deg with half a second to spare:
    verdict ok, no finding, the settling time kept; the shaper none, the plant named."""
    run = finished_run(client, start_run(client, step(amplitude_deg, 3.0, home_first=True)))
    assert run["status"] == "completed", run["reason"]
    assert (run["verdict"], run["findings"]) == ("ok", []), run["metrics"]
    assert 0.0 < run["metrics"]["settle_1deg_s"] <= run["metrics"]["duration_s"] - 0.5
    assert run["gains"]["shaper"] == "none" and run["plant_model"] == "thesis:0"
    assert run["payload_g"] == 0 and run["forced"] is False
    row = listed(client, run["id"])
    assert (row["verdict"], row["findings"], row["plant_model"]) == ("ok", [], "thesis:0")


def test_a_stopped_run_has_no_settling_time_and_is_missed(client):
    run_id = start_run(client, step(30.0, 60.0))
    lab = client.app.state.lab
    wait_for(lambda: math.degrees(lab.angle_rad() or 0.0) > 5.0, what="motion")
    client.post(f"/api/runs/{run_id}/stop", headers=AUTH)
    run = finished_run(client, run_id)
    assert run["status"] == "stopped" and run["metrics"]["complete"] is False
    assert run["metrics"]["settle_1deg_s"] is None and run["metrics"]["settling_time_s"] is None
    assert run["verdict"] == "missed" and run["findings"][0].startswith("stopped: ")


def test_an_estopped_run_has_no_settling_time_and_is_failed(client):
    run_id = start_run(client, step(0.0, 60.0, home_first=True))  # still: in the band at once
    wait_for(lambda: client.get("/api/status").json()["active_run"], what="the run")
    client.post("/api/estop", json={"reason": "records test"}, headers=AUTH)
    run = finished_run(client, run_id)
    assert client.post("/api/estop/reset", headers=AUTH).status_code == 200
    assert run["status"] == "aborted"
    assert run["metrics"]["settle_1deg_s"] is None and run["metrics"]["settling_time_s"] is None
    assert run["verdict"] == "failed"
    assert run["findings"] == [f"aborted: {run['reason']}"] and "records test" in run["reason"]


def test_a_run_that_ends_far_from_its_target_is_failed_with_its_findings(client):
    """A PD too soft to move the arm against friction: completed, yet ended ~60 deg off."""
    soft = {"type": "pd", "kp": 0.2, "kd": 0.5}
    run = finished_run(client, start_run(client, step(60.0, 1.0, soft, force=True)))
    reset_estop(client)
    assert run["status"] == "completed"
    assert run["verdict"] == "failed"
    off = abs(run["metrics"]["steady_state_error_deg"])
    assert off > 5.0 and f"ended {off:.1f}° from the target" in run["findings"]
    assert "never settled within ±1°" in run["findings"]


def reset_estop(client):
    """A forced unstable controller may trip the oscillation watchdog: reset it."""
    if client.get("/api/status").json()["estop"]:
        assert client.post("/api/estop/reset", headers=AUTH).status_code == 200


def test_an_lqr_run_stores_its_k_and_observer(client):
    """The K as it ran (designed when not given) and the observer, `model` included."""
    run = finished_run(client, start_run(client, step(0.0, 0.06, {"type": "lqr"})))
    assert run["gains"]["observer"] == "model" and len(run["gains"]["K"]) == 9
    assert all(math.isfinite(k) for k in run["gains"]["K"])
    for observer in ("model", "kalman"):
        given = {"type": "lqr", "observer": observer, "K": STABLE_LQR_K}
        run = finished_run(client, start_run(client, step(0.0, 0.06, given)))
        assert run["gains"]["K"] == STABLE_LQR_K and run["gains"]["observer"] == observer


def test_a_forced_run_says_so(client):
    difference = {"type": "lqr", "observer": "difference"}  # predicted unstable on 0 g
    run = finished_run(client, start_run(client, step(0.0, 0.06, difference, force=True)))
    reset_estop(client)
    assert run["forced"] is True
    assert run["findings"][-1] == "forced past an unstable pre-flight"
    assert listed(client, run["id"])["findings"][-1] == "forced past an unstable pre-flight"


def test_run_times_never_overlap_back_to_back(client):
    """Each next run started as soon as the lab takes it (its predecessor may still be
    being stored): started_at is never before the previous run's ended_at."""
    still = step(0.0, 0.03)
    ids = []
    for _ in range(6):
        ids.append(
            wait_for(
                lambda: (
                    (r := client.post("/api/runs", json=still, headers=AUTH)).status_code == 201
                    and r.json()["id"]
                ),
                what="the lab to take the next run",
            )
        )
    runs = [finished_run(client, run_id) for run_id in ids]
    for before, after in itertools.pairwise(runs):
        ended = datetime.fromisoformat(before["ended_at"])
        assert datetime.fromisoformat(after["started_at"]) >= ended, (before["id"], after["id"])


def test_an_imported_run_gets_a_verdict(client):
    """An imported record is judged as a step to its reference's final value."""
    dt = 0.003
    t = np.arange(round(3.0 / dt)) * dt
    target = math.radians(50.0)
    angle = target * (1.0 - np.exp(-t / 0.2))
    zero = np.zeros_like(t)
    table = np.column_stack([t, np.full_like(t, target), angle, zero, zero, zero, zero + 0.5])
    text = io.StringIO()
    header = "t,reference,angle,speed,base_strain,second_strain,effort"
    np.savetxt(text, table, delimiter=",", header=header, comments="", fmt="%.9g")
    response = client.post(
        "/api/runs/import?label=imported%20step",
        content=text.getvalue().encode(),
        headers={**AUTH, "content-type": "text/csv"},
    )
    assert response.status_code == 201, response.text
    run = response.json()
    assert (run["verdict"], run["findings"]) == ("ok", [])
    assert run["gains"]["shaper"] == "none"


def windowed_residual_rms(measured, predicted, dt, window_s, rails):
    """API.md's formula: e = measured - the prediction clipped to the A/D's range; e
    low-passed (2nd-order Butterworth at LOWPASS_HZ); RMS over the last window_s."""
    e = measured - np.clip(predicted, rails[0], rails[1])
    b, a = signal.butter(2, LOWPASS_HZ, fs=1.0 / dt)
    filtered = signal.lfilter(b, a, e)
    n = round(window_s / dt)
    sums = np.convolve(filtered**2, np.ones(n))[: len(e)]
    filled = np.minimum(np.arange(1, len(e) + 1), n)
    return np.sqrt(sums / filled)


def test_the_twins_residual_is_recomputed_from_the_stored_channels(client):
    """A 60 deg move beside the twin: each signal's windowed residual RMS recomputed from
    the stored measured and predicted channels has the run's `residual_rms_max`."""
    run = finished_run(client, start_run(client, step(60.0, 2.0, home_first=True)))
    twin = run["twin"]
    assert twin is not None and twin["model"] == "thesis:0"
    window_s = client.get("/api/status").json()["twin"]["window_s"]
    signals = client.get(f"/api/runs/{run['id']}/signals").json()
    dt = 0.003
    rails = adc_rails()
    for j, name in enumerate(TWIN_SIGNALS):
        measured = np.asarray(signals[name], dtype=float)
        predicted = np.asarray(signals[f"predicted_{name}"], dtype=float)
        assert np.all(np.isfinite(predicted))
        rms = windowed_residual_rms(measured, predicted, dt, window_s, rails[j])
        stored = twin["residual_rms_max"][name]
        assert np.max(rms) == pytest.approx(stored, rel=0.1), name


def test_a_run_names_the_plant_it_drove(client):
    """After PUT /api/plant thesis:380 a run stores that model and its payload; the list
    shows it. (Last: it switches the plant back to thesis:0.)"""
    for model, payload_g in (("thesis:380", 380), ("thesis:0", 0)):
        switched = client.put("/api/plant", json={"model": model}, headers=AUTH)
        assert switched.status_code == 200, switched.text
        run = finished_run(client, start_run(client, step(0.0, 0.03)))
        assert (run["plant_model"], run["payload_g"]) == (model, payload_g)
        assert listed(client, run["id"])["plant_model"] == model
