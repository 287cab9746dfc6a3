"""`flexlab serve`: the web application (REST, WebSocket, dashboard) under uvicorn."""

from __future__ import annotations

import argparse
from typing import Any

HARDWARE = ("sim", "das1600-emulated", "das1600")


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
    return p


def run(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from backend.app.main import create_app
    from backend.app.settings import Settings

    overrides = {k: v for k in ("host", "port", "hardware") if (v := getattr(args, k)) is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        error = exc.errors()[0]
        name = "FLEXLAB_" + "_".join(map(str, error["loc"])).upper()
        raise ValueError(f"{name}: {error['msg']}") from None
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    return 0
