"""The live page tells the truth, in Chromium against the real app on the
simulator: a gain typed just before Start is the run's gain; Home and "home first"; the
loop's states; the pre-flight verdict and the confirmation before forcing; messages that
follow the state; the scope paused, zoomed and read; the LQR's K; presets.

Each journey is driven at a human's pace (keys typed 50 ms apart, a pause before the
click) and faster (no wait at all). Screenshots: test-output/browser/live-*.png.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from browser_harness import Server, page_control, screenshot
from playwright.sync_api import Browser, Page, expect
from test_worker_homing import START_READING_DEG

from backend.control.homing import HOME_TIMEOUT_S

RUN_TIMEOUT_MS = 30_000
OUTSIDE_LIMIT_DEG = 185.0
HUMAN_KEY_DELAY_MS = 50


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def send(server: Server, method: str, path: str, body: Any = None, page: Page | None = None):
    """A REST request with the operator token: (status, body). With `page`, a control
    request of that tab (its api.js, under its control lease)."""
    if page is not None:
        return page_control(page, method, path, body)
    return server.send(method, path, body)


@pytest.fixture
def operator(browser: Browser, server: Server, page_errors: list[str]) -> Iterator[Page]:
    """A fresh operator tab on the live page (token given), the rig idle (E-stop reset, out
    of recovery) with PD 2.9/1.4."""
    if server.get("/api/status")["estop"]:
        assert send(server, "POST", "/api/estop/reset")[0] == 200
    if server.get("/api/status")["recovery"]:
        assert send(server, "POST", "/api/home")[0] == 200
    status, body = send(server, "PUT", "/api/controller", {"type": "pd", "kp": 2.9, "kd": 1.4})
    assert status == 200, body
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    context.add_init_script(
        f"if (location.protocol === 'http:')"
        f" sessionStorage.setItem('flexlab.operatorToken', {json.dumps(server.token)})"
    )
    page = context.new_page()
    page.on("pageerror", lambda error: page_errors.append(str(error)))
    page.set_default_timeout(15_000)
    # The first load parses Plotly (3.5 MB): over 15 s on a 2-core machine at load 15.
    page.goto(server.url + "/", timeout=90_000)
    expect(page.locator("#connection")).to_have_text("open")
    expect(page.locator(".gain[data-gain=kp] input[type=number]")).to_have_value("2.9")
    yield page
    page.goto("about:blank")  # pagehide: the tab gives its control lease back
    server.wait_for("/api/lease", lambda lease: not lease["held"])
    context.close()


def wait_for_run_end(server: Server, run_id: int) -> dict:
    return server.wait_for(
        f"/api/runs/{run_id}", lambda r: r["status"] != "running", timeout_s=RUN_TIMEOUT_MS / 1000
    )


def newest_run(server: Server, label: str, timeout_s: float = 10.0) -> dict:
    found = server.wait_for(
        f"/api/runs?label={label.replace(' ', '%20')}",
        lambda page: any(r["label"] == label for r in page["items"]),
        timeout_s,
    )
    return next(r for r in found["items"] if r["label"] == label)


def after_status_frames(page: Page, count: int) -> None:
    """Waits until `count` more websocket status frames have been shown."""
    seen = page.evaluate("() => Number(document.body.dataset.statusFrames ?? 0)")
    page.wait_for_function(
        f"() => Number(document.body.dataset.statusFrames ?? 0) >= {seen + count}"
    )


def set_run_fields(page: Page, label: str, *, amplitude: str = "20", duration: str = "1") -> None:
    page.select_option("#reference-type", "step")
    page.fill("#reference-amplitude", amplitude)
    page.fill("#run-duration", duration)
    page.fill("#run-label", label)


# -- item 1: the run uses the gains the operator sees ---------------------------------------


@pytest.mark.parametrize("pace", ["human", "at once"])
def test_a_gain_typed_just_before_start_is_the_runs_gain(
    server: Server, operator: Page, pace: str
) -> None:
    page = operator
    label = f"typed kp {pace}"
    set_run_fields(page, label)
    page.uncheck("#home-first")
    kp = page.locator(".gain[data-gain=kp] input[type=number]")
    if pace == "human":
        kp.click()
        kp.press("Control+a")
        kp.press_sequentially("2.6", delay=HUMAN_KEY_DELAY_MS)
        kp.press("Enter")
        page.wait_for_timeout(HUMAN_KEY_DELAY_MS)
    else:
        kp.fill("2.6")
        kp.press("Enter")
    page.click("#run-start")
    run = wait_for_run_end(server, newest_run(server, label)["id"])
    assert run["gains"]["kp"] == pytest.approx(2.6), "the run used the gain typed before Start"
    assert run["gains"]["kd"] == pytest.approx(1.4)
    server.wait_for("/api/status", lambda s: s["active_run"] is None and not s.get("holding"))
    assert server.get("/api/controller")["gains"]["kp"] == pytest.approx(2.6)
    expect(kp).to_have_value("2.6")
    after_status_frames(page, 2)
    expect(kp).to_have_value("2.6"), "status frames do not set the box back to the old kp"


# -- item 7: messages follow the state, bad input is refused ------------------------------


def test_an_estop_clears_run_started_and_a_reset_clears_the_estop_error(
    server: Server, operator: Page
) -> None:
    page = operator
    message = page.locator("#message")
    set_run_fields(page, "estop message", amplitude="60", duration="30")
    page.uncheck("#home-first")
    page.click("#run-start")
    expect(message).to_contain_text("started")
    page.click("button.estop")
    expect(page.locator(".estop-state")).to_contain_text("LATCHED")
    expect(message).not_to_contain_text("started")
    expect(page.locator("#run-state")).to_contain_text("aborted")
    page.click("#run-start")
    expect(message).to_contain_text("E-stop")
    screenshot(page, "live-estop-refusal")
    page.click("button.estop-reset")
    expect(page.locator(".estop-state")).to_have_text("")
    expect(message).to_have_text("")


def test_an_empty_amplitude_is_refused_not_a_zero_degree_run(
    server: Server, operator: Page
) -> None:
    page = operator
    before = server.get("/api/runs?limit=1")["total"]
    set_run_fields(page, "empty amplitude", amplitude="")
    page.click("#run-start")
    expect(page.locator("#message")).to_contain_text("amplitude")
    expect(page.locator("#reference-amplitude")).to_be_focused()
    after_status_frames(page, 1)
    assert server.get("/api/runs?limit=1")["total"] == before, "no run was started"
    assert server.get("/api/status")["active_run"] is None


def test_a_wrong_token_leaves_the_page_a_viewer(server: Server, viewer_page: Page) -> None:
    page = viewer_page
    page.goto(server.url + "/")
    expect(page.locator(".token-state")).to_have_text("viewer")
    page.click("#home")
    dialog = page.locator("#token-dialog")
    expect(dialog).to_be_visible()
    dialog.locator("input[name=token]").press_sequentially("not-the-token", delay=20)
    dialog.locator("button[value=ok]").click()
    # Checked as it is entered: refused in the dialog, which stays open; cancelled, the
    # action that asked for it says so.
    expect(dialog.locator(".token-reason")).to_contain_text("That token is wrong")
    expect(dialog).to_be_visible()
    dialog.locator("button[value=cancel]").click()
    expect(page.locator("#message")).not_to_have_text("")
    expect(page.locator(".token-state")).to_have_text("viewer")
    expect(page.locator(".token-button")).to_have_text("Enter token")
    assert page.evaluate("() => sessionStorage.getItem('flexlab.operatorToken')") is None


# -- item 7: the scope paused, zoomed, read -----------------------------------------------


def test_the_paused_scope_zooms_and_reads_values_with_a_cursor(
    server: Server, operator: Page
) -> None:
    page = operator
    plot = page.locator("#live-plot")
    page.wait_for_function(
        "() => Number(document.getElementById('health-samples').textContent) > 1000"
    )
    assert page.evaluate("() => document.getElementById('live-plot')._context.staticPlot")
    page.click("#plot-pause")
    expect(plot).to_have_attribute("data-paused", "true")
    expect(page.locator("#plot-pause")).to_have_text("Resume")
    last_x = (
        "() => { const x = document.getElementById('live-plot').data[0].x;"
        " return x[x.length - 1]; }"
    )
    frozen = page.evaluate(last_x)
    received = int(page.locator("#health-samples").inner_text())
    after_status_frames(page, 2)
    assert page.evaluate(last_x) == frozen, "a paused scope does not scroll"
    assert int(page.locator("#health-samples").inner_text()) > received, "the stream goes on"
    assert not page.evaluate("() => document.getElementById('live-plot')._context.staticPlot")
    count, span_s = page.evaluate(
        "() => { const x = document.getElementById('live-plot').data[0].x;"
        " return [x.length, x[x.length - 1] - x[0]]; }"
    )
    assert span_s > 1.5
    assert count > 0.9 * span_s / 0.003, "paused, every sample of the window is drawn"

    box = plot.bounding_box()
    assert box is not None
    top_row_y = box["y"] + 0.1 * box["height"]
    page.mouse.move(box["x"] + 0.85 * box["width"], top_row_y, steps=5)  # on the newest data
    hover = page.locator("#live-plot .hoverlayer .legend")
    expect(hover).to_be_visible()
    expect(hover).to_contain_text("angle")
    expect(hover).to_contain_text("effort")
    screenshot(page, "live-paused-cursor")

    page.mouse.move(box["x"] + 0.75 * box["width"], top_row_y, steps=3)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.9 * box["width"], top_row_y, steps=10)
    page.mouse.up()
    span = page.evaluate(
        "() => { const r = document.getElementById('live-plot').layout.xaxis.range;"
        " return r[1] - r[0]; }"
    )
    assert span < 0.3 * 10, f"the drag zoomed in on a sixth of the 10 s window ({span} s)"
    assert page.evaluate(last_x) == frozen
    screenshot(page, "live-paused-zoomed")

    page.click("#plot-pause")
    expect(plot).to_have_attribute("data-paused", "false")
    page.wait_for_function(
        f"() => Number(document.getElementById('live-plot').dataset.latestT) > {frozen + 0.5}"
    )
    assert page.evaluate("() => document.getElementById('live-plot')._context.staticPlot")


# -- item 7: the LQR's K, presets -----------------------------------------------------------

DESIGN_K = [2.7211, 1.2956, 0.4009, 0.0, 0.0, 1.0283, 0.0491, 0.00077, 0.0000066]


def test_the_live_lqr_shows_its_k(server: Server, operator: Page) -> None:
    page = operator
    k_box = page.locator("#lqr-k")
    expect(k_box).to_be_hidden()
    designed = {"type": "lqr", "K": DESIGN_K, "force": True}
    status, body = send(server, "PUT", "/api/controller", designed, page)
    assert status == 200, body
    expect(k_box).to_be_visible()
    expect(k_box).to_contain_text("applied K: [2.721, 1.296, 0.4009, 0, 0, 1.028")
    status, body = send(server, "PUT", "/api/controller", {"type": "lqr", "force": True}, page)
    assert status == 200, body
    # The K the live LQR designed, as the worker reports it (Eq 4-5 on the 0 g simulator).
    expect(k_box).to_contain_text("K designed by the live LQR (Eq 4-4): [2.72")
    shown = json.loads(k_box.get_attribute("data-k") or "[]")
    assert shown == server.get("/api/status")["controller"]["K"] and len(shown) == 9
    screenshot(page, "live-lqr-k")
    send(server, "PUT", "/api/controller", {"type": "pd", "kp": 2.9, "kd": 1.4}, page)
    expect(k_box).to_be_hidden()


def test_the_lqrs_integral_has_sliders_and_its_gain_reaches_the_live_lqr(
    server: Server, operator: Page
) -> None:
    """The lqr's ki (0, Eq 4-5's LQR) and e_window_rad (0.5 rad) are sliders like
    PID's; the recommended ki 2.0 typed in reaches the live LQR, its K kept, and the
    pre-flight judges the loop with the integrator (stable, GM 1.66, PM 21.0 deg)."""
    page = operator
    page.select_option("#controller-type", "lqr")
    expect(page.locator("#message")).to_contain_text("controller lqr applied")
    ki = page.locator(".gain[data-gain=ki] input[type=number]")
    expect(ki).to_have_value("0")
    expect(page.locator(".gain[data-gain=e_window_rad] input[type=number]")).to_have_value("0.5")
    K = server.get("/api/status")["controller"]["K"]
    ki.fill("2")
    ki.press("Enter")
    server.wait_for("/api/status", lambda s: s["controller"]["gains"].get("ki") == 2.0)
    assert server.get("/api/status")["controller"]["K"] == K
    verdict = page.locator("#preflight")
    expect(verdict).to_contain_text("PM 21.0°")  # 47.2° without the integral
    expect(verdict).to_have_attribute("data-verdict", "stable")
    expect(verdict).to_contain_text("GM 1.66")
    screenshot(page, "live-lqr-integral")
    send(server, "PUT", "/api/controller", {"type": "pd", "kp": 2.9, "kd": 1.4}, page)


def test_presets_are_saved_and_applied_from_the_live_page(server: Server, operator: Page) -> None:
    page = operator
    kp = page.locator(".gain[data-gain=kp] input[type=number]")
    kp.fill("3.3")
    kp.press("Enter")
    page.fill("#preset-name", "browser pd 3.3")
    page.click("#preset-save")
    expect(page.locator("#message")).to_contain_text("preset browser pd 3.3 saved")
    saved = next(p for p in server.get("/api/presets") if p["name"] == "browser pd 3.3")
    assert saved["controller_type"] == "pd"
    assert saved["gains"]["kp"] == pytest.approx(3.3)
    assert saved["gains"]["kd"] == pytest.approx(1.4)

    send(server, "PUT", "/api/controller", {"type": "pid", "kp": 1.0}, page)
    expect(page.locator("#controller-type")).to_have_value("pid")
    page.select_option("#preset-select", label="browser pd 3.3 (pd)")
    page.click("#preset-apply")
    expect(page.locator("#message")).to_contain_text("preset browser pd 3.3 applied")
    live = server.get("/api/controller")
    assert live["type"] == "pd"
    assert live["gains"]["kp"] == pytest.approx(3.3)
    expect(page.locator("#controller-type")).to_have_value("pd")
    expect(kp).to_have_value("3.3")
    screenshot(page, "live-presets")


# -- items 2 and 3: Home, home first, the start angle, the loop's states --------------------


def leave_the_arm_at(page: Page, server: Server, amplitude_deg: float) -> None:
    """A short run without homing that leaves the arm near `amplitude_deg`."""
    label = f"leave the arm at {amplitude_deg:g}"
    set_run_fields(page, label, amplitude=f"{amplitude_deg:g}", duration="1.5")
    page.uncheck("#home-first")
    page.click("#run-start")
    run = wait_for_run_end(server, newest_run(server, label)["id"])
    assert run["status"] == "completed", run
    server.wait_for("/api/status", lambda s: s["active_run"] is None and not s.get("holding"))


def shown_degrees(text: str, after: str) -> float:
    """The number of degrees written after `after` in `text`."""
    return float(text.split(after, 1)[1].split("°", 1)[0])


def test_home_brings_the_arm_to_zero_and_says_so(server: Server, operator: Page) -> None:
    page = operator
    leave_the_arm_at(page, server, 40)
    page.click("#home")
    expect(page.locator("#home")).to_be_disabled()
    expect(page.locator("#loop-state")).to_have_attribute("data-state", "homing")
    screenshot(page, "live-homing")
    message = page.locator("#message")
    expect(message).to_contain_text("home: ", timeout=RUN_TIMEOUT_MS)
    assert abs(shown_degrees(message.inner_text(), "home: ")) <= 0.5
    expect(message).to_contain_text("rad/s after")
    expect(page.locator("#home")).to_be_enabled()
    expect(page.locator("#loop-state")).to_be_hidden()


def test_home_refused_says_why(server: Server, operator: Page) -> None:
    page = operator
    page.click("button.estop")
    expect(page.locator(".estop-state")).to_contain_text("LATCHED")
    page.click("#home")
    expect(page.locator("#message")).to_contain_text("home refused: ")
    expect(page.locator("#message")).to_contain_text("E-stop")
    page.click("button.estop-reset")
    expect(page.locator("#message")).to_have_text("")


@pytest.mark.parametrize("pace", ["human", "at once"])
def test_runs_from_the_page_home_first_and_show_their_start_angle(
    server: Server, operator: Page, pace: str
) -> None:
    page = operator
    expect(page.locator("#home-first")).to_be_checked()
    leave_the_arm_at(page, server, 30)
    page.check("#home-first")
    label = f"home first {pace}"
    set_run_fields(page, label, amplitude="20", duration="1")
    if pace == "human":
        page.wait_for_timeout(HUMAN_KEY_DELAY_MS)
    page.click("#run-start")
    run_state = page.locator("#run-state")
    # The run's row exists once homing is over: up to the homing timeout (the state may
    # still show the previous run's "started at" meanwhile).
    run = wait_for_run_end(server, newest_run(server, label, HOME_TIMEOUT_S + 5.0)["id"])
    expect(run_state).to_contain_text("started at", timeout=RUN_TIMEOUT_MS)
    assert run["home_first"] is True
    assert abs(run["start_angle_deg"]) <= START_READING_DEG, run["start_angle_deg"]
    expect(run_state).to_contain_text(f"run {run['id']} completed")
    assert abs(shown_degrees(run_state.inner_text(), "started at ")) <= START_READING_DEG
    screenshot(page, "live-home-first")


# -- item 4: the pre-flight verdict, and confirmation before forcing ------------------------


def test_the_verdict_is_shown_beside_the_gains_and_forcing_asks_first(
    server: Server, operator: Page
) -> None:
    page = operator
    verdict = page.locator("#preflight")
    expect(verdict).to_have_attribute("data-verdict", "stable")
    expect(verdict).to_contain_text("GM")

    # The thesis's LQR with its default observer (model) is stable on thesis:0;
    # the observer is chosen beside the gains, and backward differences are not.
    page.select_option("#controller-type", "lqr")
    expect(page.locator("#message")).to_contain_text("controller lqr applied")
    observer = page.locator("#choices select[data-gain=observer]")
    options = observer.locator("option").all_inner_texts()
    assert options == ["model (default)", "difference", "kalman"]
    expect(observer).to_have_value("model")
    expect(verdict).to_have_attribute("data-verdict", "stable")
    expect(verdict).to_contain_text("GM 1.66")
    screenshot(page, "live-lqr-observer")

    observer.select_option("difference")
    dialog = page.locator("#force-dialog")
    expect(dialog).to_be_visible()
    expect(dialog).to_contain_text("observer difference: predicted unstable")
    expect(dialog).to_contain_text("Hz (ζ -")
    screenshot(page, "live-force-dialog")
    dialog.get_by_role("button", name="Cancel").click()
    expect(page.locator("#message")).to_contain_text("observer difference not applied")
    expect(observer).to_have_value("model")
    assert "observer" not in server.get("/api/controller")["gains"]

    observer.select_option("difference")
    expect(dialog).to_be_visible()
    dialog.get_by_role("button", name="Force it").click()
    server.wait_for(
        "/api/status", lambda s: s["controller"]["gains"].get("observer") == "difference"
    )
    expect(observer).to_have_value("difference")
    expect(verdict).to_have_attribute("data-verdict", "predicted unstable")

    before = server.get("/api/runs?limit=1")["total"]
    set_run_fields(page, "unstable run", amplitude="20", duration="1")
    page.uncheck("#home-first")
    page.click("#run-start")
    expect(dialog).to_be_visible()
    expect(dialog).to_contain_text("the live controller")
    dialog.get_by_role("button", name="Cancel").click()
    expect(page.locator("#message")).to_contain_text("run not started")
    assert server.get("/api/runs?limit=1")["total"] == before
    screenshot(page, "live-unstable-verdict")


@pytest.fixture
def arm_outside_the_limits(server: Server) -> Iterator[None]:
    """The simulator's plant restarted with the arm at rest at 185° (pushed or coasted there
    with the motor off: the controlled stop keeps a driven arm inside the soft limits); after
    the test, the plant as the other tests know it (a later worker restart starts at 0°)."""
    status, body = send(
        server, "PUT", "/api/plant", {"model": "thesis:0", "start_deg": OUTSIDE_LIMIT_DEG}
    )
    assert status == 200, body
    yield
    server.wait_for("/api/lease", lambda lease: not lease["held"])
    status, body = send(server, "PUT", "/api/plant", {"model": "thesis:0"})
    assert status == 200, body


def test_in_recovery_the_page_says_only_home_is_allowed(
    server: Server, arm_outside_the_limits: None, operator: Page
) -> None:
    page = operator
    page.wait_for_function(
        "() => document.getElementById('live-plot').data[0]?.y.slice(-1)[0] > 180",
        timeout=RUN_TIMEOUT_MS,
    )
    page.click("button.estop")
    expect(page.locator(".estop-state")).to_contain_text("LATCHED", timeout=RUN_TIMEOUT_MS)
    page.click("button.estop-reset")
    loop_state = page.locator("#loop-state")
    expect(loop_state).to_have_attribute("data-state", "recovery")
    expect(loop_state).to_contain_text("Recovery: only Home is allowed")
    for control in ("#run-start", "#run-stop", "#controller-type", "#preset-save", "#preset-apply"):
        expect(page.locator(control)).to_be_disabled()
    expect(page.locator(".gain[data-gain=kp] input[type=number]")).to_be_disabled()
    expect(page.locator("#home")).to_be_enabled()
    screenshot(page, "live-recovery")
    page.click("#home")
    expect(page.locator("#message")).to_contain_text("home: ", timeout=RUN_TIMEOUT_MS)
    expect(loop_state).to_be_hidden()
    expect(page.locator("#run-start")).to_be_enabled()
    assert server.get("/api/status")["recovery"] is None


def test_the_hold_at_a_runs_end_is_shown(server: Server, operator: Page) -> None:
    page = operator
    page.select_option("#reference-type", "sine")
    page.fill("#reference-amplitude", "60")
    page.fill("#reference-period", "2")
    page.fill("#run-duration", "1.2")
    page.fill("#run-label", "ends moving")
    page.uncheck("#home-first")
    page.click("#run-start")
    loop_state = page.locator("#loop-state")
    expect(loop_state).to_have_attribute("data-state", "holding", timeout=RUN_TIMEOUT_MS)
    expect(loop_state).to_contain_text("Holding the run's final reference")
    screenshot(page, "live-holding")
    expect(loop_state).to_be_hidden()
    expect(page.locator("#run-state")).to_contain_text("completed")


@pytest.mark.parametrize("pace", ["human", "at once"])
def test_a_gain_predicted_unstable_is_applied_only_once_confirmed(
    server: Server, operator: Page, pace: str
) -> None:
    page = operator
    kd = page.locator(".gain[data-gain=kd] input[type=number]")
    dialog = page.locator("#force-dialog")
    verdict = page.locator("#preflight")
    expect(verdict).to_have_attribute("data-verdict", "stable")

    def enter_kd() -> None:
        if pace == "human":
            kd.click()
            kd.press("Control+a")
            kd.press_sequentially("0.05", delay=HUMAN_KEY_DELAY_MS)
        else:
            kd.fill("0.05")
        kd.press("Enter")

    enter_kd()
    expect(dialog).to_be_visible()
    expect(dialog).to_contain_text("kd 0.05: predicted unstable")
    expect(dialog).to_contain_text("GM 0.77")
    dialog.get_by_role("button", name="Cancel").click()
    expect(kd).to_have_value("1.4")
    expect(page.locator("#message")).to_contain_text("kd 0.05 not applied")
    assert server.get("/api/controller")["gains"]["kd"] == pytest.approx(1.4)
    expect(verdict).to_have_attribute("data-verdict", "stable")

    enter_kd()
    expect(dialog).to_be_visible()
    dialog.get_by_role("button", name="Force it").click()
    server.wait_for("/api/status", lambda s: s["controller"]["gains"]["kd"] == 0.05)
    expect(kd).to_have_value("0.05")
    expect(verdict).to_have_attribute("data-verdict", "predicted unstable")
    expect(verdict).to_contain_text("GM 0.77")


def test_the_verdict_follows_gains_changed_by_a_script(server: Server, operator: Page) -> None:
    page = operator
    verdict = page.locator("#preflight")
    expect(verdict).to_have_attribute("data-verdict", "stable")
    status, body = send(server, "PATCH", "/api/controller/gains", {"kd": 0.05, "force": True}, page)
    assert status == 200, body
    expect(page.locator(".gain[data-gain=kd] input[type=number]")).to_have_value("0.05")
    expect(verdict).to_have_attribute("data-verdict", "predicted unstable")


# -- The reference shaper -----------------------------------------------------


def test_the_reference_shaper_is_chosen_before_the_gains_and_kept_by_the_run(
    server: Server, operator: Page
) -> None:
    """The "Reference shaper" select (none / ZV / ZVD / EI), first of the controller's
    choices, applies like the other choice gains; a run started then stores it in its gains,
    and the runs page shows it there."""
    page = operator
    shaper = page.locator("#choices select[data-gain=shaper]")
    assert shaper.locator("option").all_inner_texts() == ["none (default)", "ZV", "ZVD", "EI"]
    expect(page.locator("#choices label").first).to_contain_text("Reference shaper")
    shaper.select_option("zvd")
    server.wait_for("/api/status", lambda s: s["controller"]["gains"].get("shaper") == "zvd")
    expect(page.locator("#preflight")).to_have_attribute("data-verdict", "stable")
    label = "shaped zvd"
    set_run_fields(page, label, amplitude="20", duration="1")
    page.uncheck("#home-first")
    page.click("#run-start")
    run = wait_for_run_end(server, newest_run(server, label)["id"])
    assert run["gains"]["shaper"] == "zvd" and run["gains"]["kp"] == pytest.approx(2.9)
    expect(shaper).to_have_value("zvd")
    screenshot(page, "live-reference-shaper")
    server.wait_for("/api/status", lambda s: s["active_run"] is None and not s.get("holding"))
    page.goto(server.url + "/runs.html")
    row = page.locator(f"tr[data-run-id='{run['id']}']")
    expect(row).to_contain_text("shaper zvd")
    screenshot(page, "runs-reference-shaper")
