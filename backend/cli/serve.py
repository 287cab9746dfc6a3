"""`flexlab serve`: the web application (REST, WebSocket, dashboard) under uvicorn."""

from __future__ import annotations

import argparse
import errno
import ipaddress
import logging
import socket
import sys
from pathlib import Path
from typing import Any

HARDWARE = ("sim", "das1600-emulated", "das1600")
WS_DEFLATE = False
"""No permessage-deflate on /ws/live: it compresses every frame once per viewer on the event
loop (with 50 viewers most of the loop's time, ahead of an E-stop); a frame is ~7 kB, 50 a
second, on the lab's network."""
GIL_SWITCH_INTERVAL_S = 0.001
"""The event loop gets the interpreter back within this from a thread computing in Python
(Python's default is 5 ms, waited at each step of a request such as an E-stop)."""


def port_number(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number 1..65535, got {text!r}")
    return port


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("serve", help="start the web application (settings: FLEXLAB_* variables)")
    p.add_argument("--host", help="address to listen on (default FLEXLAB_HOST, 127.0.0.1)")
    p.add_argument("--port", type=port_number, help="port (default FLEXLAB_PORT, 8000)")
    p.add_argument("--hardware", choices=HARDWARE, help="DAQ backend (default FLEXLAB_HARDWARE)")
    p.add_argument(
        "--sim-speed",
        metavar="{1,N,max}",
        help="the simulator's speed: 1 real time, N x real time, max as fast as the CPU"
        " allows (default FLEXLAB_SIM_SPEED, 1)",
    )
    p.add_argument(
        "--data-dir",
        type=Path,
        help="the lab's folder: its SQLite database flexlab.db (unless FLEXLAB_DATABASE_URL"
        " names another) and the operator token (default FLEXLAB_DATA_DIR, ./data)",
    )
    return p


def run(args: argparse.Namespace) -> int:
    """Settings, the listening socket, then the app: every configuration problem (a bad
    variable, a port in use, an exposed address without a token, a database or DAQ that
    cannot open) ends in one line and exit status 1, with no worker left running.

    Once the settings are valid and the socket bound, the workers' forkserver starts: its
    imports (numpy, numba, the worker's modules) run on the other core while this process
    imports the app and migrates the database, so the worker's start is a fork by the time
    the app asks for it."""
    from backend.worker.forkserver import start_forkserver, stop_forkserver

    names = ("host", "port", "hardware", "sim_speed", "data_dir")
    overrides = {k: v for k in names if (v := getattr(args, k)) is not None}
    settings = load_settings(overrides)
    check_exposure(settings)
    sock = listening_socket(settings.host, settings.port)
    sock.listen()
    print(f"flexlab: listening on {url(settings.host, settings.port)}", flush=True)
    start_forkserver()
    try:
        return _serve(settings, sock)
    finally:
        stop_forkserver()


def _serve(settings: Any, sock: socket.socket) -> int:
    import uvicorn

    from backend.app.main import create_app

    app = create_app(settings)
    quiet = _QuietStartupFailure(app)
    uvicorn_log = logging.getLogger("uvicorn.error")
    server = uvicorn.Server(
        uvicorn.Config(
            app,
            host=settings.host,
            port=settings.port,
            log_level="info",
            ws_per_message_deflate=WS_DEFLATE,
        )
    )
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    try:
        uvicorn_log.addFilter(quiet)  # uvicorn sets its loggers up in Config: filter after
        server.run(sockets=[sock])
    except SystemExit:  # uvicorn exits (status 3) when the lifespan fails
        if server.started:
            raise
    finally:
        uvicorn_log.removeFilter(quiet)
        sock.close()
    if not server.started:
        raise ValueError(getattr(app.state, "startup_error", None) or "the server did not start")
    return 0


def load_settings(overrides: dict[str, Any]) -> Any:
    """Settings from the environment and the flags; ValueError naming the variable."""
    from pydantic import ValidationError
    from pydantic_settings import SettingsError

    from backend.app.settings import Settings

    try:
        return Settings(**overrides)
    except ValidationError as exc:
        error = exc.errors()[0]
        name = "FLEXLAB_" + "_".join(map(str, error["loc"])).upper()
        raise ValueError(f"{name}: {error['msg']}") from None
    except SettingsError as exc:  # a complex value (FLEXLAB_CALIBRATION) that is not JSON
        field = str(exc).split('"')[1] if '"' in str(exc) else "?"
        raise ValueError(
            f'FLEXLAB_{field.upper()}: not valid JSON (e.g. {{"angle_v_per_rad": 2.0}})'
        ) from None


def url(host: str, port: int) -> str:
    """The address a browser on this machine opens (a wildcard host means this machine)."""
    shown = {"0.0.0.0": "127.0.0.1", "::": "[::1]"}.get(host, host)
    if ":" in shown and not shown.startswith("["):
        shown = f"[{shown}]"
    return f"http://{shown}:{port}"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(settings: Any) -> None:
    """Listening beyond this machine needs an operator token chosen beforehand
    (FLEXLAB_OPERATOR_TOKEN, or one already stored in the data folder)."""
    from backend.app.auth import TOKEN_FILE

    if is_loopback(settings.host) or settings.operator_token:
        return
    if (settings.data_dir / TOKEN_FILE).exists():
        return
    raise ValueError(
        f"FLEXLAB_HOST={settings.host} listens beyond this machine but no operator token is"
        " configured: set FLEXLAB_OPERATOR_TOKEN (or serve on 127.0.0.1 once to generate one)"
    )


def listening_socket(host: str, port: int) -> socket.socket:
    """A socket bound to host:port (uvicorn listens on it); ValueError if it cannot be."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
    except socket.gaierror as exc:
        raise ValueError(f"FLEXLAB_HOST: cannot resolve {host!r}: {exc.strerror}") from None
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        hint = (
            ": another program listens there (stop it, or choose FLEXLAB_PORT / --port)"
            if exc.errno == errno.EADDRINUSE
            else ""
        )
        raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror}{hint}") from None
    return sock


class _QuietStartupFailure(logging.Filter):
    """Drops uvicorn's traceback of a start-up failure that the app has already put in one
    line (`app.state.startup_error`); everything else passes."""

    def __init__(self, app: Any) -> None:
        super().__init__()
        self.app = app

    def filter(self, record: logging.LogRecord) -> bool:
        failed = getattr(self.app.state, "startup_error", None) is not None
        return not (failed and record.levelno >= logging.ERROR)
