"""What the browser tests share besides fixtures: the app's address and token with plain
HTTP checks, starting the app, Chromium's flags, screenshots."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Page

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
OUTPUT = Path(__file__).resolve().parents[2] / "test-output" / "browser"
DOCS_IMAGES = Path(__file__).resolve().parents[2] / "docs" / "images"
"""The screenshots the documentation shows: committed, and rewritten by every run of the test
that takes them (so a changed page shows as a changed image in `git status`)."""
SERVER_START_TIMEOUT_S = 90.0
VIEWPORT = {"width": 1400, "height": 900}


@dataclass(frozen=True)
class Server:
    """The running app: its base URL and operator token, and plain HTTP to check it."""

    url: str
    token: str

    def get(self, path: str) -> Any:
        with urllib.request.urlopen(self.url + path, timeout=5) as response:
            return json.load(response)

    def send(self, method: str, path: str, body: Any = None) -> tuple[int, Any]:
        """A REST request with the operator token (no lease): (status, JSON body)."""
        request = urllib.request.Request(
            self.url + path,
            method=method,
            data=None if body is None else json.dumps(body).encode(),
            headers={"Authorization": f"Bearer {self.token}", "Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(request, timeout=30) as response:
                raw = response.read()
                return response.status, json.loads(raw) if raw else None
        except urllib.error.HTTPError as error:
            return error.code, json.loads(error.read() or b"null")

    def wait_for(self, path: str, check: Callable[[Any], bool], timeout_s: float = 10.0) -> Any:
        """GET `path` until `check(body)` holds; the last body, or AssertionError."""
        deadline = time.monotonic() + timeout_s
        while True:
            body = self.get(path)
            if check(body):
                return body
            if time.monotonic() > deadline:
                raise AssertionError(f"GET {path} never satisfied the check; last: {body}")
            time.sleep(0.1)


def page_control(page: Any, method: str, path: str, body: Any = None) -> tuple[int, Any]:
    """A control request of the tab (its api.js, under its lease): (status, body or message)."""
    return page.evaluate(
        """async ([method, path, body]) => {
            const api = await import("/js/api.js");
            try { return [200, await api.control(method, path, body ?? undefined)]; }
            catch (error) { return [error.status, error.message]; }
        }""",
        [method, path, body],
    )


@contextlib.contextmanager
def served(tmp_path_factory: pytest.TempPathFactory, *options: str) -> Iterator[Server]:
    """The real app (`flexlab serve` with `options`, simulator, a throwaway SQLite
    database) on a free loopback port; its log in test-output/browser/server.log."""
    OUTPUT.mkdir(parents=True, exist_ok=True)
    data_dir = tmp_path_factory.mktemp("flexlab-data")
    port = free_port()
    token = secrets.token_urlsafe(16)
    env = {
        **os.environ,
        "FLEXLAB_DATABASE_URL": f"sqlite:///{data_dir / 'flexlab.db'}",
        "FLEXLAB_DATA_DIR": str(data_dir),
        "FLEXLAB_OPERATOR_TOKEN": token,
        "FLEXLAB_HARDWARE": "sim",
    }
    log = OUTPUT / "server.log"
    flexlab = Path(sys.executable).with_name("flexlab")
    with log.open("w") as log_file:
        process = subprocess.Popen(
            [str(flexlab), "serve", "--host", "127.0.0.1", "--port", str(port), *options],
            env=env,
            stdout=log_file,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(url, process, log)
        yield Server(url, token)
    finally:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until_healthy(url: str, process: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + SERVER_START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(
                f"flexlab serve exited with {process.returncode}:\n{log.read_text()}"
            )
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=2) as response:
                if response.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        time.sleep(0.2)
    raise RuntimeError(
        f"flexlab serve not healthy in {SERVER_START_TIMEOUT_S:g} s:\n{log.read_text()}"
    )


def screenshot(page: Page, name: str) -> None:
    """Saves the page as test-output/browser/NAME.png, and as docs/images/NAME.png when the
    documentation shows that screenshot."""
    page.screenshot(path=str(OUTPUT / f"{name}.png"))
    shown = DOCS_IMAGES / f"{name}.png"
    if shown.exists():
        shown.write_bytes((OUTPUT / f"{name}.png").read_bytes())


def open_as_operator(page: Page, server: Server, path: str) -> None:
    """Opens a page of the operator's tab, giving it the token if no test has yet."""
    page.goto(server.url + path)
    if page.evaluate("() => sessionStorage.getItem('flexlab.operatorToken')") is None:
        page.evaluate(
            "(token) => sessionStorage.setItem('flexlab.operatorToken', token)", server.token
        )
        page.reload()
