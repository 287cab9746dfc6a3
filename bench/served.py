"""`flexlab serve` on a free loopback port with a throwaway database, for the web benches."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator

import httpx

TOKEN = "bench-operator-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SERVE = "from backend.cli import main; raise SystemExit(main())"
HEALTHY_WITHIN_S = 180.0
"""Generous: the imports of a start take a minute on a loaded 2-core machine."""
POLL_S = 0.2


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextlib.contextmanager
def served_app(poll_s: float = POLL_S, settings: dict[str, str] | None = None) -> Iterator[str]:
    """Yield the base URL of a healthy server (asked every `poll_s`; `settings`: more FLEXLAB_*
    variables); stop it afterwards."""
    with serve(poll_s, **(settings or {})) as (base, _):
        yield base


@contextlib.contextmanager
def serve(poll_s: float = POLL_S, **env: str) -> Iterator[tuple[str, subprocess.Popen]]:
    """Yield (the base URL, the server's process) of a healthy server (asked every `poll_s`)
    with `env` added to its environment (FLEXLAB_* settings); stop it afterwards."""
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as data_dir:
        environment = {
            **os.environ,
            "FLEXLAB_DATABASE_URL": f"sqlite:///{data_dir}/flexlab.db",
            "FLEXLAB_DATA_DIR": data_dir,
            "FLEXLAB_OPERATOR_TOKEN": TOKEN,
            "FLEXLAB_HOST": "127.0.0.1",
            **env,
        }
        server = subprocess.Popen(
            [sys.executable, "-c", SERVE, "serve", "--port", str(port)],
            env=environment,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + HEALTHY_WITHIN_S
            while True:
                try:
                    if httpx.get(f"{base}/api/health", timeout=1.0).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline or server.poll() is not None:
                    raise RuntimeError("flexlab serve did not become healthy")
                time.sleep(poll_s)
            yield base, server
        finally:
            server.terminate()
            server.wait(30)
