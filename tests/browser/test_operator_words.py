"""The pages say what is so, in an operator's words, in Chromium against the real app on
the simulator: the pre-flight names the plant it judged on; a token is checked as it is
entered (a wrong one refused in the dialog, a good one ends "enter the operator token");
control held or taken over is told with the button to press and who holds it, never the
REST to send; the measured phase of an identification sits on its fit's turn; the end of a
commissioning replaces "started"; every plot's hover label has its units; headings carry
no ticket tags, header buttons never wrap and gain names are never cut, at a narrow
(1024 px) and a wide (1600 px) window. Typed at a human's pace and at once.
Screenshots: test-output/browser/words-*.png."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import pytest
from browser_harness import Server, screenshot
from playwright.sync_api import Browser, Page, expect

PAGES = (
    "/",
    "/runs.html",
    "/compare.html",
    "/identification.html",
    "/payloads.html",
    "/design.html",
    "/benchmark.html",
    "/commission.html",
)
WIDTHS = (1024, 1600)
HUMAN_KEY_DELAY_MS = 50
REST_WORDS = re.compile(r"X-Lease-Id|POST /api|take_over|Authorization")
LOADED_MS = 90_000
"""How long an assertion waits for the page: at load 20 on this 2-core machine a first load
took 80 s to parse Plotly and GET /api/status 17 s to answer."""
ANALYSIS_TIMEOUT_MS = 180_000
"""A 4 s multisine and its fits (35 s of analysis at load 17 on this 2-core machine)."""


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def tab(browser: Browser, server: Server, errors: list[str], width=1400, token=True) -> Page:
    """A new tab (its own session: its own token and lease) `width` px wide."""
    context = browser.new_context(viewport={"width": width, "height": 900})
    if token:
        context.add_init_script(
            "if (location.protocol === 'http:')"
            f" sessionStorage.setItem('flexlab.operatorToken', {json.dumps(server.token)})"
        )
    page = context.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.set_default_timeout(LOADED_MS)
    return page


def open_live(page: Page, server: Server) -> None:
    # The first load parses Plotly (3.5 MB): over 15 s on a loaded 2-core machine.
    page.goto(server.url + "/", timeout=LOADED_MS)
    expect(page.locator("#connection")).to_have_text("open", timeout=LOADED_MS)


def type_into(page: Page, selector: str, text: str, pace: str) -> None:
    field = page.locator(selector)
    if pace == "human":
        field.click()
        field.press("Control+a")
        field.press_sequentially(text, delay=HUMAN_KEY_DELAY_MS)
    else:
        field.fill(text)


def close(page: Page, server: Server) -> None:
    page.goto("about:blank")  # pagehide: the tab gives its control lease back
    # (or, if its release is lost on a loaded machine, the lease expires: TTL 15 s)
    server.wait_for("/api/lease", lambda lease: not lease["held"], timeout_s=30)
    page.context.close()


@pytest.mark.parametrize("pace", ["human", "at once"])
def test_a_token_is_checked_as_entered_and_the_pre_flight_names_the_plant(
    server: Server, browser: Browser, page_errors: list[str], pace: str
) -> None:
    assert server.send("PUT", "/api/controller", {"type": "pd"})[0] == 200
    page = tab(browser, server, page_errors, token=False)
    try:
        open_live(page, server)
        verdict = page.locator("#preflight")
        expect(verdict).to_contain_text("enter the operator token (top right)", timeout=LOADED_MS)
        page.click("header .token-button")
        dialog = page.locator("#token-dialog")
        type_into(page, "#token-dialog input[name=token]", "not-the-token", pace)
        dialog.locator("button[value=ok]").click()
        expect(dialog.locator(".token-reason")).to_have_text(
            "That token is wrong: the server refused it. Check it and enter it again.",
            timeout=LOADED_MS,
        )
        expect(dialog).to_be_visible(timeout=LOADED_MS)
        expect(page.locator(".token-state")).to_have_text("viewer", timeout=LOADED_MS)
        assert page.evaluate("() => sessionStorage.getItem('flexlab.operatorToken')") is None
        screenshot(page, f"words-token-refused-{pace.replace(' ', '-')}")
        type_into(page, "#token-dialog input[name=token]", server.token, pace)
        page.keyboard.press("Enter")
        expect(dialog).to_be_hidden(timeout=LOADED_MS)
        expect(page.locator(".token-state")).to_have_text("operator", timeout=LOADED_MS)
        # The verdict comes at once, on the plant the loop runs, as the API names it.
        expect(verdict).to_have_text(
            re.compile(r"^pre-flight on thesis:0: stable · GM "), timeout=LOADED_MS
        )
        assert server.send("PUT", "/api/plant", {"model": "thesis:380"})[0] == 200
        expect(verdict).to_contain_text("pre-flight on thesis:380: stable · GM", timeout=LOADED_MS)
        screenshot(page, f"words-preflight-plant-{pace.replace(' ', '-')}")
    finally:
        assert server.send("PUT", "/api/plant", {"model": "thesis:0"})[0] == 200
        page.context.close()


def test_control_held_elsewhere_and_taken_over_are_told_with_the_button_to_press(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    first = tab(browser, server, page_errors, width=1024)
    second = tab(browser, server, page_errors, width=1600)
    try:
        open_live(first, server)
        open_live(second, server)
        first.click("#home")  # a control request: the first tab takes the lease
        server.wait_for("/api/lease", lambda lease: lease["held"])
        server.wait_for("/api/status", lambda s: not s["homing"], timeout_s=60)
        second.click("#home")
        message = second.locator("#message")
        expect(message).to_contain_text(
            "The Live page in another tab has control of the rig: press Take control (top"
            " right) to take it over, or wait until it lets go.",
            timeout=LOADED_MS,
        )
        expect(second.locator("header .lease-state")).to_have_text(
            "Control held by the Live page in another tab", timeout=LOADED_MS
        )
        take = second.locator("header .take-over")
        expect(take).to_be_visible(timeout=LOADED_MS)
        screenshot(second, "words-lease-held-1600")
        second.once("dialog", lambda dialog: dialog.accept())
        take.click()
        expect(take).to_be_hidden(timeout=LOADED_MS)
        # The first tab is told by its next renewal (every TTL/3 = 5 s), not its next change.
        notice = first.locator("header .lease-state")
        expect(notice).to_have_text(
            "Control taken over by the Live page in another tab", timeout=LOADED_MS
        )
        expect(first.locator("header .take-over")).to_be_visible(timeout=LOADED_MS)
        screenshot(first, "words-lease-taken-over-1024")
        for page in (first, second):
            assert not REST_WORDS.search(page.inner_text("body"))
        assert_one_line_buttons(first)
    finally:
        server.wait_for("/api/status", lambda s: not s["homing"], timeout_s=60)
        for page in (first, second):
            page.goto("about:blank")  # pagehide: gives a held lease back
            page.context.close()
        server.wait_for("/api/lease", lambda lease: not lease["held"], timeout_s=30)


def one_line(page: Page, selector: str) -> list[str]:
    """The texts of `selector`'s visible elements laid out on more than one line."""
    return page.evaluate(
        """(selector) => [...document.querySelectorAll(selector)]
            .filter((e) => e.offsetParent !== null)
            .filter((e) => {
              const range = document.createRange();
              range.selectNodeContents(e);
              const tops = new Set([...range.getClientRects()].map((r) => Math.round(r.top)));
              return tops.size > 1;
            })
            .map((e) => e.textContent)""",
        selector,
    )


def assert_one_line_buttons(page: Page) -> None:
    assert one_line(page, "header.app-header button, header.app-header nav a") == []


@pytest.mark.parametrize("width", WIDTHS)
def test_every_page_at_a_narrow_and_a_wide_window(
    server: Server, browser: Browser, page_errors: list[str], width: int
) -> None:
    """No heading or text names a ticket (an issue number, a section sign), no header button
    wraps ("E-/STOP"), with the token-dependent buttons, the Take control button and the E-stop
    reset all shown (the fullest header)."""
    page = tab(browser, server, page_errors, width=width)
    try:
        for path in PAGES:
            page.goto(server.url + path, timeout=LOADED_MS)
            page.wait_for_load_state("load")
            page.evaluate(
                """() => { for (const selector of [".take-over", ".estop-reset"])
                    document.querySelector(`header ${selector}`).hidden = false; }"""
            )
            headings = page.locator("h1, h2, h3").all_inner_texts()
            assert not [h for h in headings if re.search(r"issue", h, re.I)], (path, headings)
            assert not re.search(r"\bissue \d+|§", page.inner_text("body"), re.I), path
            assert_one_line_buttons(page)
            name = path.strip("/").removesuffix(".html") or "live"
            screenshot(page, f"words-{name}-{width}")
    finally:
        page.context.close()


@pytest.mark.parametrize("width", WIDTHS)
def test_long_gain_names_wrap_beside_their_sliders_never_cut(
    server: Server, browser: Browser, page_errors: list[str], width: int
) -> None:
    page = tab(browser, server, page_errors, width=width)
    try:
        open_live(page, server)
        page.select_option("#controller-type", "scheduled")
        expect(page.locator(".gain[data-gain=viscous_a_per_rad_s]")).to_be_visible(
            timeout=LOADED_MS
        )
        rows = page.evaluate(
            """() => [...document.querySelectorAll("#gains .gain")].map((row) => {
                const name = row.querySelector(".gain-name");
                const slider = row.querySelector("input[type=range]");
                return { gain: row.dataset.gain, text: name.textContent,
                         cut: name.scrollWidth > name.clientWidth,
                         right: name.getBoundingClientRect().right,
                         slider: slider.getBoundingClientRect().left };
            })"""
        )
        assert len(rows) > 10
        for row in rows:
            assert row["text"] == row["gain"] and not row["cut"], row
            assert row["right"] <= row["slider"], row  # the name ends before its slider
        page.locator(".gain[data-gain=viscous_a_per_rad_s]").scroll_into_view_if_needed()
        screenshot(page, f"words-gain-names-{width}")
    finally:
        close(page, server)  # its lease given back: the PD is restored without one
        assert server.send("PUT", "/api/controller", {"type": "pd"})[0] == 200


HOVER_UNITS = re.compile(r"(°|\bA\b|\bV\b|\bdB\b|\bHz\b| s\b)")


def hover_labels(page: Page) -> list[dict]:
    """Every trace of every plot of the page: its name and hover template."""
    return page.evaluate(
        """() => [...document.querySelectorAll(".js-plotly-plot")].flatMap((plot) =>
            (plot.data ?? []).map((t) => ({ plot: plot.id, name: t.name,
              hover: t.hoverinfo === "skip" ? "skip" : (t.hovertemplate ?? null) })))"""
    )


def test_the_measured_phase_sits_on_its_fits_turn_and_hovers_have_units(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    """A multisine on the simulator: G_3's measured phase drawn within a turn of the fitted
    modes' (it was 360° below), G_2's too; the result page's and the Live and Payloads
    pages' hover labels name their units."""
    # A control route sent without a lease: once no tab of an earlier test holds one.
    server.wait_for("/api/lease", lambda lease: not lease["held"], timeout_s=30)
    status, ident = server.send(
        "POST",
        "/api/identifications",
        {"kind": "multisine", "payload_label": "phase turn", "periods": 1, "settle_periods": 1},
    )
    assert status in (200, 201, 202), ident
    server.wait_for(
        f"/api/identifications/{ident['id']}",
        lambda i: i["status"] not in ("running", "analysing"),
        timeout_s=ANALYSIS_TIMEOUT_MS / 1000,
    )
    page = tab(browser, server, page_errors)
    try:
        page.goto(f"{server.url}/identification-result.html?id={ident['id']}", timeout=LOADED_MS)
        page.wait_for_selector("body[data-ready=true]")
        for plot, fit in (("bode-a", "3 fitted modes"), ("bode-b", "2 fitted modes")):
            offsets = page.evaluate(
                """([plot, fit]) => {
                  const traces = document.getElementById(plot).data;
                  const phase = (name) => traces.find((t) => t.name === name && t.yaxis === "y2");
                  const measured = phase("measured"), fitted = phase(fit);
                  return measured.x.map((f, i) => {
                    const j = fitted.x.findIndex((x) => x >= f);
                    return measured.y[i] - fitted.y[Math.max(j, 0)];
                  });
                }""",
                [plot, fit],
            )
            median = sorted(offsets)[len(offsets) // 2]
            assert abs(median) < 45.0, (plot, median)
        screenshot(page, "words-identification-phase")
        labels = hover_labels(page)
        page.goto(server.url + "/payloads.html")
        page.wait_for_selector("body[data-ready=true]")
        labels += hover_labels(page)
        open_live(page, server)
        page.wait_for_function(
            "() => (document.getElementById('live-plot').data ?? []).length >= 4"
        )
        labels += hover_labels(page)
        assert len(labels) > 10
        for label in labels:
            assert label["hover"] == "skip" or HOVER_UNITS.search(label["hover"] or ""), label
    finally:
        close(page, server)


def test_the_end_of_a_commissioning_replaces_its_started_message(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    page = tab(browser, server, page_errors)
    try:
        page.goto(server.url + "/commission.html", timeout=LOADED_MS)
        page.fill("#cm-label", "words cup")
        page.click("#cm-start")
        message = page.locator("#message")
        expect(message).to_have_text(re.compile(r"^commissioning \d+ started$"), timeout=LOADED_MS)
        commissioning = int(message.inner_text().split()[1])
        page.click("#cm-cancel")
        expect(message).to_have_text(
            re.compile(rf"^commissioning {commissioning} cancelled at “.+”$"),
            timeout=LOADED_MS,
        )
        screenshot(page, "words-commissioning-ended")
    finally:
        server.wait_for(
            "/api/status", lambda s: s["active_run"] is None and not s["homing"], timeout_s=60
        )
        close(page, server)
