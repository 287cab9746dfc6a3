"""The benchmark over REST (issue 12 §3) on the real app (worker process on the simulator,
SQLite, the process pool): `POST /api/benchmark` is a job whose result is the benchmark's
JSON (`backend/simulation/benchmark.py`: rows equal to `benchmark_row` called directly,
the time-optimal limit of §1), kept as the latest; each row's `use` selects its controller;
bad grids are 422 naming the field. A tiny grid: two controllers, 0 g, a 30 deg step, 2 s."""

import pytest
from test_api import AUTH, make_client, wait_for

from backend.simulation.benchmark import benchmark_row, combine_rows

TINY = {"payloads": [0], "steps_deg": [30.0], "controllers": ["pd", "pidp"], "duration_s": 2.0}
ALL = [0, 75, 150, 380]
ROW_KEYS = {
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
"""A row's keys as issue 12 §3 names them (`use` is the API's own)."""


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("benchmark")) as test_client:
        yield test_client


@pytest.fixture(scope="module")
def finished(client):
    """The tiny benchmark, started and waited for: (the 202 body, the latest before it
    ended, the finished job)."""
    before = client.get("/api/benchmark/latest")
    response = client.post("/api/benchmark", json=TINY, headers=AUTH)
    assert response.status_code == 202, response.text

    def done():
        job = client.get(f"/api/jobs/{response.json()['id']}").json()
        return job if job["status"] != "running" else None

    return before, response.json(), wait_for(done, 60.0, "the benchmark job")


def test_a_benchmark_is_a_job_whose_result_is_the_benchmarks_json(finished):
    before, started, job = finished
    assert before.status_code == 404  # none completed yet
    assert started["kind"] == "benchmark" and started["status"] == "running"
    assert job["status"] == "completed", job["error"]
    assert job["progress"]["fraction"] == 1.0
    result = job["result"]
    assert set(result) == {"time_optimal_s", "rows", "responses"}
    # Issue 12 §1: the 30 deg time-optimal move of G_R at 0 g under 5 A (0.726 s;
    # tests/test_time_optimal.py checks it independently), to 1 ms.
    assert result["time_optimal_s"]["0"]["30"] == pytest.approx(0.726, abs=1e-3)
    rows = result["rows"]
    assert [r["controller"] for r in rows] == ["pd", "pidp"]
    for row in rows:
        assert set(row) >= ROW_KEYS and row["payload_g"] == 0 and row["step_deg"] == 30.0
        # The step response the page overlays: decimated to at most 500 points over 2 s.
        response = result["responses"]["0"]["30"][row["controller"]]
        assert 100 < len(response["t"]) == len(response["angle_deg"]) <= 500
        assert response["t"][-1] == pytest.approx(2.0, abs=0.02)
    # The rows are the benchmark's own: exactly what benchmark_row gives (seed 0), combined.
    direct = combine_rows(
        [benchmark_row(c, 0, 30.0, 0, duration_s=2.0) for c in ("pd", "pidp")], [0], [30.0]
    )
    assert [{k: v for k, v in r.items() if k != "use"} for r in rows] == direct["rows"]


def test_the_latest_benchmark_is_kept(client, finished):
    _, started, job = finished
    latest = client.get("/api/benchmark/latest")
    assert latest.status_code == 200
    body = latest.json()
    assert body["id"] == started["id"] and body["result"] == job["result"]
    assert body["request"] == {**TINY, "seeds": 1}


def test_use_selects_the_rows_controller_with_its_gains(client, finished):
    """Each row's `use` is a `PUT /api/controller` body the app takes, pre-flight included
    (PIDP's row: the thesis gains of Sec 3.3, stable on the 0 g plant)."""
    rows = finished[2]["result"]["rows"]
    pidp = next(r for r in rows if r["controller"] == "pidp")
    assert pidp["use"]["type"] == "pidp" and pidp["use"]["kp"] == pidp["gains"]["kp"]
    try:
        response = client.put("/api/controller", json=pidp["use"], headers=AUTH)
        assert response.status_code == 200, response.text
        live = client.get("/api/controller").json()
        assert live["type"] == "pidp"
        assert all(live["gains"][k] == v for k, v in pidp["use"].items() if k != "type")
    finally:
        client.put("/api/controller", json={"type": "pd"}, headers=AUTH)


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
            {"controllers": None, "payloads": ALL, "steps_deg": [10, 30, 60, 100], "seeds": 10},
            "seeds",
            "at most 320",
        ),
        (
            {
                "controllers": None,
                "payloads": ALL,
                "steps_deg": [30, 100],
                "seeds": 5,
                "duration_s": 30,
            },
            "duration_s",
            "simulated seconds",
        ),
    ],
)
def test_a_bad_benchmark_is_422_naming_the_field(client, change, field, words):
    response = client.post("/api/benchmark", json={**TINY, **change}, headers=AUTH)
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field and words in response.json()["detail"]


def test_a_benchmark_needs_the_operator_token(client):
    assert client.post("/api/benchmark", json=TINY).status_code == 401
