"""The API docs render in Chromium with every request beyond the app refused (a lab
offline), and each page opens under its bare name with its scripts running.
Screenshots: test-output/browser/."""

from __future__ import annotations

from collections.abc import Iterator
from urllib.parse import urlsplit

import pytest
from browser_harness import Server, screenshot
from playwright.sync_api import Page, Route, expect

LOCAL_HOSTS = {"127.0.0.1", "localhost"}


@pytest.fixture(autouse=True)
def no_page_errors(page_errors: list[str]) -> Iterator[None]:
    page_errors.clear()
    yield
    assert page_errors == [], "uncaught errors in the page"


@pytest.fixture
def refused(viewer_page: Page) -> list[str]:
    """The URLs beyond this machine that the page asked for: each is aborted."""
    urls: list[str] = []

    def only_local(route: Route) -> None:
        url = route.request.url
        if url.startswith("data:") or urlsplit(url).hostname in LOCAL_HOSTS:
            route.continue_()
        else:
            urls.append(url)
            route.abort()

    viewer_page.context.route("**/*", only_local)
    return urls


def test_swagger_ui_lists_the_operations_offline(
    server: Server, viewer_page: Page, refused: list[str]
) -> None:
    page = viewer_page
    operations = sum(len(methods) for methods in server.get("/openapi.json")["paths"].values())
    page.goto(server.url + "/docs")
    expect(page.locator(".opblock")).to_have_count(operations)
    expect(page.locator(".opblock-summary-path", has_text="/api/health")).to_be_visible()
    screenshot(page, "docs-offline")
    assert refused == []


def test_redoc_lists_the_operations_offline(
    server: Server, viewer_page: Page, refused: list[str]
) -> None:
    page = viewer_page
    page.goto(server.url + "/redoc")
    expect(page.locator("h1", has_text="flexlab")).to_be_visible()
    expect(page.get_by_text("/api/health").first).to_be_attached()
    screenshot(page, "redoc-offline")
    assert [urlsplit(url).path for url in refused] in ([], ["/redoc/logo-mini.svg"])  # its badge


@pytest.mark.parametrize(
    "name", ["runs", "compare", "identification", "payloads", "design", "benchmark", "commission"]
)
def test_a_page_opens_under_its_bare_name(server: Server, viewer_page: Page, name: str) -> None:
    page = viewer_page
    page.goto(f"{server.url}/{name}")
    expect(page.locator("header.app-header nav a")).to_have_count(8)  # its scripts ran
    expected_title = page.evaluate(
        "async (name) => new DOMParser().parseFromString("
        "await (await fetch(`/${name}.html`)).text(), 'text/html').title",
        name,
    )
    assert page.title() == expected_title
    current = page.locator("header.app-header nav a[aria-current=page]")
    expect(current).to_have_attribute("href", f"/{name}.html")  # the header marks this page
