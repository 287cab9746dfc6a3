"""The Commission page in Chromium against the real app on the simulator.

A commissioning started from the page (the label typed at a human's pace) shows its steps
with live progress and the running step's signals from the stream, and ends `cancelled`
with its reason when Cancel is clicked; a start the rig refuses (a run active) says why;
bad values are named before anything is sent. A completed commissioning (a whole one
takes the rig two minutes, more than this file's budget: its row is stored as the service
stores one, with a real verification pair simulated on the 150 g model) shows each step's
result, the verification overlay with its agreement, "Use this controller" makes its
controller the live one, and "Download report" saves the self-contained report.
Screenshots: test-output/browser/commission-*.png.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_live_page
from browser_harness import Server, page_control, screenshot
from playwright.sync_api import Page, expect
from sqlmodel import Session

from backend.app.plant_models import thesis_models
from backend.control.registry import build_controller
from backend.simulation.benchmark import benchmark_metrics, gains_of
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from backend.storage.commissionings import (
    Commissioning,
    CommissioningStatus,
    create_commissioning,
    update_commissioning,
)
from backend.storage.database import create_db_engine
from hardware.plant import Plant, PlantOptions

operator = test_live_page.operator
"""The fixture: a fresh operator tab on the live page (token given, PD 2.9/1.4, the rig idle)."""

HUMAN_KEY_DELAY_MS = 50
VERIFY_STEP_DEG = 60.0
VERIFY_DURATION_S = 4.0
SIGNAL_POINTS = 1000
STEPS = ("home", "friction", "rigid", "strain", "model", "design", "verification")


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def database_of(server: Server, tmp_path_factory: pytest.TempPathFactory) -> str:
    """The URL of this module's server's SQLite database (conftest's `flexlab-data<N>`,
    the newest: the module's server was made last)."""
    made = [d for d in tmp_path_factory.getbasetemp().glob("flexlab-data*") if d.is_dir()]
    numbered = [d for d in made if d.name.removeprefix("flexlab-data").isdigit()]
    dirs = sorted(numbered, key=lambda d: int(d.name.removeprefix("flexlab-data")))
    database = dirs[-1] / "flexlab.db"
    assert database.exists(), database
    return f"sqlite:///{database}"


def decimated(t: np.ndarray, **channels: np.ndarray) -> dict[str, list[float]]:
    stride = max(1, math.ceil(len(t) / SIGNAL_POINTS))
    return {"t": t[::stride].tolist(), **{k: v[::stride].tolist() for k, v in channels.items()}}


def verification_pair(server: Server) -> dict[str, Any]:
    """The verification part of a completed commissioning, real: the scheduled controller
    on the thesis's 150 g model, measured on the full simulator (friction, backlash, noise)
    and predicted on it without noise; their metrics and agreement as the procedure gives
    them, and the controller's pre-flight from the app."""
    model = next(m for m in thesis_models() if m.payload_g == 150)
    controller = build_controller("scheduled", {}, model=model.model)
    gains = json.loads(json.dumps(gains_of(controller), default=str))
    runs = {}
    for name, options in (
        ("measured", PlantOptions()),
        ("predicted", PlantOptions(noise=False, quantisation=False)),
    ):
        controller = build_controller("scheduled", {}, model=model.model)
        plant = Plant(model.model, options=options, seed=1)
        result = simulate(plant, controller, Reference("step", VERIFY_STEP_DEG), VERIFY_DURATION_S)
        # The step response's metrics (the linear verdict's margins are the pre-flight's).
        metrics = benchmark_metrics(result, controller, model.model, VERIFY_STEP_DEG, linear={})
        signals = decimated(
            result.t,
            angle=result.angle,
            effort=result.effort,
            base_strain=result.base_strain,
            second_strain=result.second_strain,
        )
        runs[name] = {"metrics": metrics, "signals": signals, "result": result}
    status, preflight = server.send(
        "POST", "/api/controller/preflight", {"type": "scheduled", **gains}
    )
    assert status == 200, preflight
    difference = np.degrees(runs["measured"]["result"].angle - runs["predicted"]["result"].angle)
    rms = float(np.sqrt(np.mean(difference**2)))
    return {
        "model": model,
        "controller": {"type": "scheduled", "gains": gains, "preflight": preflight},
        "predicted": {**runs["predicted"]["metrics"], "signals": runs["predicted"]["signals"]},
        "measured": {**runs["measured"]["metrics"], "signals": runs["measured"]["signals"]},
        "agreement": {
            "angle_rms_deg": rms,
            "angle_max_deg": float(np.max(np.abs(difference))),
            "within_target": rms <= 2.0,
        },
    }


@pytest.fixture(scope="module")
def completed(server: Server, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A completed commissioning stored as the service stores one."""
    pair = verification_pair(server)
    model = pair["model"]
    engine = create_db_engine(database_of(server, tmp_path_factory))
    with Session(engine) as session:
        row = create_commissioning(
            session,
            Commissioning(payload_label="browser 150 g cup", verify_step_deg=VERIFY_STEP_DEG),
        )
        public = {
            **model.public(),
            "id": f"commissioned:{row.id}",
            "source": "commissioned",
            "label": row.payload_label,
            "payload_g": None,
        }
        r = model.model.rigid
        results = {
            "friction": {
                "breakaway_a": {"positive": 0.321, "negative": -0.318, "combined": 0.3195},
                "kinetic_a": {"positive": 0.221, "negative": -0.219, "combined": 0.22},
                "identification_id": None,
                "rig_time_s": 24.0,
            },
            "rigid": {"b1": r.b1, "a2": r.a2, "a3": r.a3, "identification_id": None},
            "strain": {
                "base_modes": public["base_modes"],
                "second_modes": public["second_modes"],
                "identification_id": None,
            },
            "model_id": public["id"],
            "model": {"G_R": {"b1": r.b1, "a2": r.a2, "a3": r.a3}},
            "payload_estimate_g": 150,
            "controller": pair["controller"],
            "predicted": pair["predicted"],
            "measured": pair["measured"],
            "agreement": pair["agreement"],
            "time_optimal_s": 0.9,
            "steps": {step: {"status": "completed", "rig_time_s": 10.0} for step in STEPS},
        }
        update_commissioning(
            session,
            row.id,
            status=CommissioningStatus.completed,
            step="verification",
            progress=1.0,
            eta_s=0.0,
            results=results,
            model=public,
            rig_time_s=70.0,
        )
        row_id = row.id
    engine.dispose()
    return {"id": row_id, "results": results, "model": public}


def listed(server: Server) -> list[dict]:
    page = server.get("/api/commissioning")
    return page["items"] if isinstance(page, dict) else page


def test_a_commissioning_started_from_the_page_follows_its_steps_and_cancels(
    server: Server, operator: Page
) -> None:
    page = operator
    page.goto(server.url + "/commission.html")
    expect(page.locator("header.app-header nav a[aria-current=page]")).to_have_text("Commission")
    before = len(listed(server))

    # Bad values are named, and nothing is sent.
    page.fill("#cm-step", "100")
    page.click("#cm-start")
    expect(page.locator("#message")).to_contain_text("payload label: enter 1 to 100 characters")
    page.fill("#cm-label", "browser cup")
    page.fill("#cm-step", "200")
    page.click("#cm-start")
    expect(page.locator("#message")).to_contain_text("verification step: enter 5° ≤ |step| ≤ 120°")
    assert len(listed(server)) == before

    # A start the rig refuses (a run is active) says why, plainly.
    status, run = server.send(
        "POST", "/api/runs", {"reference": {"type": "step", "amplitude_deg": 5}, "duration_s": 30}
    )
    assert status == 201, run
    page.fill("#cm-step", "100")
    page.click("#cm-start")
    expect(page.locator("#message")).to_contain_text("Start refused:")
    assert len(listed(server)) == before
    assert page_control(page, "POST", f"/api/runs/{run['id']}/stop")[0] == 200
    server.wait_for("/api/status", lambda s: s["active_run"] is None)

    # Typed at a human's pace, started: its steps, progress and live signals.
    page.fill("#cm-label", "")
    page.type("#cm-label", "browser cup", delay=HUMAN_KEY_DELAY_MS)
    page.fill("#cm-step", "")
    page.type("#cm-step", "90", delay=HUMAN_KEY_DELAY_MS)
    page.click("#cm-start", delay=80)
    expect(page.locator("#cm-status")).to_have_text("running")
    expect(page.locator("#cm-title")).to_contain_text("browser cup · step 90°")
    expect(page.locator("#cm-start")).to_be_disabled()
    expect(page.locator("#cm-steps li")).to_have_count(7)
    expect(page.locator("#cm-steps li[data-step=friction]")).to_have_attribute(
        "data-state", "running", timeout=30_000
    )
    expect(page.locator("#cm-steps li[data-step=home]")).to_have_attribute(
        "data-state", "completed"
    )
    expect(page.locator("#cm-steps li[data-step=verification]")).to_have_attribute(
        "data-state", "pending"
    )
    expect(page.locator("#cm-progress-text")).to_contain_text("Friction")
    expect(page.locator("#cm-progress-text")).to_contain_text("left")
    page.wait_for_function(
        "() => Number(document.getElementById('cm-live-plot').dataset.samplesShown) > 300"
    )
    page.wait_for_function("() => Number(document.getElementById('cm-progress').value) > 0")
    commissioning_id = int(page.inner_text("#cm-title").split()[1])
    assert server.get(f"/api/commissioning/{commissioning_id}")["status"] == "running"
    assert f"id={commissioning_id}" in page.url
    screenshot(page, "commission-running")

    page.click("#cm-cancel")
    expect(page.locator("#cm-status")).to_have_text("cancelled")
    expect(page.locator("#cm-reason")).to_be_visible()
    expect(page.locator("#cm-reason")).to_contain_text("Cancelled at “Friction (current ramps)”")
    expect(page.locator("#cm-steps li[data-step=verification]")).to_have_attribute(
        "data-state", "not run"
    )
    expect(page.locator("#cm-use")).to_be_hidden()  # nothing offered
    expect(page.locator("#cm-report")).to_be_visible()  # what it reached
    expect(page.locator("#cm-start")).to_be_enabled()
    row = page.locator(f"#cm-table tr[data-commissioning-id='{commissioning_id}']")
    expect(row).to_contain_text("cancelled")
    stored = server.get(f"/api/commissioning/{commissioning_id}")
    assert stored["status"] == "cancelled" and stored["reason"]
    expect(page.locator("#cm-reason")).to_contain_text(stored["reason"])
    server.wait_for("/api/status", lambda s: s["active_run"] is None and s["experiment"] is None)
    assert f"commissioned:{commissioning_id}" not in {m["id"] for m in server.get("/api/models")}
    screenshot(page, "commission-cancelled")


def test_a_completed_commissioning_shows_its_results_and_overlay_and_is_used(
    server: Server, operator: Page, completed: dict[str, Any], tmp_path: Path
) -> None:
    page = operator
    results = completed["results"]
    page.goto(server.url + "/commission.html")
    row = page.locator(f"#cm-table tr[data-commissioning-id='{completed['id']}']")
    expect(row).to_contain_text("browser 150 g cup")
    row.locator("a").click()
    expect(page.locator("#cm-status")).to_have_text("completed")
    expect(page.locator("#cm-steps li[data-state=completed]")).to_have_count(7)

    # Each step's result.
    expect(page.locator("#cm-friction")).to_contain_text("breakaway combined")
    expect(page.locator("#cm-friction")).to_contain_text("0.3195")
    rigid = page.locator("#cm-rigid")
    for key in ("b1", "a2", "a3"):
        value = float(f"{results['rigid'][key]:.4g}")
        expect(rigid).to_contain_text(f"{value:g}")
    modes = len(results["strain"]["base_modes"]) + len(results["strain"]["second_modes"])
    expect(page.locator("#cm-strain tbody tr")).to_have_count(modes)
    first = results["strain"]["base_modes"][0]
    expect(page.locator("#cm-strain tbody tr").first).to_contain_text(f"{first['frequency_hz']:g}")
    expect(page.locator("#cm-controller")).to_contain_text("SCHEDULED")
    verdict = results["controller"]["preflight"]["verdict"]
    expect(page.locator(".cm-preflight")).to_have_attribute("data-verdict", verdict)

    # The verification overlay: predicted and measured, with their agreement.
    page.wait_for_function(
        f"() => document.getElementById('cm-verify-plot').dataset.drawn === '{completed['id']}'"
    )
    traces = page.evaluate(
        "() => document.getElementById('cm-verify-plot').data"
        ".map((t) => ({name: t.name, n: t.x.length, dash: t.line.dash}))"
    )
    by_name = {t["name"]: t for t in traces}
    assert by_name["measured angle"]["n"] == len(results["measured"]["signals"]["t"])
    assert by_name["predicted angle"]["dash"] == "dash"
    assert {"measured second strain", "predicted second strain"} <= set(by_name)
    agreement = results["agreement"]
    rms = float(f"{agreement['angle_rms_deg']:.4g}")
    expect(page.locator("#cm-agreement")).to_contain_text(f"{rms:g}° RMS")
    expect(page.locator("#cm-agreement")).to_have_attribute(
        "data-within-target", str(agreement["within_target"]).lower()
    )
    expect(page.locator("#cm-metrics tbody tr")).to_have_count(7)
    page.locator("#cm-verify-plot .main-svg").first.wait_for()
    screenshot(page, "commission-completed")

    # Use this controller: the live controller is the designed one.
    page.click("#cm-use")
    expect(page.locator("#cm-use-state")).to_contain_text("The live controller is now scheduled")
    live = server.get("/api/controller")
    assert live["type"] == "scheduled"
    shaper_hz = results["controller"]["gains"].get("shaper_hz")
    if shaper_hz is not None:
        assert live["gains"]["shaper_hz"] == pytest.approx(shaper_hz)

    # Download report: the self-contained HTML file.
    with page.expect_download() as download:
        page.click("#cm-report")
    saved = tmp_path / "report.html"
    download.value.save_as(saved)
    assert download.value.suggested_filename == f"commissioning-{completed['id']}.html"
    html = saved.read_text()
    assert html.lstrip().lower().startswith("<!doctype html") and "browser 150 g cup" in html
    # Self-contained: no element of it loads from the network (Plotly is inlined).
    assert re.search(r"<(script|link|img|iframe)\b[^>]*\b(src|href)=[\"']?https?:", html) is None
    assert "plotly" in html.lower()
    screenshot(page, "commission-used")

    # A reload opens the commissioning shown (its id is in the address).
    page.reload()
    expect(page.locator("#cm-title")).to_contain_text(f"commissioning {completed['id']} ")
    expect(page.locator("#cm-status")).to_have_text("completed")
