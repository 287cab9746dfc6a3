"""The soft limits on the real app (a real worker on the simulator): a run whose reference
leaves no room before a limit gets 422 naming it and changes nothing; the issue's forced
PD kp 11 run from home is braked inside the limit, stored `stopped`, no E-stop."""

import numpy as np
import pytest
from test_api import AUTH, finished_run, make_client, start_run


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("limit-stop")) as test_client:
        yield test_client


@pytest.mark.parametrize(
    "reference, detail",
    [
        (
            {"type": "step", "amplitude_deg": 178.0},
            "target 178.0 deg is within 5 deg of the soft limit +180 deg",
        ),
        (
            {"type": "step", "amplitude_deg": -180.0},
            "target -180.0 deg is within 5 deg of the soft limit -180 deg",
        ),
        (
            {"type": "sine", "amplitude_deg": 176.0, "period_s": 2.0},
            "the sine reference's extreme 176.0 deg is within 5 deg of the soft limit +180 deg",
        ),
        (
            {"type": "square", "amplitude_deg": -175.5, "period_s": 2.0},
            "the square reference's extreme -175.5 deg is within 5 deg of the soft limit -180 deg",
        ),
    ],
)
def test_a_reference_within_5_deg_of_a_soft_limit_is_refused_and_changes_nothing(
    client, reference, detail
):
    before = client.get("/api/runs").json()["total"], client.get("/api/status").json()
    body = {"reference": reference, "duration_s": 1.0, "controller": {"type": "pd", "kp": 2.0}}
    response = client.post("/api/runs", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    assert response.json()["detail"] == f"reference.amplitude_deg: {detail}"
    assert response.json()["field"] == "reference.amplitude_deg"
    after = client.get("/api/runs").json()["total"], client.get("/api/status").json()
    assert after[0] == before[0] and after[1]["controller"] == before[1]["controller"]
    assert after[1]["active_run"] is None and after[1]["reference"] == before[1]["reference"]


def test_the_issues_forced_kp11_run_from_home_is_braked_inside_the_soft_limit(client):
    body = {
        "controller": {"type": "pd", "kp": 11.0, "kd": 1.4},
        "force": True,
        "home_first": True,
        "reference": {"type": "step", "amplitude_deg": 120.0},
        "duration_s": 1.0,
    }
    run = finished_run(client, start_run(client, body))
    assert run["status"] == "stopped", run
    assert run["reason"].startswith("soft limit approach: braked at ")
    assert "toward the +180 deg limit" in run["reason"]
    status = client.get("/api/status").json()
    assert not status["estop"] and not status["enabled"], status
    angle = np.degrees(client.get(f"/api/runs/{run['id']}/signals").json()["angle"])
    assert angle.max() < 178.0
    # the arm, still and cut, stays inside: a normal run from there works
    after = finished_run(
        client,
        start_run(
            client, {"reference": {"amplitude_deg": 0.0}, "duration_s": 0.3, "home_first": True}
        ),
    )
    assert after["status"] == "completed", after
