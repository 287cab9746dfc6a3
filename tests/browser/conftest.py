"""Browser test set-up: the real app (`flexlab serve`, simulator, a throwaway SQLite
database) on a free loopback port, and Debian's Chromium driven by Playwright.

Screenshots go to test-output/browser/ (gitignored), those the docs show also to docs/images/;
the server's log goes to test-output/browser/.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from browser_harness import CHROMIUM, CHROMIUM_ARGS, VIEWPORT, Server, served
from playwright.sync_api import Browser, Page, expect, sync_playwright

expect.set_options(timeout=10_000)
"""Assertions wait as long as actions: a loaded 2-core machine (the worker, the pool and
Chromium share it) can take more than Playwright's default 5 s to switch the plant."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with served(tmp_path_factory) as running:
        yield running


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    """One Chromium per module. Not per session: Playwright's sync API keeps an asyncio
    loop running in the main thread while it is open, and the later tests that call
    asyncio.run() (tests/test_ws.py) then fail."""
    with sync_playwright() as playwright:
        # launch() gives each run a fresh, empty user-data-dir of its own.
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser
        browser.close()


def open_page(browser: Browser, errors: list[str]) -> Page:
    page = browser.new_context(viewport=VIEWPORT).new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.set_default_timeout(10_000)
    return page


@pytest.fixture(scope="module")
def page_errors() -> list[str]:
    return []


@pytest.fixture(scope="module")
def operator_page(browser: Browser, server: Server, page_errors: list[str]) -> Iterator[Page]:
    """One operator's tab for the module: it keeps its token and control lease throughout."""
    page = open_page(browser, page_errors)
    yield page
    page.context.close()


@pytest.fixture
def viewer_page(browser: Browser, page_errors: list[str]) -> Iterator[Page]:
    page = open_page(browser, page_errors)
    yield page
    page.context.close()
