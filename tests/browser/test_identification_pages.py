"""The identification and design pages in Chromium against the real app on the
simulator: an identification launched from the form moves its progress bar and ends on a
result page with the fitted Bode plot; the design page computes a small PD gain surface
and marks its optimum, draws Nyquist and Bode with margins, and applies an LQR design's K
to the live controller; the Benchmark page runs a tiny benchmark and applies a row's
controller. Screenshots: test-output/browser/."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from browser_harness import Server, open_as_operator, screenshot
from playwright.sync_api import Page, expect

IDENTIFICATION_TIMEOUT_MS = 60_000
"""Two 10 s periods of Algorithm I (20 s of experiment) and its analysis, with margin."""
POOL_TIMEOUT_MS = 60_000
"""A computation in the process pool, or a worker restarted on a new plant (measured 3-8 s
per switch at load 9-14 on this 2-core machine, where 10 s was too short), when loaded."""


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


def plotted_traces(page: Page, plot_id: str) -> list[dict]:
    return page.evaluate(
        f"""() => (document.getElementById('{plot_id}').data ?? [])
            .map((t) => ({{name: t.name, mode: t.mode, n: (t.x ?? []).length}}))"""
    )


def test_an_identification_moves_its_progress_bar_and_shows_the_fitted_bode(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    open_as_operator(page, server, "/identification.html")
    page.select_option("#ident-kind", "rigid")
    page.fill("input[data-param=periods]", "2")
    page.fill("#ident-label", "browser 0 g")
    page.click("#ident-start")
    expect(page.locator("#ident-status")).to_have_text("running")
    # The bar moves: a value strictly between 0 and 1, then a larger one.
    page.wait_for_function(
        "() => { const v = document.getElementById('ident-progress').value;"
        " return v > 0.05 && v < 0.95; }"
    )
    first = page.eval_on_selector("#ident-progress", "(p) => p.value")
    page.wait_for_function(f"() => document.getElementById('ident-progress').value > {first}")
    expect(page.locator("#ident-progress-text")).to_contain_text("left")
    assert server.get("/api/status")["experiment"]["fraction"] > 0.0
    plan = "square 0 → 100° → 0, 2 × 10 s, PD 1.3/0.62"
    expect(page.locator("#ident-plan")).to_have_text(plan)
    # The experiment's signals, live from the stream.
    page.wait_for_function(
        "() => Number(document.getElementById('ident-live-plot').dataset.samplesShown) > 300"
    )
    screenshot(page, "identification-running")
    # Back on the page (a reload): the same identification, still running, still plotted.
    ident_id = page.inner_text("#ident-title").split()[1]
    page.goto(server.url + "/identification.html")
    expect(page.locator("#ident-title")).to_contain_text(f"identification {ident_id} ")
    expect(page.locator("#ident-status")).to_have_text("running")
    page.wait_for_function(
        "() => Number(document.getElementById('ident-live-plot').dataset.samplesShown) > 300"
    )
    row = page.locator(f"#ident-table tr[data-ident-id='{ident_id}']")
    expect(row.locator("td.ident-plan")).to_have_text(plan)

    expect(page.locator("#ident-status")).to_have_text(
        "completed", timeout=IDENTIFICATION_TIMEOUT_MS
    )
    screenshot(page, "identification-completed")
    page.click("#ident-result-link")
    page.wait_for_url("**/identification-result.html?id=*")
    page.wait_for_selector("body[data-ready=true]")
    names = {t["name"] for t in plotted_traces(page, "bode-a")}
    assert {"measured G_c (u → ω)", "first-order fit", "second-order fit", "thesis 0 g"} <= names
    measured = [t for t in plotted_traces(page, "bode-a") if t["mode"] == "markers"]
    fitted = [t for t in plotted_traces(page, "bode-a") if t["name"] == "second-order fit"]
    assert measured[0]["n"] == 5 and fitted[0]["n"] >= 100
    assert {t["name"] for t in plotted_traces(page, "bode-b")} == {
        "measured r → θ",
        "predicted from the fit",
    }
    expect(page.locator("#param-tables")).to_contain_text("9.51")  # the thesis's b1, 0 g
    page.locator("#bode-a .main-svg").first.wait_for()
    screenshot(page, "identification-result")

    # The identification's run in the run list: its plan, not "undefined°".
    page.goto(server.url + "/runs.html?label=identification")
    run = page.locator("#runs-table tbody tr", has_text="identification rigid (browser 0 g)")
    expect(run).to_contain_text(f"identification rigid: {plan}")
    expect(page.locator("#runs-table")).not_to_contain_text("undefined")


def test_a_failed_identification_links_to_its_result_page_with_the_reason(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    assert server.send("POST", "/api/home")[0] == 200  # the ramps below fit from home
    open_as_operator(page, server, "/identification.html")
    page.select_option("#ident-kind", "friction")
    page.fill("#kind-params input[data-param=peak_a]", "0.7")
    page.fill("#kind-params input[data-param=rate_a_per_s]", "0.2")
    page.fill("#ident-label", "browser e-stopped")
    page.click("#ident-start")
    expect(page.locator("#ident-status")).to_have_text("running")
    page.click("button.estop")
    expect(page.locator("#ident-status")).to_have_text("failed")
    link = page.locator("#ident-result-link")
    expect(link).to_contain_text("failed: experiment aborted")
    ident_id = page.inner_text("#ident-title").split()[1]
    reason = page.locator(f"#ident-table tr[data-ident-id='{ident_id}'] .ident-reason")
    expect(reason).to_contain_text("experiment aborted")
    screenshot(page, "identification-failed")
    reason.click()
    page.wait_for_url(f"**/identification-result.html?id={ident_id}")
    expect(page.locator("#result-status")).to_have_text("failed")
    expect(page.locator("#message")).to_contain_text("failed: experiment aborted")
    expect(page.locator("#result-plan")).to_contain_text("current ramps ±0.7 A")
    page.click("button.estop-reset")
    server.wait_for("/api/status", lambda s: s["estop"] is False)


def dismissing_next_dialog(page: Page) -> list[str]:
    """Dismiss the page's next dialog; the list its message goes into."""
    asked: list[str] = []

    def dismiss(dialog) -> None:
        asked.append(dialog.message)
        dialog.dismiss()

    page.once("dialog", dismiss)
    return asked


def overlap_px(a: dict, b: dict) -> float:
    """Area [px²] two bounding boxes share."""
    dx = min(a["right"], b["right"]) - max(a["left"], b["left"])
    dy = min(a["bottom"], b["bottom"]) - max(a["top"], b["top"])
    return max(dx, 0.0) * max(dy, 0.0)


def box(page: Page, selector: str) -> dict:
    return page.eval_on_selector(
        selector,
        """(e) => { const r = e.getBoundingClientRect();
            return {left: r.left, right: r.right, top: r.top, bottom: r.bottom}; }""",
    )


def test_the_pd_surface_is_a_log_heatmap_of_f_over_the_whole_grid_with_the_optimum_labelled(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    open_as_operator(page, server, "/design.html")
    page.wait_for_selector("body[data-ready=true]")
    # The page's defaults: a 100 deg step on the full model, 50 x 50 gains. Above 2.9 A/rad
    # kp asks more than 5 A, and most pairs overshoot or do not settle: most of the grid is
    # infeasible.
    page.click("#surface-start")
    page.wait_for_selector("body[data-surface=ready]", timeout=90_000)
    assert page.eval_on_selector("#surface-progress", "(p) => p.value") == 1.0
    traces = page.evaluate(
        """() => document.getElementById('surface-plot').data.map((t) => ({
            type: t.type, name: t.name, symbol: t.marker?.symbol ?? null,
            cells: (t.z ?? []).flat().filter((v) => v !== null).length,
            z: t.z ?? null, ticktext: t.colorbar?.ticktext ?? null}))"""
    )
    heat, shade = traces[0], traces[1]
    assert heat["type"] == "heatmap" and heat["cells"] == 50 * 50, "F on every cell"
    # Log colours: the colour axis is log10 F, its ticks read in F (2, 5, 10, 20 ...).
    assert {"2", "5", "10", "20"} <= set(heat["ticktext"])
    assert 0 < shade["cells"] < 50 * 50, "the infeasible region is shaded, not all of it"
    assert not any(t["symbol"] == "x" for t in traces), "no wall of crosses"
    # F of the infeasible cells carries at least one penalty of 10: above every feasible F.
    infeasible = [
        10**v
        for row_f, row_s in zip(heat["z"], shade["z"], strict=True)
        for v, s in zip(row_f, row_s, strict=True)
        if s is not None
    ]
    assert min(infeasible) > 10.0
    optimum = page.locator("#surface-plot .scatterlayer .point").last
    label = page.locator("#surface-plot .annotation-text-g").first
    expect(label).to_contain_text("optimum kp")
    marker = optimum.bounding_box()
    text = label.bounding_box()
    assert marker and text
    as_box = lambda b: {  # noqa: E731
        "left": b["x"],
        "right": b["x"] + b["width"],
        "top": b["y"],
        "bottom": b["y"] + b["height"],
    }
    assert overlap_px(as_box(marker), as_box(text)) == 0.0, "the label is clear of the marker"
    plot_area = box(page, "#surface-plot .nsewdrag")
    assert overlap_px(as_box(text), plot_area) == text["width"] * text["height"], (
        "the label is inside the plot"
    )
    expect(page.locator("#surface-best")).to_contain_text("optimum: kp")
    page.locator("#surface-plot").scroll_into_view_if_needed()
    screenshot(page, "design-pd-surface")


def test_the_design_page_shows_margins_with_and_without_the_low_pass(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    open_as_operator(page, server, "/design.html")
    page.wait_for_selector("body[data-ready=true]")
    page.select_option("#margins-type", "pidp")
    page.click("#margins-start")
    page.wait_for_selector("body[data-margins=ready]")
    rows = page.locator("#margins-table tbody tr")
    expect(rows).to_have_count(2)
    expect(rows.nth(0)).to_contain_text("yes")  # stable with the low-pass (Fig 3-26)
    expect(rows.nth(1)).to_contain_text("NO")  # unstable without it (Fig 3-27)
    nyquist = {t["name"] for t in plotted_traces(page, "nyquist-plot")}
    assert nyquist == {"with the low-pass", "without the low-pass", "−1"}
    page.locator("#margins-table").scroll_into_view_if_needed()
    screenshot(page, "design-margins")


def test_a_viewer_sees_the_lqr_q_of_eq_4_4_labelled_with_the_states_before_any_design(
    server: Server, viewer_page: Page
) -> None:
    page = viewer_page
    page.goto(server.url + "/design.html")
    page.wait_for_selector("body[data-ready=true]")
    expect(page.locator(".token-state")).to_have_text("viewer")
    grid = page.locator("#lqr-q")
    expect(grid.locator("input")).to_have_count(81)
    q = {
        (int(i), int(j)): float(v)
        for i, j, v in grid.locator("input").evaluate_all(
            "(inputs) => inputs.map((e) => [e.dataset.i, e.dataset.j, e.value])"
        )
    }
    eq_4_4 = {(0, 0): 8.4, (0, 2): 1.6, (2, 0): 1.6, (2, 2): 0.4, (5, 5): 6.0}
    assert q == {key: eq_4_4.get(key, 0.0) for key in q}
    rows = grid.locator(".q-row").all_inner_texts()
    assert rows[0] == "X1 θ − r" and rows[3] == "X4 base strain" and rows[5] == "X6 −f"
    assert grid.locator(".q-col").all_inner_texts() == [f"X{n}" for n in range(1, 10)]
    assert page.input_value("#lqr-r") == "1"
    page.locator("#lqr-form").scroll_into_view_if_needed()
    screenshot(page, "design-lqr-q-viewer")


def restore_controller(page: Page, controller: dict) -> None:
    """PUT `controller` (as GET /api/controller gives it) under the page's lease, forced: a
    later test must not find a forced, unstable LQR live (a plant switch re-selects it)."""
    page.evaluate(
        """(c) => import('/js/api.js').then((api) =>
            api.control('PUT', '/api/controller', {type: c.type, ...c.gains, force: true}))""",
        controller,
    )


def design_lqr(page: Page, server: Server, r: str, observer: str | None = None) -> None:
    open_as_operator(page, server, "/design.html")
    page.wait_for_selector("body[data-ready=true]")
    page.fill("#lqr-r", r)
    if observer is not None:
        page.select_option("#lqr-observer", observer)
    page.click("#lqr-design")
    # The design and its analysis run in the process pool: its first use starts it.
    page.wait_for_selector("body[data-lqr=designed]", timeout=POOL_TIMEOUT_MS)


def test_apply_asks_before_it_sends_a_design_its_own_analysis_calls_unstable(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    before = server.get("/api/controller")
    design_lqr(page, server, "1", "difference")
    # Eq 4-4's design with backward differences on thesis:0: GM 0.29.
    verdict = page.locator("#lqr-verdict")
    expect(verdict).to_contain_text("UNSTABLE on thesis:0: gain margin 0.29")
    asked = dismissing_next_dialog(page)
    page.click("#lqr-apply")
    page.wait_for_selector("body[data-lqr=refused]")
    assert "UNSTABLE" in asked[0] and "gain margin 0.29" in asked[0]
    expect(page.locator("#lqr-apply-state")).to_contain_text("not applied")
    assert server.get("/api/controller") == before, "nothing was sent"
    screenshot(page, "design-lqr-unstable-refused")


def test_an_lqr_design_confirmed_despite_its_verdict_is_applied_forced(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    before = server.get("/api/controller")
    design_lqr(page, server, "2", "difference")
    expect(page.locator("#lqr-verdict")).to_contain_text("UNSTABLE")
    page.once("dialog", lambda dialog: dialog.accept())
    with page.expect_request("**/api/controller") as sent:
        page.click("#lqr-apply")
    assert sent.value.post_data_json["force"] is True
    assert sent.value.post_data_json["observer"] == "difference"
    page.wait_for_selector("body[data-lqr=applied]")
    expect(page.locator("#message")).to_contain_text("live controller: LQR")
    status = server.get("/api/status")
    assert status["controller"]["type"] == "lqr" and len(status["controller"]["gains"]["K"]) == 9
    shown = page.inner_text("#lqr-k")
    assert f"{status['controller']['gains']['K'][0]:.4g}"[:4] in shown
    screenshot(page, "design-lqr-applied")
    restore_controller(page, before)


def test_the_design_page_offers_the_model_observer_first_and_its_design_applies_unforced(
    server: Server, operator_page: Page
) -> None:
    """The LQR's observer choice lists model (the default), difference, kalman;
    Eq 4-4's design with the model observer is stable on the full thesis:0 model (gain
    margin 1.66) and is applied without force, its observer sent with K."""
    page = operator_page
    before = server.get("/api/controller")
    design_lqr(page, server, "1")
    options = page.locator("#lqr-observer option").all_inner_texts()
    assert options == ["model (default)", "difference", "kalman"]
    page.select_option("#margins-type", "lqr")  # the margins form offers it too
    margins = page.locator("#margins-gains select[data-gain=observer] option")
    assert margins.all_inner_texts() == options
    expect(page.locator("#lqr-verdict")).to_contain_text("stable on thesis:0: gain margin 1.66")
    expect(page.locator("#lqr-preflight")).to_contain_text(
        "pre-flight on the live plant (thesis:0): stable · GM 1.66"
    )
    with page.expect_request("**/api/controller") as sent:
        page.click("#lqr-apply")
    body = sent.value.post_data_json
    assert body["observer"] == "model" and "force" not in body and len(body["K"]) == 9
    page.wait_for_selector("body[data-lqr=applied]")
    assert server.get("/api/controller")["gains"]["observer"] == "model"
    page.locator("#lqr-form").scroll_into_view_if_needed()
    screenshot(page, "design-lqr-model-observer")
    restore_controller(page, before)


def test_the_payload_page_tables_the_models_and_switches_the_simulated_plant(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    open_as_operator(page, server, "/payloads.html")
    page.wait_for_selector("body[data-ready=true]")
    g1 = page.locator("#table-g1 tbody tr")
    expect(g1).to_have_count(5)  # the thesis's four and the one identified above
    expect(page.locator("#table-g1")).to_contain_text("identified:browser 0 g")
    expect(page.locator("#table-g2")).to_contain_text("Eq 2-11")
    traces = {t["name"] for t in plotted_traces(page, "g1-plot")}
    assert {"thesis:0", "thesis:380", "identified:browser 0 g"} <= traces
    screenshot(page, "payloads")
    g1.filter(has_text="thesis:380").get_by_role("button", name="Simulate").click()
    expect(page.locator("#plant-state")).to_have_text(
        "simulated plant: thesis:380", timeout=POOL_TIMEOUT_MS
    )
    assert server.get("/api/status")["plant"] == "thesis:380"
    g1.filter(has_text="thesis:0").first.get_by_role("button", name="Simulate").click()
    expect(page.locator("#plant-state")).to_have_text(
        "simulated plant: thesis:0", timeout=POOL_TIMEOUT_MS
    )


def simulate_plant(page: Page, server: Server, model: str) -> None:
    open_as_operator(page, server, "/payloads.html")
    page.wait_for_selector("body[data-ready=true]")
    rows = page.locator("#table-g1 tbody tr", has_text=model)
    rows.first.get_by_role("button", name="Simulate").click()
    # The worker restarts on the new plant: seconds on a loaded machine.
    expect(page.locator("#plant-state")).to_have_text(
        f"simulated plant: {model}", timeout=POOL_TIMEOUT_MS
    )


def test_a_pre_flight_refusal_is_shown_with_its_analysis_and_forced_only_when_confirmed(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    # Designed on thesis:0 with R = 10 the loop is stable there (its own analysis), but
    # the server's pre-flight runs it on the simulated plant, here thesis:380: unstable.
    before = server.get("/api/controller")
    simulate_plant(page, server, "thesis:380")
    try:
        design_lqr(page, server, "10", "difference")
        expect(page.locator("#lqr-verdict")).to_contain_text("stable on thesis:0")
        expect(page.locator("#lqr-preflight")).to_contain_text(
            "pre-flight on the live plant (thesis:380): predicted unstable · GM 0.49"
        )
        asked = dismissing_next_dialog(page)
        page.click("#lqr-apply")
        page.wait_for_selector("body[data-lqr=refused]")
        assert asked[0].startswith("The server refused: predicted unstable")
        state = page.locator("#lqr-apply-state")
        expect(state).to_contain_text("not applied: predicted unstable")
        expect(state).to_contain_text("gain margin 0.49")  # the 409's analysis
        expect(state).to_contain_text("unstable modes 21.0 Hz")
        assert server.get("/api/controller") == before
        screenshot(page, "design-lqr-preflight-refused")

        page.once("dialog", lambda dialog: dialog.accept())
        with page.expect_request(
            lambda r: r.url.endswith("/api/controller") and "force" in (r.post_data or "")
        ) as forced:
            page.click("#lqr-apply")
        assert forced.value.post_data_json["force"] is True
        page.wait_for_selector("body[data-lqr=applied]")
        assert server.get("/api/controller")["type"] == "lqr"
    finally:
        # The controller found, before the plant goes back.
        restore_controller(page, before)
        simulate_plant(page, server, "thesis:0")


# -- the Benchmark page ----------------------------------------------------
# A tiny benchmark run from the form (two controllers, 0 g, a 30 deg step, 2 s) fills the
# table with its rows under the time-optimal limit and plots the responses overlaid; "Use
# this controller" shows the row's pre-flight verdict and makes it the live controller.
# Two robustness draws (the scheduled controller by default) add its table.
# In this module for its server and warm process pool; keys typed at a human's pace.

HUMAN_KEY_DELAY_MS = 50
BENCHMARKED = ("pd", "pidp")


def type_into(page: Page, selector: str, text: str) -> None:
    field = page.locator(selector)
    field.click()
    field.press("Control+a")
    field.press_sequentially(text, delay=HUMAN_KEY_DELAY_MS)


def test_a_tiny_benchmark_from_the_page_and_use_this_controller(
    server: Server, operator_page: Page
) -> None:
    page = operator_page
    before = server.get("/api/controller")
    open_as_operator(page, server, "/benchmark.html")
    page.wait_for_selector("body[data-ready=true]")
    expect(page.locator("#bench-source")).to_have_text("no benchmark yet: run one")
    # Every registry controller is offered; only two are kept, and only 0 g.
    for box in page.locator("#bench-controllers input").all():
        if box.get_attribute("value") not in BENCHMARKED:
            box.click()
    for box in page.locator("#bench-payloads input").all():
        if box.get_attribute("value") != "0":
            box.click()
    type_into(page, "#bench-steps", "30")
    type_into(page, "#bench-duration", "2")
    expect(page.locator("#robust-controller")).to_have_value("scheduled")
    type_into(page, "#robust-draws", "2")
    with page.expect_request("**/api/benchmark") as sent:
        page.click("#bench-start")
    body = sent.value.post_data_json
    assert body == {
        "payloads": [0],
        "steps_deg": [30],
        "seeds": 1,
        "duration_s": 2,
        "controllers": list(BENCHMARKED),
        "robustness": {"controller": "scheduled", "draws": 2},
    }
    expect(page.locator("#bench-progress")).to_be_visible()
    page.wait_for_selector("body[data-benchmark=shown]", timeout=POOL_TIMEOUT_MS)

    # The table: the time-optimal line of 0 g / 30 deg (0.726 s), then a row
    # per controller with its ratio to it.
    optimal = page.locator("#bench-table tr.optimal")
    expect(optimal).to_have_count(1)
    expect(optimal).to_contain_text("time-optimal (limit)")
    expect(optimal.locator("td").nth(3)).to_have_text("0.726")
    rows = page.locator("#bench-table tr[data-controller]")
    expect(rows).to_have_count(2)
    latest = server.get("/api/benchmark/latest")["result"]["rows"]
    for row, shown in zip(latest, rows.all(), strict=True):
        assert shown.get_attribute("data-controller") == row["controller"]
        cells = shown.locator("td")
        ratio = row["settle_ratio_to_optimal"]  # null: it never settles within 1 deg
        expect(cells.nth(4)).to_have_text("–" if ratio is None else f"{ratio:.2f}")
        expect(cells.nth(5)).to_have_text(f"{100 * row['overshoot']:.1f}")
    # One plot for the payload: a trace per controller and the limit's line.
    traces = page.evaluate(
        "() => document.getElementById('response-0').data.map((t) => [t.name, t.x.length])"
    )
    assert [name for name, _ in traces] == [*BENCHMARKED, "limit 30°: 0.73 s"]
    assert all(100 < n <= 500 for _, n in traces[:2])
    screenshot(page, "benchmark-tiny")
    # The robustness table: 0 g's share of the two draws meeting every target, then each
    # target's (the per_target keys), as the job's result has them.
    study = server.get("/api/benchmark/latest")["result"]["robustness"]["payloads"]["0"]
    robust = page.locator("#robust-table tbody tr")
    expect(robust).to_have_count(1)
    shares = [study["share_meeting_targets"], *study["per_target"].values()]
    expect(robust.locator("td")).to_have_text(["0", *[f"{100 * v:.0f} %" for v in shares]])
    heads = page.locator("#robust-table th[data-target]")
    assert [h.get_attribute("data-target") for h in heads.all()] == list(study["per_target"])
    expect(page.locator("#robust-source")).to_contain_text("scheduled over 2 draws")
    page.locator("#robust-panel").scroll_into_view_if_needed()
    screenshot(page, "benchmark-robustness")

    # Use this controller (PIDP, its thesis gains): the pre-flight's verdict, then live.
    pidp = page.locator("#bench-table tr[data-controller=pidp]")
    pidp.get_by_role("button", name="Use this controller").click()
    page.wait_for_selector("body[data-apply=applied]")
    expect(page.locator("#apply-preflight")).to_contain_text(
        "pre-flight on the live plant (thesis:0): stable · GM"
    )
    expect(page.locator("#live-controller")).to_contain_text("PIDP: kp 2.900")
    live = server.get("/api/controller")
    assert live["type"] == "pidp" and live["gains"]["kb"] == pytest.approx(0.7)
    expect(pidp).to_have_class("live")
    screenshot(page, "benchmark-use-controller")
    restore_controller(page, before)
    # Opened again, the page shows the newest benchmark (GET /api/benchmark/latest).
    page.reload()
    page.wait_for_selector("body[data-benchmark=shown]")
    expect(page.locator("#bench-source")).to_contain_text("(the newest)")
    expect(page.locator("#bench-table tr[data-controller]")).to_have_count(2)
    expect(page.locator("#bench-steps")).to_have_value("30")
    expect(page.locator("#robust-draws")).to_have_value("2")
    expect(page.locator("#robust-table tbody tr")).to_have_count(1)
