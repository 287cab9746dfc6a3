"""The dashboard in Chromium against the real app on the simulator: live plots update with
every sample, the page reconnects by itself, a slider and a typed value change the worker's
gains, a run started and stopped is stored, the E-stop zeroes the effort, the comparison
page shows two runs.

One operator tab (token and control lease kept) goes through the tests in order; a viewer
tab without a token watches. Screenshots of each page: test-output/browser/.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from browser_harness import Server, screenshot
from playwright.sync_api import Page, Route, WebSocketRoute, expect

SAMPLE_PERIOD_S = 0.003
EFFORT_TRACE = 2
RUN_TIMEOUT_MS = 20_000


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def open_as_operator(page: Page, server: Server, path: str = "/") -> None:
    """Opens a page of the operator's tab, giving it the token if no test has yet."""
    page.goto(server.url + path)
    if page.evaluate("() => sessionStorage.getItem('flexlab.operatorToken')") is None:
        page.evaluate(
            "(token) => sessionStorage.setItem('flexlab.operatorToken', token)", server.token
        )
        page.reload()


def wait_for_effort(page: Page, condition: str, samples: int = 100) -> None:
    """Waits until `condition` holds for each of the last `samples` plotted efforts."""
    page.wait_for_function(
        f"""() => {{
            const y = document.getElementById('live-plot').data[{EFFORT_TRACE}]?.y;
            return y && y.length >= {samples}
                && Array.from(y).slice(-{samples}).every((e) => {condition});
        }}""",
        timeout=RUN_TIMEOUT_MS,
    )


def start_run(
    page: Page,
    label: str,
    *,
    reference: str,
    amplitude_deg: float,
    duration_s: float,
    period_s: float = 3.0,
) -> None:
    page.select_option("#reference-type", reference)
    page.fill("#reference-amplitude", str(amplitude_deg))
    if reference != "step":
        page.fill("#reference-period", str(period_s))
    page.fill("#run-duration", str(duration_s))
    page.fill("#run-label", label)
    # From where the last run left the arm: the page's default "home first" (~5 s of homing
    # a run here) is tested on the live page (test_live_page.py).
    page.uncheck("#home-first")
    page.click("#run-start")
    expect(page.locator("#run-state")).to_contain_text(label)


def stored_run(server: Server, label: str, check=lambda run: True) -> dict:
    found = server.wait_for(
        f"/api/runs?label={label.replace(' ', '%20')}",
        lambda page: any(r["label"] == label and check(r) for r in page["items"]),
        timeout_s=RUN_TIMEOUT_MS / 1000,
    )
    return next(r for r in found["items"] if r["label"] == label)


def drawn(page: Page) -> tuple[float, int, int]:
    """One draw's latest sample time, samples received by then, and the sequence number
    of the sample after the last one received."""
    return page.evaluate(
        """() => {
            const shown = document.getElementById('live-plot').dataset;
            return [Number(shown.latestT), Number(shown.samplesReceived),
                    Number(shown.nextIndex)];
        }"""
    )


def test_a_viewer_watches_every_sample(server: Server, viewer_page: Page) -> None:
    page = viewer_page
    page.goto(server.url + "/")
    expect(page.locator("#connection")).to_have_text("open")
    expect(page.locator(".token-state")).to_have_text("viewer")
    page.wait_for_function("() => Number(document.getElementById('live-plot').dataset.latestT) > 0")
    first_t, first_received, first_index = drawn(page)
    page.wait_for_function(
        f"() => Number(document.getElementById('live-plot').dataset.latestT) > {first_t + 2.0}"
    )
    last_t, last_received, last_index = drawn(page)
    assert last_received - first_received == last_index - first_index, (
        "every sample the loop wrote reaches the page"
    )
    assert last_received - first_received >= 0.9 * (last_t - first_t) / SAMPLE_PERIOD_S
    expect(page.locator("#health-lost")).to_have_text("0")
    # The scope keeps redrawing while live (how often is a figure of the machine's load,
    # not a bound a test may assert on a shared machine).
    page.wait_for_function(
        "() => parseInt(document.getElementById('health-redraws').textContent) >= 1"
    )
    screenshot(page, "live")


def test_the_live_page_reconnects_by_itself(server: Server, viewer_page: Page) -> None:
    page = viewer_page
    connections: list[WebSocketRoute] = []

    def pass_through(socket: WebSocketRoute) -> None:
        socket.connect_to_server()
        connections.append(socket)

    page.route_web_socket("**/ws/live", pass_through)
    page.goto(server.url + "/")
    badge = page.locator("#connection")
    expect(badge).to_have_text("open")
    connections[0].close(code=1012, reason="server restart")
    expect(badge).not_to_have_text("open")
    expect(badge).to_have_text("open")
    assert len(connections) == 2
    latest_t, _, _ = drawn(page)
    page.wait_for_function(
        f"() => Number(document.getElementById('live-plot').dataset.latestT) > {latest_t + 0.5}"
    )


def test_the_operator_token_is_asked_once_and_gains_apply_live(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    page.goto(server.url + "/")
    slider = page.locator(".gain[data-gain=kp] input[type=range]")
    slider.focus()
    slider.press("ArrowRight")
    dialog = page.locator("#token-dialog")
    expect(dialog).to_be_visible()
    dialog.locator("input[name=token]").fill(server.token)
    dialog.locator("button[value=ok]").click()
    expect(page.locator(".token-state")).to_have_text("operator")

    slider.focus()
    for _ in range(4):
        slider.press("ArrowRight")
    kp = float(slider.input_value())
    assert kp > 2.9
    server.wait_for("/api/status", lambda s: s["controller"]["gains"]["kp"] == pytest.approx(kp))

    kd_entry = page.locator(".gain[data-gain=kd] input[type=number]")
    kd_entry.fill("1.1")
    kd_entry.press("Enter")
    status = server.wait_for("/api/status", lambda s: s["controller"]["gains"]["kd"] == 1.1)
    assert status["controller"]["gains"]["kp"] == pytest.approx(kp)
    expect(dialog).to_be_hidden()


def until_routed(page: Page, held: list[Route], count: int) -> None:
    """Lets Playwright deliver routed requests until `count` are held."""
    for _ in range(1000):
        if len(held) >= count:
            return
        page.wait_for_timeout(10)
    raise AssertionError(f"{len(held)} of {count} requests routed")


def test_a_gain_moved_while_the_last_is_in_flight_stays_shown(
    server: Server, operator_page: Page
) -> None:
    """The answer to an earlier gain request does not set the slider back while a newer
    value waits to be sent (it did: the flake of the test above, which read the slider
    just after the answer for an older kp had set it back)."""
    page = operator_page
    held: list[Route] = []
    page.route("**/api/controller/gains", held.append)
    try:
        slider = page.locator(".gain[data-gain=kp] input[type=range]")
        slider.focus()
        slider.press("ArrowRight")
        until_routed(page, held, 1)
        slider.press("ArrowRight")
        newest = slider.input_value()
        held[0].continue_()
        until_routed(page, held, 2)  # the first answered, the newest sent
        expect(slider).to_have_value(newest)
        held[1].continue_()
        server.wait_for(
            "/api/status", lambda s: s["controller"]["gains"]["kp"] == pytest.approx(float(newest))
        )
        expect(slider).to_have_value(newest)
    finally:
        page.unroute("**/api/controller/gains")


def test_a_run_started_and_stopped_is_stored(server: Server, operator_page: Page) -> None:
    page = operator_page
    open_as_operator(page, server)
    page.fill("#run-tags", "browser, sine")
    start_run(page, "browser start-stop", reference="sine", amplitude_deg=30, duration_s=60)
    page.fill("#run-tags", "")
    wait_for_effort(page, "e !== 0")
    page.click("#run-stop")
    expect(page.locator("#run-start")).to_be_enabled()
    run = stored_run(server, "browser start-stop", lambda r: r["status"] != "running")
    assert run["status"] == "stopped"
    assert run["reference"]["type"] == "sine"
    assert run["tags"] == ["browser", "sine"]
    signals = server.get(f"/api/runs/{run['id']}/signals?format=json")
    assert len(signals["t"]) > 100


def test_the_estop_zeroes_the_effort(server: Server, operator_page: Page) -> None:
    page = operator_page
    open_as_operator(page, server)
    start_run(page, "browser estop", reference="step", amplitude_deg=60, duration_s=60)
    wait_for_effort(page, "Math.abs(e) > 0.01", samples=10)
    page.click("button.estop")
    expect(page.locator(".estop-state")).to_contain_text("LATCHED")
    wait_for_effort(page, "e === 0")
    assert server.get("/api/status")["estop"] is True
    run = stored_run(server, "browser estop", lambda r: r["status"] != "running")
    assert run["status"] == "aborted"
    screenshot(page, "live-estop")

    page.click("button.estop-reset")
    expect(page.locator(".estop-state")).to_have_text("")
    server.wait_for("/api/status", lambda s: s["estop"] is False)


def test_the_runs_page_filters_deletes_downloads_and_the_comparison_shows_two_runs(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    open_as_operator(page, server)
    start_run(page, "compare homing", reference="step", amplitude_deg=0, duration_s=1.5)
    stored_run(server, "compare homing", lambda r: r["status"] == "completed")
    labels = ["compare kp 2.9", "compare kp 1.3"]
    for label, kp in zip(labels, ["2.9", "1.3"], strict=True):
        kp_entry = page.locator(".gain[data-gain=kp] input[type=number]")
        kp_entry.fill(kp)
        kp_entry.press("Enter")
        server.wait_for("/api/status", lambda s, kp=kp: s["controller"]["gains"]["kp"] == float(kp))
        start_run(page, label, reference="square", amplitude_deg=90, duration_s=1.5, period_s=1.5)
        stored_run(server, label, lambda r: r["status"] == "completed")
    ids = [stored_run(server, label)["id"] for label in labels]

    page.goto(server.url + "/runs.html")
    for run_id in ids:
        expect(page.locator(f"tr[data-run-id='{run_id}']")).to_contain_text("completed")
    screenshot(page, "runs")
    homing = page.locator("tr[data-run-id]", has_text="compare homing")
    page.once("dialog", lambda dialog: dialog.accept())
    homing.get_by_role("button", name="Delete").click()
    expect(homing).to_have_count(0)
    page.fill("input[name=label]", "compare kp")
    page.press("input[name=label]", "Enter")
    expect(page.locator("tr[data-run-id]")).to_have_count(2)
    csv_link = page.locator(f"tr[data-run-id='{ids[0]}'] a", has_text="csv")
    csv = page.request.get(server.url + csv_link.get_attribute("href")).text()
    # The seven columns in their order; a run beside the digital twin appends its predictions.
    header = csv.splitlines()[0].split(",")
    assert header[:7] == [
        "t",
        "reference",
        "angle",
        "speed",
        "base_strain",
        "second_strain",
        "effort",
    ]
    assert header[7:] == ["predicted_angle", "predicted_base_strain", "predicted_second_strain"]
    for run_id in ids:
        page.check(f"input[aria-label='select run {run_id}']")
    page.click("#compare-selected")

    expect(page).to_have_url(f"{server.url}/compare.html?runs={ids[0]},{ids[1]}")
    expect(page.locator("#compare-plot")).to_have_attribute("data-runs-shown", f"{ids[0]},{ids[1]}")
    traces = page.evaluate("() => document.getElementById('compare-plot').data.length")
    assert traces == 2 * 5
    expect(page.locator("#metrics-table thead th")).to_have_count(3)
    gains = page.locator("#gains-table tbody tr", has_text="kp")
    expect(gains).to_contain_text("2.9")
    expect(gains).to_contain_text("1.3")
    screenshot(page, "compare")
