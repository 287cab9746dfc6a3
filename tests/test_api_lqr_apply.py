"""A K from the LQR design applied to the live controller: PUT /api/controller with lqr and
K, PATCH of K alone; bad K refused (422 naming the field) and nothing changed; the
observer chosen by name."""

import math

import pytest
from test_api import AUTH, make_client

from backend.control.registry import build_controller


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("lqr-apply")) as test_client:
        yield test_client


def test_a_designed_k_applies_to_the_live_lqr_and_shows_in_the_status(client):
    design = client.post("/api/design/lqr", json={"model": "thesis:0", "R": 2.0}, headers=AUTH)
    assert design.status_code == 200, design.text
    K = design.json()["K"]
    # With the default model observer this K is predicted stable on the full 0 g model
    # (with differences it is not): applied without force.
    applied = client.put("/api/controller", json={"type": "lqr", "K": K}, headers=AUTH)
    assert applied.status_code == 200, applied.text
    assert applied.json()["gains"]["K"] == K
    status = client.get("/api/status").json()
    assert status["controller"]["type"] == "lqr" and status["controller"]["gains"]["K"] == K

    halved = [k / 2 for k in K]
    patched = client.patch("/api/controller/gains", json={"K": halved, "force": True}, headers=AUTH)
    assert patched.status_code == 200, patched.text
    assert client.get("/api/controller").json()["gains"]["K"] == halved

    assert client.get("/api/status").json()["controller"]["K"] == pytest.approx(halved)

    # Without K the live LQR designs its own again, K no longer in the gains: the status
    # shows the one it runs, Eq 4-5's.
    body = {"type": "lqr", "force": True}
    plain = client.put("/api/controller", json=body, headers=AUTH).json()
    assert "K" not in plain["gains"]
    running = client.get("/api/status").json()["controller"]["K"]
    assert running[:3] == pytest.approx([2.72, 1.29, 0.40], abs=0.006)  # Eq 4-5
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)
    assert client.get("/api/status").json()["controller"]["K"] is None


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"type": "lqr", "K": [1.0] * 8}, "K"),
        ({"type": "lqr", "K": [1.0] * 8 + ["x"]}, "K"),
        ({"type": "lqr", "K": [1.0] * 8 + [True]}, "K"),
        ({"type": "lqr", "K": 3.0}, "K"),
        ({"type": "pd", "K": [1.0] * 9}, "K"),
    ],
)
def test_a_bad_k_is_a_422_naming_it_and_changes_nothing(client, body, field):
    before = client.get("/api/controller").json()
    response = client.put("/api/controller", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field and "K" in response.json()["detail"]
    assert client.get("/api/controller").json() == before


def test_a_run_can_use_a_given_k(client):
    K = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    body = {"controller": {"type": "lqr", "K": K}, "duration_s": 0.1, "label": "given K"}
    response = client.post("/api/runs", json=body, headers=AUTH)
    assert response.status_code == 201, response.text
    assert response.json()["gains"]["K"] == K
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)


def test_the_registry_uses_a_given_k_and_refuses_non_finite_ones():
    K = tuple(float(i) for i in range(9))
    assert build_controller("lqr", {"K": list(K)}).gains.K == K
    with pytest.raises(ValueError, match="gain K must be a list of 9 finite numbers"):
        build_controller("lqr", {"K": [math.nan] * 9})
    with pytest.raises(ValueError, match="gain K"):
        build_controller("lqr", {"K": [1.0] * 10})


def test_the_lqr_observer_is_chosen_by_name_and_a_bad_one_changes_nothing(client):
    body = {"type": "lqr", "observer": "kalman", "force": True}  # predicted unstable too
    chosen = client.put("/api/controller", json=body, headers=AUTH)
    assert chosen.status_code == 200, chosen.text
    assert client.get("/api/status").json()["controller"]["gains"]["observer"] == "kalman"
    bad = client.patch("/api/controller/gains", json={"observer": "luenberger"}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["field"] == "observer"
    assert "model, difference, kalman" in bad.json()["detail"]
    assert client.get("/api/controller").json()["gains"]["observer"] == "kalman"
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)


def test_the_default_observer_is_the_model_and_the_thesis_lqr_applies_without_force(client):
    """`model` is offered first (the default); the thesis's LQR with it is
    predicted stable on the full 0 g model (gain margin 1.66) and applies without force,
    while with backward differences it is refused (gain margin 0.29)."""
    lqr = next(c for c in client.get("/api/controllers").json() if c["type"] == "lqr")
    assert lqr["choices"]["observer"] == ["model", "difference", "kalman"]
    verdict = client.post("/api/controller/preflight", json={"type": "lqr"}, headers=AUTH).json()
    assert verdict["verdict"] == "stable"
    assert verdict["analysis"]["gain_margin"] == pytest.approx(1.66, abs=0.05)
    applied = client.put("/api/controller", json={"type": "lqr"}, headers=AUTH)
    assert applied.status_code == 200, applied.text
    differences = {"type": "lqr", "observer": "difference"}
    refused = client.put("/api/controller", json=differences, headers=AUTH)
    assert refused.status_code == 409 and refused.json()["detail"].startswith("predicted unstable")
    assert "observer" not in client.get("/api/controller").json()["gains"]
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)


def test_the_lqrs_integral_is_a_slider_patched_live_and_judged_by_the_pre_flight(client):
    """The catalogue offers lqr's ki (default 0: Eq 4-5's LQR) and e_window_rad (default
    0.5 rad, the recommended window) with PID's ranges; a PATCH of ki keeps the running K
    and reaches the live controller; ki 5 is predicted unstable and refused (409)."""
    entries = {c["type"]: c["gains"] for c in client.get("/api/controllers").json()}
    assert entries["lqr"]["ki"] == {"default": 0.0, "min": 0.0, "max": 20.0}
    assert entries["lqr"]["e_window_rad"] == {"default": 0.5, "min": 0.0, "max": 1.0}
    client.put("/api/controller", json={"type": "lqr"}, headers=AUTH)
    K = client.get("/api/status").json()["controller"]["K"]
    patched = client.patch("/api/controller/gains", json={"ki": 2.0}, headers=AUTH)
    assert patched.status_code == 200, patched.text
    assert patched.json()["gains"]["ki"] == 2.0
    assert client.get("/api/status").json()["controller"]["K"] == K
    refused = client.patch("/api/controller/gains", json={"ki": 5.0}, headers=AUTH)
    assert refused.status_code == 409 and refused.json()["detail"].startswith("predicted unstable")
    assert client.get("/api/controller").json()["gains"]["ki"] == 2.0
    client.put("/api/controller", json={"type": "pd"}, headers=AUTH)
