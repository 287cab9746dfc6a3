"""The live page on the simulator at 20x real time (`flexlab serve --sim-speed 20`): it says
the speed, its plot follows the loop's simulated clock (20 s of rig time in about a second),
nothing reaches the page lost, and the run it watched is stored whole."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from browser_harness import VIEWPORT, Server, screenshot, served
from playwright.sync_api import Browser, Page, expect

RUN_S = 20.0
PERIOD_S = 0.003


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with served(tmp_path_factory, "--sim-speed", "20") as running:
        yield running


def shown_up_to(page: Page, t: float) -> None:
    """Until the live plot has drawn the loop's time `t` [s]."""
    page.wait_for_function(
        "(t) => Number(document.querySelector('#live-plot').dataset.latestT) > t", arg=t
    )


def test_the_live_page_follows_a_run_at_20x_and_the_run_is_stored_whole(
    browser: Browser, server: Server, page_errors: list[str]
):
    context = browser.new_context(viewport=VIEWPORT)
    context.add_init_script(
        f"sessionStorage.setItem('flexlab.operatorToken', {json.dumps(server.token)})"
    )
    page = context.new_page()
    page.on("pageerror", lambda error: page_errors.append(str(error)))
    page.goto(server.url + "/", timeout=90_000)  # Plotly's first parse, on a loaded machine
    expect(page.locator("#connection")).to_have_text("open")
    expect(page.locator("#health-speed")).to_have_text("20× real time")
    assert server.get("/api/status")["speed"] == 20
    shown_up_to(page, 0.0)
    run = page.evaluate(
        """async (body) => (await import("/js/api.js")).control("POST", "/api/runs", body)""",
        {
            "controller": {"type": "pd", "kp": 2.9, "kd": 1.4},
            "duration_s": RUN_S,
            "reference": {"type": "square", "amplitude_deg": 30.0, "period_s": 4.0},
            "label": "20x",
        },
    )
    stored = server.wait_for(
        f"/api/runs/{run['id']}", lambda r: r["status"] != "running", timeout_s=60.0
    )
    end_t = (server.get("/api/status")["samples_written"] - 1) * PERIOD_S
    shown_up_to(page, end_t - 1.0)  # drawn at most a frame or two behind the loop
    screenshot(page, "live-20x")
    assert stored["status"] == "completed"
    t = server.get(f"/api/runs/{run['id']}/signals")["t"]
    assert len(t) == round(RUN_S / PERIOD_S) + 1
    assert t == pytest.approx([k * PERIOD_S for k in range(len(t))], abs=1e-5)  # float32
    expect(page.locator("#health-lost")).to_have_text("0")
    context.close()
    assert page_errors == []
