"""Identification on the real app (worker process on the simulator, SQLite, the process pool):
an identification over REST end to end, import of CSV and MAT runs analysed like any run,
the models list with an identified model, the design endpoints and jobs; the benchmark's
benchmark job. Short plans."""

import io
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import scipy.io
from fastapi.testclient import TestClient
from garbage_gears import GARBAGE_DELAY, assert_garbage_reasons, garbage_table
from test_api import AUTH, TOKEN, make_client, wait_for

from backend.app.main import create_app
from backend.app.settings import Settings
from backend.identification.driver import run_plan
from backend.identification.plans import MultisinePlan, RampPlan, SquareWavePlan
from backend.simulation.benchmark import TARGETS, benchmark_row, combine_rows, robustness
from backend.simulation.runner import COLUMNS
from hardware.plant import Plant, PlantOptions

RIGID = {"kind": "rigid", "payload_label": "rest 0 g", "periods": 2}
"""Algorithm I with two of the thesis's 10 s periods (one analysed): 20 s of experiment.
(Shorter periods leave the frequency-domain second-order fit degenerate.)"""
MULTISINE = {"f_min_hz": 3.0, "f_max_hz": 60.0, "components": 40, "period_s": 1.0}
MULTISINE_PLAN = MultisinePlan(3.0, 60.0, 40, 1.0, periods=4, settle_periods=2)
EQ_4_5 = [2.72, 1.29, 0.40, 0.0, 0.0, 1.03, 0.05, 0.0008, 0.0]
"""K of Eq 4-5 (tests/test_design_lqr.py holds it to +-0.006)."""


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("ident")) as test_client:
        yield test_client


def finished(client, identification_id, timeout_s=60.0):
    seen = []

    def done():
        body = client.get(f"/api/identifications/{identification_id}").json()
        seen.append(body["progress"]["fraction"])
        return body if body["status"] not in ("running", "analysing") else None

    return wait_for(done, timeout_s, f"identification {identification_id}"), seen


def multisine_run(late: int = 0) -> np.ndarray:
    plant = Plant(0, options=PlantOptions(backlash=False), seed=4)
    s = run_plan(MULTISINE_PLAN, plant, delay_samples=late)
    return np.column_stack([getattr(s, c) for c in COLUMNS])


def test_a_rigid_identification_end_to_end_with_progress(client):
    start = time.monotonic()
    response = client.post("/api/identifications", json=RIGID, headers=AUTH)
    assert response.status_code == 202, response.text
    body = response.json()
    assert body["status"] == "running" and body["kind"] == "rigid" and body["run_id"]
    identification_id = body["id"]
    status = wait_for(
        lambda: (s := client.get("/api/status").json())["experiment"] and s,
        what="experiment in the status",
    )
    assert status["experiment"]["identification_id"] == identification_id
    assert status["active_run"]["id"] == body["run_id"]
    assert (
        client.post(
            "/api/runs", json={"controller": {"type": "pd"}, "duration_s": 1}, headers=AUTH
        ).status_code
        == 409
    )
    result, fractions = finished(client, identification_id)
    elapsed = time.monotonic() - start
    assert result["status"] == "completed", result["error"]
    assert any(0.0 < f < 1.0 for f in fractions) and fractions == sorted(fractions)
    assert result["experiment_s"] == pytest.approx(20.0, abs=0.01)
    assert result["analysis_s"] > 0.0
    fit = result["results"]["parameters"]["friction_compensated"]
    for name, thesis in (("b1", 9.5097), ("a2", 4.6645), ("a3", 4.2001)):
        assert fit[name] == pytest.approx(thesis, rel=0.08)
    points = result["results"]["frequency_response"]["speed_response"]
    assert points["frequency_hz"] == pytest.approx([0.1, 0.3, 0.5, 0.7, 0.9])
    assert set(result["results"]["goodness"]["second_order"]) >= {"fit_percent", "residual"}
    assert result["thesis"]["rigid"]["b1"] == 9.5097
    assert fit["friction"] == {
        "kinetic_a": 0.22,
        "viscous_a_per_rad_s": 0.1,
        "source": "thesis Eq 2-19 default",  # no friction identification of this label
        "viscous_source": "thesis Eq 2-19 default",
    }
    run = client.get(f"/api/runs/{result['run_id']}").json()
    assert run["status"] == "completed" and run["controller_type"] == "pd"
    assert "identification" in run["tags"]
    listed = client.get("/api/identifications", params={"kind": "rigid"}).json()
    assert listed["total"] >= 1 and listed["items"][0]["id"] == identification_id
    print(
        f"rigid over REST: experiment {result['experiment_s']:.1f} s,"
        f" analysis {result['analysis_s']:.1f} s, total {elapsed:.1f} s"
    )

    models = {m["id"]: m for m in client.get("/api/models").json()}
    assert {"thesis:0", "thesis:75", "thesis:150", "thesis:380"} <= set(models)
    identified = models["identified:rest 0 g"]
    assert identified["rigid"]["source"] == f"identification {identification_id}"
    assert identified["rigid"]["b1"] == pytest.approx(fit["b1"])
    assert identified["base_modes"][0]["source"] == "Eq 2-11"  # not identified: thesis
    assert identified["friction"]["source"] == "thesis default"  # no friction identification
    # The identified model as the design model:
    lqr = client.post("/api/design/lqr", json={"model": "identified:rest 0 g"}, headers=AUTH)
    assert lqr.status_code == 200 and len(lqr.json()["K"]) == 9


def test_cancel_ends_in_the_safe_state_and_estop_aborts(client):
    body = {"kind": "friction", "peak_a": 0.5, "rate_a_per_s": 0.1}
    first = client.post("/api/identifications", json=body, headers=AUTH).json()
    wait_for(lambda: client.get("/api/status").json()["experiment"], what="experiment")
    response = client.post(f"/api/identifications/{first['id']}/cancel", headers=AUTH)
    assert response.status_code == 200, response.text
    result, _ = finished(client, first["id"])
    assert result["status"] == "cancelled" and "stop" in result["error"]
    # The progress keeps the experiment time until the cancel; no ETA once stopped.
    progress = result["progress"]
    duration_s = result["config"]["duration_s"]
    assert 0.0 < progress["fraction"] < 1.0 and progress["eta_s"] is None
    assert 0.0 < progress["elapsed_s"] == result["experiment_s"] < duration_s
    assert progress["elapsed_s"] == pytest.approx(progress["fraction"] * duration_s, abs=0.01)
    wait_for(lambda: not client.get("/api/status").json()["enabled"], what="outputs disabled")
    assert client.get("/api/status").json()["experiment"] is None
    again = client.post(f"/api/identifications/{first['id']}/cancel", headers=AUTH)
    assert again.status_code == 409

    second = client.post("/api/identifications", json=body, headers=AUTH).json()
    wait_for(lambda: client.get("/api/status").json()["experiment"], what="experiment")
    assert client.post("/api/estop", json={"reason": "test"}, headers=AUTH).status_code == 200
    result, _ = finished(client, second["id"])
    assert result["status"] == "failed" and "aborted" in result["error"]
    refused = client.post("/api/identifications", json=body, headers=AUTH)
    assert refused.status_code == 409
    assert client.post("/api/estop/reset", headers=AUTH).status_code == 200


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"kind": "sideways"}, "kind"),
        ({"kind": "rigid", "amplitude_a": 2.0}, "amplitude_a"),
        ({"kind": "rigid", "period_s": -1.0}, "period_s"),
        ({"kind": "rigid", "max_frequency_hz": 0.1}, "max_frequency_hz"),
        ({"kind": "rigid", "periods": 1}, "periods"),
        ({"kind": "strain", "frequencies_hz": [200.0]}, "frequencies_hz"),
        ({"kind": "multisine", "f_min_hz": 50.0, "f_max_hz": 10.0}, "f_max_hz"),
        ({"kind": "friction", "peak_a": 9.0}, "peak_a"),
        ({"kind": "rigid", "kinetic_a": -0.1}, "kinetic_a"),
        ({"kind": "rigid", "viscous_a_per_rad_s": "much"}, "viscous_a_per_rad_s"),
        ({"kind": "friction", "kinetic_a": 0.2}, "kinetic_a"),
        ({"kind": "multisine", "min_fit_percent": 101}, "min_fit_percent"),
        ({"kind": "rigid", "min_fit_percent": 80}, "min_fit_percent"),
    ],
)
def test_bad_identification_requests_name_the_field_and_change_nothing(client, body, field):
    before = client.get("/api/identifications").json()["total"]
    response = client.post("/api/identifications", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field
    assert client.get("/api/identifications").json()["total"] == before


def import_csv(client, table: np.ndarray, label: str) -> dict:
    text = io.StringIO()
    np.savetxt(text, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
    response = client.post(
        f"/api/runs/import?label={label}&payload_g=0",
        content=text.getvalue().encode(),
        headers={**AUTH, "content-type": "text/csv"},
    )
    assert response.status_code == 201, response.text
    return response.json()


def test_an_imported_run_recorded_a_tick_late_is_analysed_with_the_delay_found(client):
    """A rig's recording (one tick of delay beyond the hold) analysed without
    `delay_samples`: the delay is estimated, reported in the parameters, and the modes
    are Table 2-2's within 3 %; each response carries the DFT cross-check."""
    run = import_csv(client, multisine_run(late=1), "late")
    body = {"kind": "multisine", "run_id": run["id"], "payload_label": "late", **MULTISINE}
    started = client.post("/api/identifications", json=body, headers=AUTH)
    assert started.status_code == 202, started.text
    result, _ = finished(client, started.json()["id"])
    assert result["status"] == "completed", result["error"]
    assert result["config"]["delay_samples"] is None
    parameters = result["results"]["parameters"]
    assert parameters["delay_samples"] == 1 and parameters["delay_estimated"] is True
    modes = parameters["base_modes"]
    assert [m["frequency_hz"] for m in modes] == pytest.approx([8.5, 22.0, 46.0], rel=0.03)
    for key in ("base", "second"):
        points = result["results"]["frequency_response"][key]
        # A multisine's DFT is its RLS estimate (test_on_a_multisine_the_dft_is_the_rls_estimate).
        assert points["dft_magnitude_db"] == pytest.approx(points["magnitude_db"], abs=1e-4)
        assert points["dft_phase_deg"] == pytest.approx(points["phase_deg"], abs=1e-3)


def test_csv_import_is_a_run_that_a_multisine_analysis_takes(client):
    table = multisine_run()
    run = import_csv(client, table, "ms")
    assert run["backend"] == "import" and run["status"] == "completed" and run["metrics"]
    signals = client.get(f"/api/runs/{run['id']}/signals").json()
    np.testing.assert_allclose(signals["effort"], table[:, 6], rtol=1e-6, atol=1e-6)
    body = {"kind": "multisine", "run_id": run["id"], "payload_label": "imported", **MULTISINE}
    started = client.post("/api/identifications", json=body, headers=AUTH)
    assert started.status_code == 202, started.text
    result, _ = finished(client, started.json()["id"])
    assert result["status"] == "completed", result["error"]
    modes = result["results"]["parameters"]["base_modes"]
    assert [m["frequency_hz"] for m in modes] == pytest.approx([8.5, 22.0, 46.0], rel=0.03)
    base = result["results"]["frequency_response"]["base"]
    assert len(base["frequency_hz"]) == 40 and len(base["valid"]) == 40
    models = {m["id"]: m for m in client.get("/api/models").json()}
    assert models["identified:imported"]["base_modes"][1]["source"].startswith("identification")


def import_run(client, s, label: str) -> int:
    return import_csv(client, np.column_stack([getattr(s, c) for c in COLUMNS]), label)["id"]


def analyse(client, body: dict) -> dict:
    started = client.post("/api/identifications", json=body, headers=AUTH)
    assert started.status_code == 202, started.text
    return finished(client, started.json()["id"])[0]


def test_rigid_takes_the_identified_friction_and_refuses_a_degenerate_fit(client):
    """The compensated fit takes off the kinetic current of the label's newest friction
    identification (or the request's); a degenerate rigid fit ends `failed` with the
    reason and no model is offered from it."""
    label = {"payload_label": "ramped 0 g"}
    ramps = import_run(client, run_plan(RampPlan(), Plant(0, seed=1)), "ramps")
    friction = analyse(client, {"kind": "friction", "run_id": ramps, **label})
    assert friction["status"] == "completed", friction["error"]
    kinetic = friction["results"]["parameters"]["kinetic_a"]
    square = import_run(client, run_plan(SquareWavePlan(), Plant(0, seed=1)), "square")
    rigid = analyse(client, {"kind": "rigid", "run_id": square, **label})
    assert rigid["status"] == "completed", rigid["error"]
    fit = rigid["results"]["parameters"]["friction_compensated"]
    assert fit["friction"]["kinetic_a"] == kinetic != 0.22
    assert fit["friction"]["source"] == f"identification {friction['id']}"
    for name, thesis in (("b1", 9.5097), ("a2", 4.6645), ("a3", 4.2001)):
        assert fit[name] == pytest.approx(thesis, rel=0.05)  # Eq 2-4, 5 %
    given = analyse(client, {"kind": "rigid", "run_id": square, "kinetic_a": 0.2, **label})
    assert given["results"]["parameters"]["friction_compensated"]["friction"]["source"] == (
        "request"
    )

    small = run_plan(SquareWavePlan(amplitude_deg=25.0), Plant(0, seed=1))
    bad = analyse(
        client,
        {
            "kind": "rigid",
            "run_id": import_run(client, small, "small"),
            "amplitude_deg": 25.0,
            "payload_label": "stuck",
        },
    )
    assert bad["status"] == "failed" and bad["results"] is None
    assert bad["error"].startswith("analysis: degenerate") and "fit of G_1" in bad["error"]
    models = {m["id"]: m for m in client.get("/api/models").json()}
    assert "identified:stuck" not in models and "identified:ramped 0 g" in models
    ramped = models["identified:ramped 0 g"]
    assert ramped["friction"]["source"] == "identified"  # the row's source
    assert ramped["friction"]["kinetic_a"] == kinetic
    assert ramped["identifications"]["friction"] == friction["id"]


def test_mat_import_and_bad_files_name_the_field(client):
    table = multisine_run()[:500]
    data = io.BytesIO()
    scipy.io.savemat(data, {c: table[:, i].reshape(-1, 1) for i, c in enumerate(COLUMNS)})
    response = client.post(
        "/api/runs/import?label=mat",
        content=data.getvalue(),
        headers={**AUTH, "content-type": "application/x-matlab-data"},
    )
    assert response.status_code == 201, response.text
    signals = client.get(f"/api/runs/{response.json()['id']}/signals").json()
    assert len(signals["t"]) == 500
    before = client.get("/api/runs").json()["total"]
    bad = {
        b"": "file",
        b"t,angle\n0,1\n": "file",
        (
            b"t,reference,angle,speed,base_strain,second_strain,effort\n0,0,0,0,0,0,0\n"
            b"0,0,nan,0,0,0,0\n"
        ): "angle",
        (
            b"t,reference,angle,speed,base_strain,second_strain,effort\n0,0,0,0,0,0,0\n"
            b"0,0,0,0,0,0,0\n"
        ): "t",
    }
    for content, field in bad.items():
        r = client.post("/api/runs/import", content=content, headers=AUTH)
        assert r.status_code == 422 and r.json()["field"] == field, r.text
    assert client.get("/api/runs").json()["total"] == before
    assert client.post("/api/runs/import", content=b"x").status_code == 401


def test_lqr_gives_eq_4_5_and_margins_show_the_low_pass_matters(client):
    lqr = client.post("/api/design/lqr", json={}, headers=AUTH)
    assert lqr.status_code == 200, lqr.text
    np.testing.assert_allclose(lqr.json()["K"], EQ_4_5, atol=0.006)
    bad = client.post("/api/design/lqr", json={"Q": [1.0, 2.0]}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["field"] == "Q"
    unknown = client.post("/api/design/lqr", json={"model": "thesis:7"}, headers=AUTH)
    assert unknown.status_code == 422 and unknown.json()["field"] == "model"

    with_lpf = client.post(
        "/api/analysis/margins", json={"controller": {"type": "pidp"}}, headers=AUTH
    ).json()
    without = client.post(
        "/api/analysis/margins",
        json={"controller": {"type": "pidp", "lpf_hz": None}},
        headers=AUTH,
    ).json()
    assert with_lpf["stable"] and with_lpf["gain_margin"] == pytest.approx(1.32, abs=0.03)
    assert not without["stable"] and without["gain_margin"] == pytest.approx(0.71, abs=0.03)
    assert len(with_lpf["loop"]["re"]) >= 400  # plus dense points at each mode
    bad = client.post(
        "/api/analysis/margins", json={"controller": {"type": "pd", "kp": 99}}, headers=AUTH
    )
    assert bad.status_code == 422 and bad.json()["field"] == "controller.kp"
    switching = client.post(
        "/api/analysis/margins", json={"controller": {"type": "vssmc"}}, headers=AUTH
    )
    assert switching.status_code == 422 and switching.json()["field"] == "controller"
    assert "no linear form" in switching.json()["detail"]


def test_pd_surface_is_a_job_with_progress(client):
    body = {"linear": True, "kp_points": 6, "kd_points": 5, "duration_s": 5.0}
    response = client.post("/api/design/pd-surface", json=body, headers=AUTH)
    assert response.status_code == 202, response.text
    job = response.json()
    assert job["status"] == "running" and job["progress"]["fraction"] < 1.0

    def done():
        j = client.get(f"/api/jobs/{job['id']}").json()
        return j if j["status"] != "running" else None

    job = wait_for(done, 60.0, "the pd-surface job")
    assert job["status"] == "completed", job["error"]
    surface = job["result"]
    assert len(surface["kp"]) == 6 and len(surface["cost"]) == 6 and len(surface["cost"][0]) == 5
    assert surface["best"] is not None and job["progress"]["fraction"] == 1.0
    assert client.get("/api/jobs/nope").status_code == 404
    bad = client.post("/api/design/pd-surface", json={"kp_min": 3, "kp_max": 2}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["field"] == "kp_max"


def test_a_real_bad_fit_ends_rejected_and_is_a_model_only_once_accepted(client):
    """The rigid gears' multisine (tests/garbage_gears.py) analysed by the app
    ends `rejected` with the gate's reasons, in its GET and in the list; no model is made
    of it until an operator accepts it (token), which is stored; accepting is refused for
    an accepted, a completed or an unknown identification."""
    run = import_csv(client, garbage_table(), "rigid gears")
    label = "rigid gears 0 g"
    body = {"kind": "multisine", "run_id": run["id"], "payload_label": label}
    result = analyse(client, body | {"delay_samples": GARBAGE_DELAY})
    assert result["status"] == "rejected", result["error"]
    assert result["error"] is None and result["accepted_at"] is None
    assert result["config"]["min_fit_percent"] == 90.0  # the setting's default
    reasons = result["rejection_reasons"]
    assert_garbage_reasons(reasons)  # the spurious modes move with float32 (garbage_gears)
    modes = result["results"]["parameters"]["base_modes"]  # the results stay readable
    assert min(abs(m["frequency_hz"] / 8.5 - 1.0) for m in modes) > 0.03  # no 8.5 Hz mode
    listed = client.get("/api/identifications", params={"status": "rejected"}).json()
    assert [(i["id"], i["rejection_reasons"]) for i in listed["items"]] == [(result["id"], reasons)]
    model_id = f"identified:{label}"
    assert model_id not in {m["id"] for m in client.get("/api/models").json()}
    assert client.get(f"/api/models/{model_id}").status_code == 404

    accept = f"/api/identifications/{result['id']}/accept"
    assert client.post(accept).status_code == 401
    assert client.get(f"/api/identifications/{result['id']}").json()["accepted_at"] is None
    response = client.post(accept, headers=AUTH)
    assert response.status_code == 200, response.text
    accepted = response.json()
    assert accepted["status"] == "rejected" and accepted["accepted_at"] is not None
    assert accepted["rejection_reasons"] == reasons
    assert client.get(f"/api/identifications/{result['id']}").json() == accepted
    model = client.get(f"/api/models/{model_id}").json()
    assert model["base_modes"][0]["source"] == f"identification {result['id']}"
    assert model["base_modes"][0]["frequency_hz"] == pytest.approx(modes[0]["frequency_hz"])
    assert model["friction"]["source"] == "thesis default"

    again = client.post(accept, headers=AUTH)
    assert again.status_code == 409 and "already accepted" in again.json()["detail"]
    stricter = analyse(client, body | {"min_fit_percent": 50.0, "delay_samples": GARBAGE_DELAY})
    assert stricter["status"] == "rejected" and stricter["config"]["min_fit_percent"] == 50.0
    fits = [r for r in stricter["rejection_reasons"] if "(median point)" in r]
    assert len(fits) == 2 and all("below the 50 % threshold" in r for r in fits)
    good = import_csv(client, multisine_run(), "backlash off")
    completed = analyse(
        client,
        {"kind": "multisine", "run_id": good["id"], "delay_samples": 0, **MULTISINE},
    )
    assert completed["status"] == "completed" and completed["rejection_reasons"] is None
    refused = client.post(f"/api/identifications/{completed['id']}/accept", headers=AUTH)
    assert refused.status_code == 409
    assert "completed: only a rejected one can be accepted" in refused.json()["detail"]
    assert client.post("/api/identifications/999999/accept", headers=AUTH).status_code == 404


def test_the_app_s_simulator_on_the_rigid_gears_rejects_its_own_multisine(tmp_path):
    """The issue's scenario: a multisine experiment run by the app on its simulator (the
    rigid gears, FLEXLAB_SIM_GEAR_MODEL=rigid) ends `rejected`, and no model is offered."""
    settings = Settings(
        sim_gear_model="rigid",
        database_url=f"sqlite:///{tmp_path / 'flexlab.db'}",
        operator_token=TOKEN,
        data_dir=tmp_path,
        realtime=False,
    )
    body = {"kind": "multisine", "payload_label": "sim rigid gears", "periods": 2}
    body |= {**MULTISINE, "settle_periods": 1, "delay_samples": GARBAGE_DELAY}
    with TestClient(create_app(settings)) as client:
        started = client.post("/api/identifications", json=body, headers=AUTH)
        assert started.status_code == 202, started.text
        result, _ = finished(client, started.json()["id"])
        assert result["status"] == "rejected", result["error"]
        assert result["experiment_s"] == pytest.approx(3.0, abs=0.01)
        outputs = [r.split(":")[0] for r in result["rejection_reasons"] if "(median point)" in r]
        assert outputs == ["base strain G_2", "second strain G_3"]
        models = {m["id"] for m in client.get("/api/models").json()}
        assert "identified:sim rigid gears" not in models


def test_the_app_s_default_simulator_identifies_its_multisine_and_offers_the_model(client):
    """The issue's scenario the other way round: the same multisine experiment on the
    app's default simulator (lubricated gears, friction, noise) completes, passes the gate
    and is offered under /api/models, each mode of Eq 2-11 / 2-15 within 3 %."""
    body = {"kind": "multisine", "payload_label": "sim default gears", "periods": 2}
    body |= {**MULTISINE, "settle_periods": 1}
    started = client.post("/api/identifications", json=body, headers=AUTH)
    assert started.status_code == 202, started.text
    result, _ = finished(client, started.json()["id"])
    assert result["status"] == "completed", (result["error"], result["rejection_reasons"])
    assert not result["rejection_reasons"]
    for output, hz in (("base", [8.5, 22.0, 46.0]), ("second", [8.5, 21.0])):
        modes = result["results"]["parameters"][f"{output}_modes"]
        assert [m["frequency_hz"] for m in modes] == pytest.approx(hz, rel=0.03), output
    models = {m["id"] for m in client.get("/api/models").json()}
    assert "identified:sim default gears" in models


# -- The benchmark as a job ------------------------------------------------
# `POST /api/benchmark` is a job whose result is the benchmark's JSON
# (`backend/simulation/benchmark.py`: rows equal to `benchmark_row` called directly, the
# time-optimal limit), kept as the latest; each row's `use` selects its controller;
# bad grids are 422 naming the field. A tiny grid: two controllers, 0 g, a 30 deg step,
# 2 s, on this module's app (its process pool already started).

BENCH_TINY = {
    "payloads": [0],
    "steps_deg": [30.0],
    "controllers": ["pd", "pidp"],
    "duration_s": 2.0,
}
BENCH_ALL = [0, 75, 150, 380]
BENCH_ROW_KEYS = {
    "controller",
    "payload_g",
    "step_deg",
    "settle_1deg_s",
    "settle_ratio_to_optimal",
    "overshoot",
    "final_error_deg",
    "second_strain_residual_rms_v",
    "peak_current_a",
    "adc_saturated_ticks",
    "stable_linear",
    "gains",
}
"""A row's keys as the benchmark names them (`use` is the API's own)."""


@pytest.fixture(scope="module")
def tiny_benchmark(client):
    """The tiny benchmark, started and waited for: (GET /api/benchmark/latest before it,
    the 202 body, the finished job)."""
    before = client.get("/api/benchmark/latest")
    response = client.post("/api/benchmark", json=BENCH_TINY, headers=AUTH)
    assert response.status_code == 202, response.text

    def done():
        job = client.get(f"/api/jobs/{response.json()['id']}").json()
        return job if job["status"] != "running" else None

    return before, response.json(), wait_for(done, 60.0, "the benchmark job")


def test_a_benchmark_is_a_job_whose_result_is_the_benchmarks_json(tiny_benchmark):
    before, started, job = tiny_benchmark
    assert before.status_code == 404  # none completed yet
    assert started["kind"] == "benchmark" and started["status"] == "running"
    assert job["status"] == "completed", job["error"]
    assert job["progress"]["fraction"] == 1.0
    result = job["result"]
    assert set(result) == {"time_optimal_s", "rows", "responses"}
    # the 30 deg time-optimal move of G_R at 0 g under 5 A (0.726 s;
    # tests/test_time_optimal.py checks it independently), to 1 ms.
    assert result["time_optimal_s"]["0"]["30"] == pytest.approx(0.726, abs=1e-3)
    rows = result["rows"]
    assert [r["controller"] for r in rows] == ["pd", "pidp"]
    for row in rows:
        assert set(row) >= BENCH_ROW_KEYS and row["payload_g"] == 0 and row["step_deg"] == 30.0
        # The step response the page overlays: decimated to at most 500 points over 2 s.
        response = result["responses"]["0"]["30"][row["controller"]]
        assert 100 < len(response["t"]) == len(response["angle_deg"]) <= 500
        assert response["t"][-1] == pytest.approx(2.0, abs=0.02)
    # The rows are the benchmark's own: exactly what benchmark_row gives (seed 0), combined.
    direct = combine_rows(
        [benchmark_row(c, 0, 30.0, 0, duration_s=2.0) for c in ("pd", "pidp")], [0], [30.0]
    )
    assert [{k: v for k, v in r.items() if k != "use"} for r in rows] == direct["rows"]


def test_the_latest_benchmark_is_kept(client, tiny_benchmark):
    _, started, job = tiny_benchmark
    latest = client.get("/api/benchmark/latest")
    assert latest.status_code == 200
    body = latest.json()
    assert body["id"] == started["id"] and body["result"] == job["result"]
    assert body["request"] == {**BENCH_TINY, "seeds": 1}


def test_use_selects_the_rows_controller_with_its_gains(client, tiny_benchmark):
    """Each row's `use` is a `PUT /api/controller` body the app takes, pre-flight included
    (PIDP's row: the thesis gains of Sec 3.3, stable on the 0 g plant)."""
    rows = tiny_benchmark[2]["result"]["rows"]
    pidp = next(r for r in rows if r["controller"] == "pidp")
    assert pidp["use"]["type"] == "pidp" and pidp["use"]["kp"] == pidp["gains"]["kp"]
    before = client.get("/api/controller").json()
    try:
        response = client.put("/api/controller", json=pidp["use"], headers=AUTH)
        assert response.status_code == 200, response.text
        live = client.get("/api/controller").json()
        assert live["type"] == "pidp"
        assert all(live["gains"][k] == v for k, v in pidp["use"].items() if k != "type")
    finally:
        restored = {"type": before["type"], **before["gains"]}
        assert client.put("/api/controller", json=restored, headers=AUTH).status_code == 200


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"payloads": [50]}, "payloads", "50 g is not a thesis payload"),
        ({"payloads": []}, "payloads", "at least 1"),
        ({"steps_deg": [0.0]}, "steps_deg", "non-zero"),
        ({"steps_deg": [30.0, 30.0]}, "steps_deg", "each value once"),
        ({"controllers": ["pd", "nope"]}, "controllers", "unknown controller 'nope'"),
        ({"seeds": 0}, "seeds", "greater than or equal to 1"),
        ({"duration_s": 0.5}, "duration_s", "greater than or equal to 2"),
        ({"duration": 2.0}, "duration", "Extra inputs"),
        (
            {
                "controllers": None,
                "payloads": BENCH_ALL,
                "steps_deg": [10, 30, 60, 100],
                "seeds": 10,
            },
            "seeds",
            "at most 320",
        ),
        (
            {
                "controllers": None,
                "payloads": BENCH_ALL,
                "steps_deg": [30, 100],
                "seeds": 5,
                "duration_s": 30,
            },
            "duration_s",
            "simulated seconds",
        ),
        # The robustness study: a known controller, 1..50 draws, and the
        # benchmark's budget of simulations and simulated seconds with its draws counted.
        ({"robustness": {"controller": "nope", "draws": 2}}, "robustness.controller", "'nope'"),
        ({"robustness": {"draws": 2}}, "robustness.controller", "Field required"),
        (
            {"robustness": {"controller": "pd", "draws": 0}},
            "robustness.draws",
            "than or equal to 1",
        ),
        ({"robustness": {"controller": "pd", "draws": 51}}, "robustness.draws", "equal to 50"),
        ({"robustness": {"controller": "pd", "draws": 2, "n": 1}}, "robustness.n", "Extra inputs"),
        (
            {
                "controllers": None,
                "payloads": BENCH_ALL,
                "steps_deg": [30, 100],
                "seeds": 5,
                "robustness": {"controller": "pd", "draws": 20},
            },
            "robustness.draws",
            "280 benchmark simulations and 81 of the robustness study",
        ),
        (
            {
                "controllers": None,
                "payloads": BENCH_ALL,
                "steps_deg": [30, 100],
                "duration_s": 30,
                "robustness": {"controller": "pd", "draws": 50},
            },
            "robustness.draws",
            "simulated seconds",
        ),
    ],
)
def test_a_bad_benchmark_is_422_naming_the_field(client, change, field, words):
    response = client.post("/api/benchmark", json={**BENCH_TINY, **change}, headers=AUTH)
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field and words in response.json()["detail"]


def test_a_benchmark_needs_the_operator_token(client):
    assert client.post("/api/benchmark", json=BENCH_TINY).status_code == 401


BENCH_ROBUST = {
    "payloads": [0],
    "steps_deg": [30.0],
    "controllers": ["pd"],
    "duration_s": 2.0,
    "robustness": {"controller": "scheduled", "draws": 2},
}
ROBUSTNESS_KEYS = {
    "controller",
    "draws",
    "seed",
    "step_deg",
    "duration_s",
    "pidp_second_strain_residual_rms_0g_v",
    "payloads",
}
"""The keys of `flexlab benchmark --robustness-draws N --json`'s "robustness"."""


def test_a_benchmark_with_a_robustness_study_carries_the_studys_json(client):
    """The robustness study as draws of the benchmark's job (its progress counts
    them: one row, PIDP's reference run, two draws), its result the CLI's "robustness"
    exactly - equal to `robustness` called in this process with the same arguments. A tiny
    study: the scheduled controller, 0 g, two draws of 2 s (the target's 100 deg step)."""
    response = client.post("/api/benchmark", json=BENCH_ROBUST, headers=AUTH)
    assert response.status_code == 202, response.text

    def done():
        job = client.get(f"/api/jobs/{response.json()['id']}").json()
        return job if job["status"] != "running" else None

    job = wait_for(done, 60.0, "the benchmark job with its robustness study")
    assert job["status"] == "completed", job["error"]
    result = job["result"]
    assert set(result) == {"time_optimal_s", "rows", "responses", "robustness"}
    assert [r["controller"] for r in result["rows"]] == ["pd"]
    study = result["robustness"]
    assert set(study) == ROBUSTNESS_KEYS
    assert (study["controller"], study["draws"], study["seed"]) == ("scheduled", 2, 0)
    assert (study["step_deg"], study["duration_s"]) == (100.0, 2.0)
    share = study["payloads"]["0"]
    assert set(study["payloads"]) == {"0"} and set(share["per_target"]) == set(TARGETS)
    assert all(v in (0.0, 0.5, 1.0) for v in share["per_target"].values())
    assert share["share_meeting_targets"] <= min(share["per_target"].values())
    with ThreadPoolExecutor(max_workers=1) as here:
        direct = robustness("scheduled", [0], 2, 0, executor=here, duration_s=2.0)
    assert study == direct
    latest = client.get("/api/benchmark/latest").json()
    assert latest["request"]["robustness"] == {**BENCH_ROBUST["robustness"], "seed": 0}
