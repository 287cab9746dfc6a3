"""The run list and the comparison page show where each run started:
runs made over REST on the simulator, one of them started where the last left the arm;
the comparison marks it and names it in a warning. Screenshots: test-output/browser/."""

from __future__ import annotations

import json
import math
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest
from browser_harness import Server, screenshot
from playwright.sync_api import Page, expect
from test_worker_homing import START_READING_DEG


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


class Operator:
    """A script with the token and the control lease."""

    def __init__(self, server: Server) -> None:
        self.server = server
        self.lease = self.send("POST", "/api/lease")["lease_id"]

    def send(self, method: str, path: str, body: Any = None) -> Any:
        headers = {
            "Authorization": f"Bearer {self.server.token}",
            "Content-Type": "application/json",
        }
        if getattr(self, "lease", None):
            headers["X-Lease-Id"] = self.lease
        request = urllib.request.Request(
            self.server.url + path,
            data=None if body is None else json.dumps(body).encode(),
            headers=headers,
            method=method,
        )
        with urllib.request.urlopen(request, timeout=60) as response:
            return json.load(response) if response.status != 204 else None

    def run(self, label: str, amplitude_deg: float, duration_s: float, home_first: bool) -> dict:
        started = self.send(
            "POST",
            "/api/runs",
            {
                "reference": {"type": "step", "amplitude_deg": amplitude_deg},
                "duration_s": duration_s,
                "home_first": home_first,
                "label": label,
            },
        )
        return self.server.wait_for(
            f"/api/runs/{started['id']}",
            lambda run: run["status"] != "running",
            timeout_s=60,
        )


def first_angle_deg(server: Server, run: dict) -> float:
    return math.degrees(server.get(f"/api/runs/{run['id']}/signals?format=json")["angle"][0])


def test_runs_show_their_start_angle_and_the_comparison_marks_one_started_elsewhere(
    server: Server, viewer_page: Page
) -> None:
    script = Operator(server)
    script.send("PUT", "/api/controller", {"type": "pd", "kp": 2.9, "kd": 1.4})
    homed = script.run("start at home", 90, 2.0, home_first=True)
    # The hold after the run leaves the arm near 90 deg: the next run starts there.
    elsewhere = script.run("start where left", 90, 1.0, home_first=False)
    script.send("DELETE", "/api/lease")
    assert homed["start_angle_deg"] == pytest.approx(first_angle_deg(server, homed), abs=0.05)
    assert abs(homed["start_angle_deg"]) <= START_READING_DEG
    assert elsewhere["start_angle_deg"] > 45

    page = viewer_page
    page.goto(server.url + "/runs.html")
    header = page.locator("#runs-table thead th").all_inner_texts()
    column = header.index("start angle")
    for run in (homed, elsewhere):
        row = page.locator(f"tr[data-run-id='{run['id']}']")
        expect(row.locator("td").nth(column)).to_have_text(f"{run['start_angle_deg']:.1f}°")
    screenshot(page, "runs-start-angle")

    page.goto(server.url + f"/compare.html?runs={homed['id']},{elsewhere['id']}")
    warning = page.locator("#start-warning")
    expect(warning).to_be_visible()
    expect(warning).to_contain_text(
        f"#{elsewhere['id']} start where left from {elsewhere['start_angle_deg']:.1f}°"
    )
    expect(warning).to_contain_text(f"#{homed['id']} start at home")
    start_row = page.locator("#gains-table tbody tr", has_text="start angle")
    expect(start_row.locator("td.start-differs")).to_have_count(1)
    expect(start_row.locator("td.start-differs")).to_have_text(
        f"{elsewhere['start_angle_deg']:.1f}°"
    )
    expect(page.locator("#metrics-table thead th.start-differs")).to_contain_text(
        f"#{elsewhere['id']}"
    )
    page.locator("#gains-table").scroll_into_view_if_needed()
    screenshot(page, "compare-start-angles")

    # Runs that started within 1 deg of each other: no warning.
    page.goto(server.url + f"/compare.html?runs={homed['id']}")
    expect(page.locator("#gains-table tbody tr", has_text="start angle")).to_be_visible()
    expect(warning).to_be_hidden()
