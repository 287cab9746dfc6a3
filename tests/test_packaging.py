"""The app as a user installs it: the wheel built from what the Dockerfile copies, installed
into a fresh virtualenv outside the checkout, `flexlab serve` started from another folder.

Only flexlab comes from the wheel (`--no-deps`); its dependencies come from this test's own
environment through a .pth file, so the test downloads nothing. That environment's editable
install (a finder installed by a .pth file of its site-packages) does not reach the fresh
one: a path a .pth file adds gets no .pth processing of its own.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import sysconfig
import urllib.request
from pathlib import Path

from browser.browser_harness import wait_until_healthy  # the browser tests' server start
from test_access import free_port

ROOT = Path(__file__).resolve().parents[1]
WHERE_FROM = """import json, backend
shipped = [str(backend.shipped_dir(name)) for name in ("frontend", "migrations")]
print(json.dumps([backend.__file__, *shipped]))"""
"""Where the fresh virtualenv's python finds flexlab (the server started alike finds it so)."""


def dockerfile_sources() -> list[str]:
    """The files and folders the Dockerfile copies into its build folder, each to its own
    name there (`COPY a b ./` or `COPY a a`), before `RUN pip install .`."""
    text = (ROOT / "Dockerfile").read_text()
    assert "RUN pip install . " in text
    sources = []
    for line in text.splitlines():
        words = line.split()
        if words[:1] == ["COPY"]:
            *names, dest = words[1:]
            assert dest in ("./", names[0]), f"unexpected Dockerfile line: {line}"
            sources += names
    return sources


def build_wheel(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    for name in dockerfile_sources():
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name)
        else:
            shutil.copy2(ROOT / name, src / name)
    dist = tmp_path / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(src)],
        check=True,
    )
    (wheel,) = dist.glob("flexlab-*.whl")
    return wheel


def install_in_fresh_venv(wheel: Path, venv: Path) -> Path:
    """`venv` with flexlab from `wheel` and the dependencies of this environment; its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    subprocess.run(
        [*pip, "--python", str(python), "install", "--no-deps", "--no-index", "-q", str(wheel)],
        check=True,
    )
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "flexlab-test-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python


def get(url: str) -> tuple[str, bytes]:
    """The content type and body of a 2xx answer (HTTPError otherwise)."""
    with urllib.request.urlopen(url, timeout=5) as response:
        return response.headers["content-type"], response.read()


def test_the_wheel_serves_the_app_from_a_fresh_virtualenv(tmp_path):
    venv = tmp_path / "venv"
    python = install_in_fresh_venv(build_wheel(tmp_path), venv)
    elsewhere = tmp_path / "elsewhere"
    data = tmp_path / "data"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env |= {
        "FLEXLAB_DATABASE_URL": f"sqlite:///{data / 'flexlab.db'}",
        "FLEXLAB_DATA_DIR": str(data),
        "FLEXLAB_OPERATOR_TOKEN": secrets.token_urlsafe(16),
        "FLEXLAB_HARDWARE": "sim",
    }
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = tmp_path / "server.log"
    with log.open("w") as log_file:
        server = subprocess.Popen(
            [str(venv / "bin" / "flexlab"), "serve", "--host", "127.0.0.1", "--port", str(port)],
            cwd=elsewhere,
            env=env,
            stdout=log_file,
            stderr=subprocess.STDOUT,
        )
    try:
        where = subprocess.run(
            [str(python), "-c", WHERE_FROM],
            cwd=elsewhere,
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
        for path in json.loads(where.stdout):  # not the checkout's, not the editable install's
            assert Path(path).is_relative_to(venv) and Path(path).exists(), path
        wait_until_healthy(url, server, log)
        assert json.loads(get(url + "/api/health")[1])["status"] == "ok"
        for path, page in [("/", "index.html"), ("/runs", "runs.html")]:
            kind, body = get(url + path)
            assert "text/html" in kind and body == (ROOT / "frontend" / page).read_bytes()
        assert b"/static/vendor/docs/swagger-ui-bundle.js" in get(url + "/docs")[1]
        kind, swagger_js = get(url + "/static/vendor/docs/swagger-ui-bundle.js")
        assert "javascript" in kind and len(swagger_js) > 500_000
    finally:
        server.terminate()
        server.wait(timeout=20)
