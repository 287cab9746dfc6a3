"""The force dialog's promise, in Chromium against the real app on the simulator: "the
oscillation watchdog still trips the E-stop if it chatters". The LQR with the Kalman
observer, forced past the pre-flight, chatters on a 100 deg step and the page shows the
E-stop latched with the oscillation reason within seconds. Screenshot:
test-output/browser/live-chatter-trip.png.
"""

from __future__ import annotations

from browser_harness import Server, screenshot
from playwright.sync_api import Page, expect
from test_live_page import (  # noqa: F401 (the fixtures)
    newest_run,
    no_page_errors,
    operator,
    set_run_fields,
)

TRIP_SHOWN_MS = 5_000
"""The watchdog trips within 1 s of the step; the page shows it at its next status."""


def test_a_forced_chattering_lqr_trips_the_estop_and_the_page_says_why(
    server: Server,
    operator: Page,  # noqa: F811
) -> None:
    page = operator
    page.select_option("#controller-type", "lqr")
    expect(page.locator("#message")).to_contain_text("controller lqr applied")
    dialog = page.locator("#force-dialog")
    expect(dialog).to_contain_text("The oscillation watchdog still trips the E-stop if it chatters")
    page.locator("#choices select[data-gain=observer]").select_option("kalman")
    expect(dialog).to_be_visible()
    expect(dialog).to_contain_text("observer kalman: predicted unstable")
    dialog.get_by_role("button", name="Force it").click()
    server.wait_for("/api/status", lambda s: s["controller"]["gains"].get("observer") == "kalman")

    set_run_fields(page, "forced kalman", amplitude="100", duration="6")
    page.uncheck("#home-first")
    page.click("#run-start")
    expect(dialog).to_be_visible()
    dialog.get_by_role("button", name="Force it").click()
    estop = page.locator(".estop-state")
    expect(estop).to_contain_text(
        "E-STOP LATCHED: oscillation: effort chattering at", timeout=TRIP_SHOWN_MS
    )
    expect(estop).to_contain_text("A limit on")
    expect(page.locator("#run-state")).to_contain_text("aborted: oscillation: effort chattering")
    screenshot(page, "live-chatter-trip")
    run = server.wait_for(
        f"/api/runs/{newest_run(server, 'forced kalman')['id']}",
        lambda r: r["status"] == "aborted",
    )
    assert run["status"] == "aborted" and run["reason"].startswith("oscillation: effort chattering")
    assert run["gains"]["observer"] == "kalman"
    status = server.get("/api/status")
    assert status["estop"] and status["estop_reason"] == run["reason"]
