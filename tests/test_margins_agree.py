"""One loop, one margin: the Live page's pre-flight (POST /api/controller/preflight), a
benchmark row and `flexlab analyze --json` report the same gain and phase margins for every
linear controller on every thesis payload (the margins solved on the loop gain itself, not
read off a grid each caller chose)."""

import json

import control
import pytest
from test_api import AUTH, make_client

from backend.cli import main as flexlab
from backend.control.registry import build_controller
from backend.design.frequency import analyse_loop, frequency_grid
from backend.simulation.benchmark import benchmark_row
from hardware.params import PAYLOADS, payload_model

CONTROLLERS = ("lqg", "lqr", "pd", "pidp")


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("margins")) as test_client:
        yield test_client


def _cli(capsys, controller: str, payload_g: int) -> dict:
    argv = ["analyze", "--controller", controller, "--payload", str(payload_g), "--json"]
    assert flexlab(argv) == 0
    # Its one JSON line (the app's threads may print beside it while it runs).
    out = capsys.readouterr().out.splitlines()
    return json.loads(next(line for line in out if line.startswith("{")))


@pytest.mark.parametrize("payload_g", sorted(PAYLOADS))
def test_live_benchmark_and_cli_show_one_margin(client, capsys, payload_g):
    response = client.put("/api/plant", json={"model": f"thesis:{payload_g}"}, headers=AUTH)
    assert response.status_code == 200, response.text
    for controller in CONTROLLERS:
        live = client.post(
            "/api/controller/preflight", json={"type": controller}, headers=AUTH
        ).json()["analysis"]
        row = benchmark_row(controller, payload_g, 20.0, seed=0, duration_s=0.1)
        cli = _cli(capsys, controller, payload_g)
        for key in ("gain_margin", "phase_margin_deg"):
            shown = (live[key], row[key], cli[key])
            assert None not in shown, (controller, payload_g, key, shown)
            assert shown == pytest.approx((cli[key],) * 3, rel=1e-5), (controller, key)
        assert f"{live['gain_margin']:.2f}" == f"{cli['gain_margin']:.2f}"


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_margins_do_not_depend_on_the_plotted_grid(controller):
    model = payload_model(380)
    built = build_controller(controller, model=model)
    default = analyse_loop(built, model)
    for points in (40, 1000):
        omega = frequency_grid(model, built.dt, points)
        coarse = analyse_loop(built, model, omega)
        assert coarse.response.shape == omega.shape
        assert coarse.gain_margin == default.gain_margin
        assert coarse.phase_margin_deg == default.phase_margin_deg
    # python-control on a grid fine enough to resolve every crossing agrees.
    dense = analyse_loop(built, model, frequency_grid(model, built.dt, 2_000))
    gm, pm, *_ = control.stability_margins(control.frd(dense.response, dense.omega))
    assert (gm, pm) == pytest.approx((default.gain_margin, default.phase_margin_deg), rel=1e-3)
