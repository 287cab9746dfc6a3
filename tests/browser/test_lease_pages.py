"""The control lease from pages (frontend/js/api.js), in Chromium against
the real app: one lease per page, taken once and reused, renewed by a heartbeat, released
at once when the page is closed; a second tab with the same token can E-stop, cannot reset
while the first holds the lease, and can take it over (the first is told `taken over`);
a page's control requests go out one at a time in the order they were made."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from browser_harness import OUTPUT, Server
from conftest import open_page
from playwright.sync_api import Browser, Page, expect

FETCH_LOG = """
window.fetchLog = [];
const realFetch = window.fetch;
window.fetch = (url, options = {}) => {
  const entry = `${options.method || "GET"} ${url}`;
  const lease = (options.headers || {})["X-Lease-Id"] || null;
  // Slowed, so requests that are not serialised would overlap: a lease 100 ms, a PATCH 200;
  // the others go out at once (a closing page's release must leave before it is gone).
  const delay = { "POST /api/lease": 100, "PATCH /api/controller/gains": 200 }[entry];
  window.fetchLog.push(["start", entry, lease]);
  const sent = delay
    ? new Promise((resolve) => setTimeout(resolve, delay)).then(() => realFetch(url, options))
    : realFetch(url, options);
  return sent.then(
    (response) => (window.fetchLog.push(["end", entry, lease, response.status]), response),
    (error) => {
      window.fetchLog.push(["end", entry, lease, null]);
      throw error;
    },
  );
};
"""
RUN = {
    "controller": {"type": "pd", "kp": 2.6, "kd": 1.4},
    "reference": {"type": "step", "amplitude_deg": 5.0},
    "duration_s": 0.3,
    "label": "lease ordering",
}
FIGURES: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def figures():
    yield
    (OUTPUT / "lease-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


def operator_tab(browser: Browser, server: Server, errors: list[str], clock=False) -> Page:
    """A tab of the live page with the operator token in its session, api.js at hand."""
    page = open_page(browser, errors)
    if clock:
        page.clock.install()
    page.add_init_script(FETCH_LOG)
    page.goto(server.url + "/")
    page.evaluate("token => sessionStorage.setItem('flexlab.operatorToken', token)", server.token)
    page.evaluate(
        """async () => {
          window.api = await import("/js/api.js");
          window.leaseStates = [];
          window.api.onLeaseChange((held) => window.leaseStates.push(held));
        }"""
    )
    return page


def attempt(page: Page, call: str):
    """Runs `call` (an expression on `api`); [status or 'ok', message]."""
    return page.evaluate(
        f"""async () => {{
          try {{ await window.api.{call}; return ["ok", null]; }}
          catch (error) {{ return [error.status, error.message]; }}
        }}"""
    )


def lease(server: Server) -> dict:
    return server.get("/api/lease")


def test_enter_then_start_50_ms_later_go_out_in_order_under_one_lease(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    page = operator_tab(browser, server, page_errors)
    try:
        outcome = page.evaluate(
            """async (run) => {
              const gains = window.api.control("PATCH", "/api/controller/gains", { kp: 2.6 });
              await new Promise((resolve) => setTimeout(resolve, 50));
              const start = window.api.control("POST", "/api/runs", run);
              const results = await Promise.allSettled([gains, start]);
              return results.map((r) => r.status);
            }""",
            RUN,
        )
        log = page.evaluate("window.fetchLog")
        server.wait_for("/api/status", lambda s: s["active_run"] is None)
    finally:
        page.close()
    # The page reads too, and asks the pre-flight's verdict on the typed gain: both change
    # nothing, so only the changes are in the order under test.
    sent = [
        entry
        for entry in log
        if not entry[1].startswith("GET ") and entry[1] != "POST /api/controller/preflight"
    ]
    control = [(e[0], e[1]) for e in sent]
    assert outcome == ["fulfilled", "fulfilled"]
    assert control[:6] == [
        ("start", "POST /api/lease"),
        ("end", "POST /api/lease"),
        ("start", "PATCH /api/controller/gains"),
        ("end", "PATCH /api/controller/gains"),
        ("start", "POST /api/runs"),
        ("end", "POST /api/runs"),
    ]
    leases = {e[2] for e in sent if e[1] != "POST /api/lease"}
    assert len(leases) == 1 and None not in leases  # both under the one lease


def wait_answered(page: Page, condition: str, timeout_s: float = 30.0) -> None:
    """Poll `condition` from here (on the real clock: the page's own timers, and with them
    wait_for_function's polling, may be the fake clock's) until it holds or the timeout."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(condition) and time.monotonic() < deadline:
        page.wait_for_timeout(20)  # Playwright's timer (the driver's real clock), a poll


def test_the_heartbeat_renews_the_page_lease_well_inside_its_ttl(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    page = operator_tab(browser, server, page_errors, clock=True)
    try:
        assert attempt(page, 'control("PUT", "/api/controller", { type: "pd" })')[0] == "ok"
        held = page.evaluate("window.fetchLog.find((e) => e[1] === 'PUT /api/controller')[2]")
        page.clock.run_for(16_000)  # the page's timers only: > one 15 s TTL
        # The renewals go out on the fake clock (every 5 s, each after the fetch log's 100 ms
        # delay) but are answered in real time: wait for an answer in real time while a
        # renewal is in flight, and move the fake clock on (100 ms at a time, at most to
        # 19.9 s: the next renewal is due at 20 s) only while none is. (Moving it on a fixed
        # real-time schedule timed out on a loaded machine, the answers not yet in.)
        count = "window.fetchLog.filter((e) => e[0] === '{}' && e[1] === 'POST /api/lease').length"
        started, answered = count.format("start"), count.format("end")
        ended = f"{answered} >= 4"
        advanced_ms = 0
        while not page.evaluate(ended) and advanced_ms < 3_900:
            if page.evaluate(f"{started} > {answered}"):
                wait_answered(page, f"{answered} >= {started}")
            else:
                page.clock.run_for(100)
                advanced_ms += 100
        assert page.evaluate(ended), page.evaluate("window.fetchLog")
        renewals = page.evaluate(
            "window.fetchLog.filter((e) => e[0] === 'start' && e[1] === 'POST /api/lease')"
        )
        answers = page.evaluate(
            "window.fetchLog.filter((e) => e[0] === 'end' && e[1] === 'POST /api/lease')"
        )
        state = lease(server)
        # Give the lease back as leaving the page does (pagehide), and see it answered: on
        # this page's fake clock a close did not always get the release out, and the next
        # test found the lease held for its TTL.
        page.evaluate("window.dispatchEvent(new Event('pagehide'))")
        released = "window.fetchLog.some((e) => e[0] === 'end' && e[1] === 'DELETE /api/lease')"
        wait_answered(page, released)
        assert page.evaluate(released)
    finally:
        page.close()
    assert [entry[2] for entry in renewals] == [None, held, held, held]  # every 5 s: TTL / 3
    # Each renewal was accepted (it extends the 15 s TTL), and the lease is held. (Not its
    # time left: run_for plays 16 s of the page's timers in however long Chromium takes, and
    # the server's clock is real.)
    assert [entry[3] for entry in answers] == [200, 200, 200, 200]
    assert state["held"]


def test_closing_a_page_releases_its_lease_at_once(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    page = operator_tab(browser, server, page_errors)
    answer = attempt(page, 'control("PUT", "/api/controller", { type: "pd" })')
    assert answer[0] == "ok", answer
    assert lease(server)["held"]
    closed = time.monotonic()
    page.close()
    deadline = closed + 5.0
    while lease(server)["held"]:
        assert time.monotonic() < deadline, "the lease was not released"
        time.sleep(0.005)
    FIGURES["lease released after page close (ms)"] = round((time.monotonic() - closed) * 1e3, 1)


def test_a_second_tab_can_estop_resets_only_without_a_lease_and_can_take_over(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    first = operator_tab(browser, server, page_errors)
    second = operator_tab(browser, server, page_errors)
    try:
        assert attempt(first, 'control("PUT", "/api/controller", { type: "pd" })')[0] == "ok"
        assert attempt(second, 'post("/api/estop", { reason: "second tab" })')[0] == "ok"
        refused = attempt(second, 'control("POST", "/api/estop/reset")')
        latched = server.get("/api/status")["estop"]
        taken = attempt(second, "takeOverLease()")
        reset = attempt(second, 'control("POST", "/api/estop/reset")')
        told = attempt(first, 'control("PUT", "/api/controller", { type: "pd" })')
        first_states = first.evaluate("window.leaseStates")
        second.close()  # releases: now any tab may reset
        assert attempt(first, 'post("/api/estop", { reason: "first tab" })')[0] == "ok"
        again = attempt(first, 'control("POST", "/api/estop/reset")')
        first.screenshot(path=str(Path(OUTPUT) / "lease-after-take-over.png"))
    finally:
        first.close()
        if not second.is_closed():
            second.close()
    assert refused[0] == 409 and "press Take control" in refused[1] and latched
    assert taken[0] == "ok" and reset[0] == "ok"
    assert told[0] == 409 and "taken over" in told[1]
    assert first_states == [False, True, "taken over"]
    assert again[0] == "ok" and not server.get("/api/status")["estop"]


def test_the_header_offers_to_take_control_from_another_holder(
    server: Server, browser: Browser, page_errors: list[str]
) -> None:
    """A tab refused for another's lease shows "Take control"; confirmed, it holds the
    lease, and the page it took it from offers the same to take it back."""
    first = operator_tab(browser, server, page_errors)
    second = operator_tab(browser, server, page_errors)
    try:
        assert attempt(first, 'control("PUT", "/api/controller", { type: "pd" })')[0] == "ok"
        take = second.locator("header .take-over")
        expect(take).to_be_hidden()
        assert attempt(second, 'control("PUT", "/api/controller", { type: "pd" })')[0] == 409
        expect(take).to_be_visible()
        second.once("dialog", lambda dialog: dialog.accept())
        take.click()
        expect(take).to_be_hidden()
        assert attempt(second, 'control("PUT", "/api/controller", { type: "pd" })')[0] == "ok"
        assert attempt(first, 'control("PUT", "/api/controller", { type: "pd" })')[0] == 409
        expect(first.locator("header .take-over")).to_be_visible()
        first.screenshot(path=str(Path(OUTPUT) / "lease-take-control.png"))
    finally:
        first.close()
        second.close()
