"""The digital twin on the live and comparison pages, in Chromium against the
real app on the simulator: the twin's predictions of angle and strains drawn dashed over
the measured signals (the toggle on by default with a twin, hiding and showing them at a
human's pace and at once); with the twin on thesis:0 and the simulated plant switched to
thesis:380, a 30° step raises the mismatch notice naming the signals, without a trip; the
comparison page draws the runs' stored predictions and says which run's twin mismatched.
Screenshots: test-output/browser/twin-*.png.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import test_live_page
from browser_harness import Server, page_control, screenshot
from playwright.sync_api import Page, expect

operator = test_live_page.operator
"""The fixture: a fresh operator tab on the live page (token given, PD 2.9/1.4)."""

RUN_TIMEOUT_S = 30.0
PLANT_SWITCH_TIMEOUT_MS = 60_000
"""A worker restarted on a new plant: 3-8 s at load 9-14 on 2 cores, more when loaded."""
TWIN_SIGNALS = {"angle", "base_strain", "second_strain"}

PREDICTED_TRACES = """(plotId) => (document.getElementById(plotId).data ?? [])
    .filter((t) => t.meta?.predicted)
    .map((t) => ({channel: t.meta.predicted, name: t.name, dash: t.line.dash,
                  finite: Array.from(t.y).filter(Number.isFinite).length}))"""


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


@pytest.fixture(scope="module", autouse=True)
def twin_on_thesis_0(server: Server) -> None:
    """The twin models the thesis's 0 g arm, the plant the simulator starts with."""
    assert server.get("/api/status")["plant"] == "thesis:0"
    status, body = server.send("PUT", "/api/twin", {"model": "thesis:0"})
    assert status == 200, body


def predicted_traces(page: Page, plot_id: str = "live-plot") -> list[dict]:
    return page.evaluate(PREDICTED_TRACES, plot_id)


def wait_for_predicted(page: Page, shown: bool, plot_id: str = "live-plot") -> None:
    """Until the plot has the three dashed predictions with data (shown) or none."""
    check = (
        "(traces) => traces.length === 3 && traces.every((t) => t.finite > 20)"
        if shown
        else "(traces) => traces.length === 0"
    )
    page.wait_for_function(f"(plotId) => ({check})(({PREDICTED_TRACES})(plotId))", arg=plot_id)


def start_run(page: Page, label: str, amplitude: str, duration: str, home_first: bool) -> None:
    page.select_option("#reference-type", "step")
    page.fill("#reference-amplitude", amplitude)
    page.fill("#run-duration", duration)
    page.fill("#run-label", label)
    page.set_checked("#home-first", home_first)
    page.click("#run-start")
    expect(page.locator("#message")).to_contain_text("started")


def finished_run(server: Server, label: str) -> dict:
    runs = server.wait_for(
        f"/api/runs?label={label.replace(' ', '%20')}",
        lambda page: any(r["label"] == label and r["status"] != "running" for r in page["items"]),
        RUN_TIMEOUT_S,
    )
    run = next(r for r in runs["items"] if r["label"] == label)
    return server.get(f"/api/runs/{run['id']}")


def test_the_twins_predictions_are_drawn_and_toggled(server: Server, operator: Page) -> None:
    page = operator
    toggle = page.locator("#twin-toggle")
    expect(toggle).to_be_enabled()
    expect(toggle).to_be_checked()  # on by default: a twin is present
    expect(page.locator("#health-twin")).to_contain_text("thesis:0")
    wait_for_predicted(page, shown=True)
    traces = predicted_traces(page)
    assert {t["channel"] for t in traces} == {f"predicted_{s}" for s in TWIN_SIGNALS}
    assert all(t["dash"] == "dash" for t in traces)
    assert page.eval_on_selector("#live-plot", "(p) => p.dataset.twinShown") == "true"

    expect(page.locator("#twin-notice")).to_be_hidden()
    screenshot(page, "twin-overlay")

    # At a human's pace: off, and the measured traces stay.
    page.click("#twin-toggle", delay=80)
    wait_for_predicted(page, shown=False)
    angle = page.evaluate(
        "() => document.getElementById('live-plot').data.filter((t) => t.name === 'angle').length"
    )
    assert angle == 1
    # At once: on, off, on without a pause; the plot follows the last.
    for _ in range(3):
        toggle.click()
    expect(toggle).to_be_checked()
    wait_for_predicted(page, shown=True)


def test_a_plant_the_twin_does_not_model_raises_the_mismatch_notice(
    server: Server, operator: Page
) -> None:
    page = operator
    # A step on the plant the twin models: no notice.
    start_run(page, "twin matched", amplitude="20", duration="1", home_first=True)
    matched = finished_run(server, "twin matched")
    assert matched["status"] == "completed", matched
    expect(page.locator("#twin-notice")).to_be_hidden()
    assert matched["twin"]["mismatch"] is False

    status, body = page_control(page, "PUT", "/api/plant", {"model": "thesis:380"})
    assert status == 200, body
    server.wait_for(
        "/api/status",
        lambda s: s["plant"] == "thesis:380" and s["worker_alive"],
        PLANT_SWITCH_TIMEOUT_MS / 1000,
    )
    twin = server.get("/api/twin")
    assert twin["model"] == "thesis:0"  # a plant switch keeps the twin
    expect(page.locator("#health-twin")).to_contain_text("thesis:0")

    start_run(page, "twin mismatched", amplitude="30", duration="2", home_first=True)
    notice = page.locator("#twin-notice")
    expect(notice).to_be_visible(timeout=RUN_TIMEOUT_S * 1000)
    expect(notice).to_contain_text("Twin mismatch")
    expect(notice).to_contain_text("thesis:0")
    expect(notice).to_contain_text("A notice only")
    named = set(page.eval_on_selector("#twin-notice", "(n) => n.dataset.signals").split(","))
    assert named and named <= TWIN_SIGNALS
    screenshot(page, "twin-mismatch")

    run = finished_run(server, "twin mismatched")
    assert run["status"] == "completed", run  # a notice, not a trip
    assert server.get("/api/status")["estop"] is False
    assert run["twin"]["mismatch"] is True and run["twin"]["model"] == "thesis:0"

    # The comparison page: both runs' stored predictions, and which twin mismatched.
    page.goto(f"{server.url}/compare.html?runs={matched['id']},{run['id']}")
    page.wait_for_function(
        f"() => document.getElementById('compare-plot').dataset.runsShown"
        f" === '{matched['id']},{run['id']}'"
    )
    assert predicted_traces(page, "compare-plot") == []
    page.check("#twin-toggle")
    page.wait_for_function(
        f"(plotId) => {{ const traces = ({PREDICTED_TRACES})(plotId);"
        " return traces.length === 6 && traces.every((t) => t.finite > 100); }",
        arg="compare-plot",
    )
    twin_row = page.locator("#metrics-table tbody tr", has_text="twin")
    expect(twin_row.locator("td").nth(0)).to_contain_text("matched thesis:0")
    expect(twin_row.locator("td").nth(1)).to_contain_text("mismatch")
    expect(twin_row.locator("td").nth(1)).to_have_class("number start-differs")
    screenshot(page, "twin-compare")
