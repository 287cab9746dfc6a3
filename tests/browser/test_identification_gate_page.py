"""The quality gate in Chromium: a real bad fit (the multisine on the thesis's rigid gears,
tests/garbage_gears.py, imported as a run and analysed by the app) is `rejected` with its
reasons in the list and on its result page, not offered on the Payloads and Design pages,
and offered there once the operator accepts it (a confirm, dismissed first).
Screenshots: test-output/browser/identification-rejected*.png."""

from __future__ import annotations

import io
import json
import urllib.request
from collections.abc import Iterator

import numpy as np
import pytest
from browser_harness import Server, open_as_operator, screenshot
from garbage_gears import GARBAGE_DELAY, assert_garbage_reasons, garbage_table
from playwright.sync_api import Page, expect

from backend.simulation.runner import COLUMNS

LABEL = "rigid gears 0 g"
MODEL = f"identified:{LABEL}"
ANALYSIS_TIMEOUT_S = 60.0
"""One multisine fit in the process pool (2.5 s idle), on a loaded machine."""


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def import_garbage(server: Server) -> int:
    text = io.StringIO()
    table = garbage_table()
    np.savetxt(text, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
    request = urllib.request.Request(
        f"{server.url}/api/runs/import?label=rigid%20gears&payload_g=0",
        method="POST",
        data=text.getvalue().encode(),
        headers={"Authorization": f"Bearer {server.token}", "Content-Type": "text/csv"},
    )
    with urllib.request.urlopen(request, timeout=30) as response:
        assert response.status == 201
        return json.load(response)["id"]


@pytest.fixture(scope="module")
def rejected(server: Server) -> dict:
    run_id = import_garbage(server)
    body = {
        "kind": "multisine",
        "run_id": run_id,
        "payload_label": LABEL,
        "delay_samples": GARBAGE_DELAY,
    }
    status, started = server.send("POST", "/api/identifications", body)
    assert status == 202, started
    ident = server.wait_for(
        f"/api/identifications/{started['id']}",
        lambda i: i["status"] not in ("running", "analysing"),
        ANALYSIS_TIMEOUT_S,
    )
    assert ident["status"] == "rejected", ident["error"]
    return ident


def offered(page: Page, server: Server) -> tuple[bool, bool]:
    """Whether the model is on the Payloads page's tables, and in the Design page's model
    choices."""
    page.goto(server.url + "/payloads.html")
    page.wait_for_selector("body[data-ready=true]")
    on_payloads = MODEL in page.inner_text("#table-g1")
    page.goto(server.url + "/design.html")
    page.wait_for_function("() => document.querySelector('.model-select').options.length > 0")
    choices = page.eval_on_selector_all(
        ".model-select option", "(options) => options.map((o) => o.value)"
    )
    return on_payloads, MODEL in choices


def test_a_rejected_identification_is_shown_and_offered_only_once_accepted(
    server: Server, operator_page: Page, rejected: dict
) -> None:
    page = operator_page
    ident_id = rejected["id"]
    reasons = rejected["rejection_reasons"]
    assert_garbage_reasons(reasons)

    open_as_operator(page, server, "/identification.html")
    row = page.locator(f"#ident-table tr[data-ident-id='{ident_id}']")
    expect(row.locator(".badge")).to_have_text("rejected")
    expect(row.locator(".ident-reason")).to_contain_text(reasons[0])
    screenshot(page, "identification-rejected-list")

    assert offered(page, server) == (False, False)

    page.goto(f"{server.url}/identification-result.html?id={ident_id}")
    page.wait_for_selector("body[data-ready=true]")
    expect(page.locator("#result-status")).to_have_text("rejected")
    expect(page.locator("#verdict-title")).to_contain_text("not offered as a model")
    expect(page.locator("#verdict-reasons li")).to_have_text(reasons)
    assert page.evaluate("() => document.getElementById('bode-a').data.length") > 0
    screenshot(page, "identification-rejected")

    asked: list[str] = []
    page.once("dialog", lambda dialog: (asked.append(dialog.message), dialog.dismiss()))
    page.click("#verdict-accept")
    expect(page.locator("#verdict-accept")).to_be_visible()
    assert reasons[0] in asked[0] and MODEL in asked[0]
    assert server.get(f"/api/identifications/{ident_id}")["accepted_at"] is None

    page.once("dialog", lambda dialog: dialog.accept())
    page.click("#verdict-accept")
    expect(page.locator("#verdict-accepted")).to_contain_text("accepted by operator at")
    expect(page.locator("#result-status")).to_have_text("rejected · accepted")
    expect(page.locator("#verdict-accept")).to_be_hidden()
    expect(page.locator("#verdict-title")).to_contain_text("offered as a model")
    screenshot(page, "identification-rejected-accepted")
    assert server.get(f"/api/identifications/{ident_id}")["accepted_at"] is not None

    assert offered(page, server) == (True, True)
    page.goto(server.url + "/payloads.html")
    page.wait_for_selector("body[data-ready=true]")
    friction = page.locator("#table-friction tbody tr", has_text=MODEL)
    expect(friction).to_contain_text("thesis default")
    screenshot(page, "identification-rejected-payloads")
