"""Input shaping on the real app (a real worker on the simulator): the reference shaper is a
choice gain of every controller, live (PUT / PATCH, rebuilt on a change), in a run's own
controller and stored with the run; bad values are refused naming the key; the pre-flight
judges a shaped controller as the controller (the FIR's poles are at z = 0)."""

import pytest
from test_api import AUTH, finished_run, make_client, start_run

from backend.control.registry import CONTROLLERS

STILL = {"reference": {"type": "step", "amplitude_deg": 0.0}, "duration_s": 0.03}
STABLE_LQR_K = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
"""An LQR gain predicted stable on thesis:0 (test_api_run_semantics)."""


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("shaper")) as test_client:
        yield test_client


def test_the_shaper_is_a_choice_of_every_controller_live_and_in_runs(client):
    entries = {c["type"]: c for c in client.get("/api/controllers").json()}
    assert set(entries) == set(CONTROLLERS)
    for entry in entries.values():
        assert entry["choices"]["shaper"] == ["none", "zv", "zvd", "ei"]

    put = client.put("/api/controller", json={"type": "pd", "shaper": "zvd"}, headers=AUTH)
    assert put.status_code == 200, put.text
    assert put.json()["gains"]["shaper"] == "zvd"
    patched = client.patch("/api/controller/gains", json={"shaper": "ei"}, headers=AUTH)
    assert patched.status_code == 200, patched.text
    assert client.get("/api/status").json()["controller"]["gains"]["shaper"] == "ei"
    run = finished_run(client, start_run(client, STILL))
    assert run["gains"]["shaper"] == "ei" and run["gains"]["kp"] == 2.9

    own = {"type": "pid", "shaper": "zv", "shaper_payload": 380}
    run = finished_run(client, start_run(client, {**STILL, "controller": own}))
    assert run["controller_type"] == "pid"
    assert run["gains"]["shaper"] == "zv" and run["gains"]["shaper_payload"] == 380

    for body, field in (
        ({"shaper": "zvdd"}, "shaper"),
        ({"shaper": "zv", "shaper_payload": 100}, "shaper_payload"),
    ):
        bad = client.patch("/api/controller/gains", json=body, headers=AUTH)
        assert bad.status_code == 422 and bad.json()["field"] == field, bad.text
        assert f"gain {field} must be" in bad.json()["detail"]
    assert client.get("/api/controller").json()["gains"]["shaper"] == "ei"
    off = client.patch("/api/controller/gains", json={"shaper": "none"}, headers=AUTH)
    assert off.status_code == 200 and off.json()["gains"]["shaper"] == "none"


def test_the_preflight_of_a_shaped_controller_is_the_controllers(client):
    """Shaped or not, the same verdict and margins (the loop's poles are the controller's);
    a shaped LQR is judged with the K it is given, then again with its own."""

    def verdict(body):
        response = client.post("/api/controller/preflight", json=body, headers=AUTH)
        assert response.status_code == 200, response.text
        return response.json()

    for name in ("pd", "pidp"):
        plain, shaped = verdict({"type": name}), verdict({"type": name, "shaper": "zvd"})
        assert shaped["verdict"] == plain["verdict"] == "stable"
        for key in ("gain_margin", "phase_margin_deg"):
            assert shaped["analysis"][key] == pytest.approx(plain["analysis"][key], rel=1e-6)
    first = verdict({"type": "lqr", "shaper": "ei"})
    with_k = verdict({"type": "lqr", "shaper": "ei", "K": STABLE_LQR_K})
    assert with_k["verdict"] == "stable"
    assert with_k["analysis"]["gain_margin"] != pytest.approx(first["analysis"]["gain_margin"])
    again = verdict({"type": "lqr", "shaper": "ei", "e_window_rad": 0.2})  # ki 0: no effect
    assert again["verdict"] == first["verdict"]
    assert again["analysis"]["gain_margin"] == pytest.approx(first["analysis"]["gain_margin"])
