"""`flexlab serve --data-dir DIR`: the database and the operator token together in DIR,
wherever the command was started; the URL printed as soon as the socket listens."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from backend.app.settings import Settings

FLEXLAB = str(Path(sys.executable).with_name("flexlab"))
START_DEADLINE_S = 120.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A real `flexlab serve --data-dir` started from another folder, until healthy:
    (data dir, started-from folder, port, output)."""
    root = tmp_path_factory.mktemp("serve")
    data_dir, elsewhere = root / "lab", root / "elsewhere"
    elsewhere.mkdir()
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FLEXLAB_")}
    log = root / "serve.log"
    with log.open("w") as out:
        process = subprocess.Popen(
            [FLEXLAB, "serve", "--port", str(port), "--data-dir", str(data_dir)],
            env=env | {"FLEXLAB_REALTIME": "false", "FLEXLAB_WORKER_SPARE": "false"},
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=elsewhere,
        )
    deadline = time.monotonic() + START_DEADLINE_S
    try:
        while True:
            assert process.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2):
                    break
            except OSError:
                time.sleep(0.2)
        yield data_dir, elsewhere, port, log.read_text()
    finally:
        process.terminate()
        process.wait(timeout=30)


def test_the_database_and_the_token_are_in_the_data_dir(served):
    data_dir, elsewhere, _, output = served
    assert (data_dir / "flexlab.db").is_file()
    token = (data_dir / "operator-token").read_text().strip()
    assert token in output
    assert list(elsewhere.iterdir()) == [], "nothing lands in the folder serve started from"


def test_the_url_is_printed_before_the_app_starts(served):
    _, _, port, output = served
    lines = output.splitlines()
    listening = lines.index(f"flexlab: listening on http://127.0.0.1:{port}")
    token = next(i for i, line in enumerate(lines) if "generated the operator token" in line)
    assert listening < token, output


def test_the_database_follows_the_data_dir_unless_named(tmp_path):
    assert Settings(data_dir=tmp_path).database_url == f"sqlite:///{tmp_path / 'flexlab.db'}"
    named = "postgresql://lab@db/flexlab"
    assert Settings(data_dir=tmp_path, database_url=named).database_url == named
