"""A commissioning's report is one self-contained HTML file. Opened in Chromium
from disk with every request but the file itself refused, it draws its figures (Plotly
inlined) and asks for nothing else. The commissioning is a completed one as the API shows
it, its verification a simulated PD step on the thesis's 150 g payload (predicted: no
noise, measured: the default simulator). (A failed one's report, with its reason, is
checked in tests/test_commissioning_app.py.)"""

from __future__ import annotations

import math
import re
from pathlib import Path

from browser_harness import OUTPUT, VIEWPORT
from playwright.sync_api import Browser, Page, Route, expect

from backend.app.commissioning.report import render_report
from backend.control.registry import build_controller
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from hardware.params import PAYLOADS
from hardware.plant import Plant, PlantOptions

THESIS = PAYLOADS[150]


def _signals(noise: bool) -> dict[str, list[float]]:
    plant = Plant(150, options=PlantOptions(noise=noise), seed=1)
    run = simulate(
        plant, build_controller("pd", {"kp": 2.9, "kd": 1.4}), Reference("step", 60.0), 4.0
    )
    keep = slice(None, None, 2)  # <= 1000 points
    return {
        name: getattr(run, name)[keep].tolist()
        for name in ("t", "angle", "effort", "base_strain", "second_strain")
    }


def _modes(modes, scale: float) -> list[dict[str, float]]:
    return [
        {"frequency_hz": m.frequency_hz * scale, "damping": m.damping, "gain": m.gain}
        for m in modes
    ]


def completed_commissioning() -> dict:
    r = THESIS.rigid
    steps = {
        "home": {"status": "completed", "rig_time_s": 1.2},
        "friction": {"status": "completed", "rig_time_s": 26.0, "identification_id": 1},
        "rigid": {"status": "completed", "rig_time_s": 40.0, "identification_id": 2},
        "strain": {"status": "completed", "rig_time_s": 12.0, "identification_id": 3},
        "verification": {"status": "completed", "rig_time_s": 6.5, "run_id": 4},
    }
    return {
        "id": 7,
        "payload_label": "150 g cup",
        "verify_step_deg": 60.0,
        "status": "completed",
        "step": "verification",
        "progress": {"fraction": 1.0, "eta_s": None},
        "reason": None,
        "rig_time_s": sum(s["rig_time_s"] for s in steps.values()),
        "model": None,
        "created_at": "2026-12-21T16:00:00Z",
        "ended_at": "2026-12-21T16:02:00Z",
        "results": {
            "friction": {
                "breakaway_a": 0.33,
                "kinetic_a": 0.215,
                "directions": [
                    {"direction": 1, "breakaway_a": 0.34, "kinetic_a": 0.22},
                    {"direction": -1, "breakaway_a": 0.32, "kinetic_a": 0.21},
                ],
                "identification_id": 1,
            },
            "rigid": {"b1": r.b1 * 1.02, "a2": r.a2 * 0.97, "a3": r.a3, "identification_id": 2},
            "strain": {
                "base_modes": _modes(THESIS.base_modes, 1.01),
                "second_modes": _modes(THESIS.second_modes, 0.99),
                "identification_id": 3,
            },
            "payload_estimate_g": 160.0,
            "model_id": "commissioned:7",
            "controller": {
                "type": "pd",
                "gains": {"kp": 2.9, "kd": 1.4},
                "preflight": {
                    "verdict": "stable",
                    "detail": "stable on commissioned:7",
                    "analysis": {"gain_margin_db": 12.0, "phase_margin_deg": 48.0},
                },
            },
            "predicted": {"overshoot": 0.03, "signals": _signals(noise=False)},
            "measured": {"overshoot": 0.034, "signals": _signals(noise=True)},
            "agreement": {"angle_rms_deg": 0.4, "angle_max_deg": 1.1, "within_target": True},
            "time_optimal_s": 0.9,
            "steps": steps,
        },
    }


def open_offline(browser: Browser, path: Path) -> tuple[Page, list[str], list[str]]:
    """The report from disk; every other request aborted and recorded."""
    page = browser.new_context(viewport=VIEWPORT).new_page()
    attempted: list[str] = []
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    url = path.as_uri()

    def route(r: Route) -> None:
        if r.request.url == url:
            r.continue_()
        else:
            attempted.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    page.goto(url)
    return page, attempted, errors


def test_the_report_draws_its_figures_and_loads_nothing_from_the_network(
    browser: Browser, tmp_path: Path
) -> None:
    c = completed_commissioning()
    path = tmp_path / "commissioning-7.html"
    path.write_text(render_report(c), encoding="utf-8")
    page, attempted, errors = open_offline(browser, path)
    for figure in ("figure-modes", "figure-angle", "figure-effort"):
        expect(page.locator(f"#{figure} .main-svg").first).to_be_visible()
    traces = page.evaluate("() => document.getElementById('figure-angle').data.map(t => t.name)")
    assert traces == ["predicted", "measured"]
    final = page.evaluate("() => document.getElementById('figure-angle').data[1].y.at(-1)")
    assert math.isclose(final, 60.0, abs_tol=3.0)
    b1 = page.locator("tr", has_text="b1").first
    expect(b1).to_contain_text(f"{THESIS.rigid.b1:.4g}")  # the thesis's, 150 g
    expect(b1).to_contain_text("+2.0 %")
    expect(page.locator("body")).to_contain_text("Table 2-3")
    expect(page.locator("body")).to_contain_text("within the 2 deg RMS target")
    # The overshoot in percent, as the Commission page shows it (stored as a fraction).
    overshoot = page.locator("tr", has_text="overshoot")
    expect(overshoot).to_have_text(re.compile(r"overshoot \[%\]\s*3\s*3\.4"))
    # Effort and strains on separate, labelled axes: amperes above, volts below.
    effort = page.evaluate(
        """() => { const plot = document.getElementById('figure-effort');
            return { axes: plot.data.map((t) => [t.name, t.yaxis]),
                     titles: [plot.layout.yaxis.title.text, plot.layout.yaxis2.title.text] }; }"""
    )
    assert effort["titles"] == ["effort [A]", "strain [V]"]
    for name, axis in effort["axes"]:
        assert axis == ("y" if name.endswith("effort") else "y2"), (name, axis)
    # Every trace's hover label names its units.
    hovers = page.evaluate(
        """() => [...document.querySelectorAll('.figure')].flatMap((p) =>
            p.data.map((t) => [t.name, t.hovertemplate ?? '']))"""
    )
    assert hovers and all(re.search(r"°|\bA\b|\bV\b|\bHz\b", h) for _, h in hovers), hovers
    page.wait_for_timeout(300)  # anything the figures would fetch late
    page.screenshot(path=str(OUTPUT / "commissioning-report.png"), full_page=True)
    page.context.close()
    assert attempted == [] and errors == []
