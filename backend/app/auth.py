"""Operator access: the Bearer token and the control lease (one operator at a time)."""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from backend.app.errors import Conflict

log = logging.getLogger(__name__)

TOKEN_FILE = "operator-token"


def load_or_create_token(configured: str | None, data_dir: Path) -> str:
    """The configured token; else the one stored under `data_dir`; else a new one, stored
    (mode 0600) and printed once."""
    if configured:
        return configured
    path = data_dir / TOKEN_FILE
    if path.exists():
        return path.read_text().strip()
    token = secrets.token_urlsafe(24)
    data_dir.mkdir(parents=True, exist_ok=True)
    path.touch(mode=0o600)
    path.write_text(token + "\n")
    print(f"flexlab: generated the operator token (stored in {path}): {token}", flush=True)
    return token


def token_matches(token: str, presented: str | None) -> bool:
    return presented is not None and secrets.compare_digest(token.encode(), presented.encode())


@dataclass(frozen=True)
class LeaseState:
    held: bool
    expires_in_s: float | None


class ControlLease:
    """One lease at a time, expiring `ttl_s` after its last use; `clock` in seconds."""

    def __init__(self, ttl_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.ttl_s = ttl_s
        self._clock = clock
        self._lock = threading.Lock()
        self._lease_id: str | None = None
        self._expires_at = 0.0

    def acquire(self, lease_id: str | None) -> tuple[str, float]:
        """Take the lease, or renew it if `lease_id` holds it; Conflict if another holds it."""
        with self._lock:
            if self._held_by_other(lease_id):
                raise Conflict(self._held_message())
            if self._lease_id is None or self._lease_id != lease_id:
                self._lease_id = secrets.token_urlsafe(16)
            self._expires_at = self._clock() + self.ttl_s
            return self._lease_id, self.ttl_s

    def check(self, lease_id: str | None) -> None:
        """Let a control request through (renewing the lease it holds); Conflict if another
        operator holds the lease."""
        with self._lock:
            if self._held_by_other(lease_id):
                raise Conflict(self._held_message())
            if self._lease_id is not None:
                self._expires_at = self._clock() + self.ttl_s

    def release(self, lease_id: str | None) -> None:
        """Give the lease up; Conflict if `lease_id` is not the one held."""
        with self._lock:
            if self._held_by_other(lease_id):
                raise Conflict(self._held_message())
            self._lease_id = None

    def state(self) -> LeaseState:
        with self._lock:
            if not self._active():
                return LeaseState(False, None)
            return LeaseState(True, round(self._expires_at - self._clock(), 3))

    def _active(self) -> bool:
        if self._lease_id is not None and self._clock() >= self._expires_at:
            self._lease_id = None
        return self._lease_id is not None

    def _held_by_other(self, lease_id: str | None) -> bool:
        return self._active() and lease_id != self._lease_id

    def _held_message(self) -> str:
        remaining_s = self._expires_at - self._clock()
        return (
            "the control lease is held by another operator (X-Lease-Id): it is released or"
            f" expires in {remaining_s:.0f} s"
        )
