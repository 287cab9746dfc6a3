"""Every page says how a run went and what ran: the Runs table's verdict, plant and forced
columns and its filter's scheduled and open-loop entries; Compare's verdict, forced and
plant rows and the shaper "none" (never NaN); the Live page's plant and the verdict of a
run the moment it ends. Runs made over REST on the simulator. Screenshots:
test-output/browser/runs-verdicts.png, compare-verdicts.png, live-run-verdict.png."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
from browser_harness import Server, screenshot
from playwright.sync_api import Page, expect

SCHEDULED = {"type": "scheduled"}
SOFT_PD = {"type": "pd", "kp": 0.2, "kd": 0.5}
"""Too soft to move the arm far against friction: completed, ended far from the target."""
DIFFERENCE_LQR = {"type": "lqr", "observer": "difference"}
"""Predicted unstable on the 0 g model: runs only forced."""
PLOTLY_PAGE_LOAD_MS = 120_000
"""A page with Plotly (3.5 MB of script parsed before `load`) took 45 s to load with four
test suites on the 2 cores, and the Live page's thread answered 10 s late while plotting:
a bound for the page's loading and answering, not for what it shows."""


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def run(server: Server, label: str, controller: dict, amplitude_deg: float, duration_s: float,
        **extra: Any) -> dict:  # fmt: skip
    body = {
        "controller": controller,
        "reference": {"type": "step", "amplitude_deg": amplitude_deg},
        "duration_s": duration_s,
        "home_first": True,
        "label": label,
        **extra,
    }
    status, started = server.send("POST", "/api/runs", body)
    assert status == 201, started
    stored = server.wait_for(
        f"/api/runs/{started['id']}", lambda r: r["status"] != "running", timeout_s=60
    )
    if server.get("/api/status")["estop"]:  # a forced unstable loop may trip the watchdog
        assert server.send("POST", "/api/estop/reset")[0] == 200
    server.wait_for("/api/status", lambda s: not s["holding"], timeout_s=30)
    return stored


@pytest.fixture(scope="module")
def runs(server: Server) -> dict[str, dict]:
    return {
        "ok": run(server, "settles", SCHEDULED, 40.0, 3.0),
        "failed": run(server, "too soft", SOFT_PD, 60.0, 1.0),
        "forced": run(server, "forced", DIFFERENCE_LQR, 0.0, 0.1, force=True),
    }


def test_the_runs_table_shows_verdicts_plants_and_forced_and_filters_scheduled(
    server: Server, viewer_page: Page, runs: dict[str, dict]
) -> None:
    ok, failed, forced = runs["ok"], runs["failed"], runs["forced"]
    assert (ok["verdict"], failed["verdict"]) == ("ok", "failed")
    page = viewer_page
    page.goto(server.url + "/runs.html")
    header = page.locator("#runs-table thead th").all_inner_texts()
    verdict, plant, forced_column = (header.index(h) for h in ("verdict", "plant", "forced"))
    for stored in runs.values():
        cells = page.locator(f"tr[data-run-id='{stored['id']}'] td")
        badge = cells.nth(verdict).locator(".badge")
        expect(badge).to_have_attribute("data-verdict", stored["verdict"])
        for finding in stored["findings"]:
            expect(cells.nth(verdict)).to_contain_text(finding)
        expect(cells.nth(plant)).to_have_text("thesis:0")
        expect(cells.nth(forced_column)).to_have_text("forced" if stored["forced"] else "–")
    assert forced["forced"] is True
    failed_cell = page.locator(f"tr[data-run-id='{failed['id']}'] td").nth(verdict)
    expect(failed_cell).to_contain_text("from the target")
    screenshot(page, "runs-verdicts")

    options = page.locator("select[name=controller] option").evaluate_all(
        "(options) => options.map((o) => o.value)"
    )
    assert {"scheduled", "open_loop"} <= set(options)
    page.select_option("select[name=controller]", "scheduled")
    expect(page.locator(f"tr[data-run-id='{failed['id']}']")).to_have_count(0)
    expect(page.locator(f"tr[data-run-id='{ok['id']}']")).to_be_visible()


def test_compare_shows_verdicts_forced_plant_and_the_shaper_none(
    server: Server, viewer_page: Page, runs: dict[str, dict]
) -> None:
    ids = [runs[k]["id"] for k in ("ok", "failed", "forced")]
    page = viewer_page
    page.goto(
        server.url + f"/compare.html?runs={','.join(map(str, ids))}", timeout=PLOTLY_PAGE_LOAD_MS
    )
    verdict_row = page.locator("#metrics-table tbody tr.verdict-row")
    expect(verdict_row.locator(".badge")).to_have_count(3)
    badges = verdict_row.locator(".badge")
    for i, key in enumerate(("ok", "failed", "forced")):
        expect(badges.nth(i)).to_have_attribute("data-verdict", runs[key]["verdict"])
    gains = page.locator("#gains-table")

    def row(name: str):
        heading = page.locator("th", has_text=re.compile(f"^{name}$"))
        return gains.locator("tbody tr").filter(has=heading).locator("td")

    expect(row("forced")).to_have_text(["–", "–", "forced"])
    expect(row("plant")).to_have_text(["thesis:0"] * 3)
    expect(row("shaper")).to_have_text(["none"] * 3)
    for table in ("#gains-table", "#metrics-table"):
        assert "NaN" not in page.locator(table).inner_text(), table
    verdict_row.scroll_into_view_if_needed()
    screenshot(page, "compare-verdicts")


def test_the_live_page_names_its_plant_and_says_the_verdict_when_a_run_ends(
    server: Server, viewer_page: Page
) -> None:
    page = viewer_page
    page.goto(server.url + "/", timeout=PLOTLY_PAGE_LOAD_MS)
    health = page.locator("dl.health")
    expect(page.locator("#health-plant")).to_have_text("thesis:0")
    expect(health).to_contain_text("plant")
    stored = run(server, "live verdict", SOFT_PD, 60.0, 1.0)
    state = page.locator("#run-state")
    # The live plots keep the page's thread busy: on a loaded machine it answers late.
    expect(state).to_have_attribute("data-verdict", stored["verdict"], timeout=PLOTLY_PAGE_LOAD_MS)
    expect(state).to_contain_text(f"run {stored['id']} completed")
    expect(state).to_contain_text(f"Verdict {stored['verdict']}: {stored['findings'][0]}")
    expect(state).to_have_class("run-state bad")
    page.locator("#plot-pause").click(timeout=PLOTLY_PAGE_LOAD_MS)  # a still page to shoot
    state.scroll_into_view_if_needed(timeout=PLOTLY_PAGE_LOAD_MS)
    screenshot(page, "live-run-verdict")
