"""Operator access: the Bearer token and the control lease (one operator at a time)."""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from backend.app.errors import Conflict

log = logging.getLogger(__name__)

TOKEN_FILE = "operator-token"
TAKEN_OVER_KEPT = 16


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
    """One lease at a time, expiring `ttl_s` after its last use; `clock` in seconds.

    `acquire(..., take_over=True)` takes it from another holder; the ids taken over (the
    last `TAKEN_OVER_KEPT`) get a Conflict saying so while someone else holds the lease.
    A Conflict names the holder as it named itself (`holder`; else "another operator") and
    carries `{"lease": {"taken_over", "holder", "expires_in_s"}}` for a page to word."""

    def __init__(self, ttl_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.ttl_s = ttl_s
        self._clock = clock
        self._lock = threading.Lock()
        self._lease_id: str | None = None
        self._expires_at = 0.0
        self._taken_over: deque[str] = deque(maxlen=TAKEN_OVER_KEPT)
        self._holder: str | None = None

    def acquire(
        self, lease_id: str | None, take_over: bool = False, holder: str | None = None
    ) -> tuple[str, float]:
        """Take the lease, or renew it if `lease_id` holds it; Conflict if another holds it,
        unless `take_over` (the other holder's id then stops working). `holder`: who takes
        it, in words, for the others' refusals ("the Design page in another tab")."""
        with self._lock:
            if self._held_by_other(lease_id):
                if not take_over:
                    raise self._conflict(lease_id)
                self._taken_over.append(self._lease_id)
                log.warning("control lease taken over by %s", holder or "another operator")
            if self._lease_id is None or self._lease_id != lease_id:
                self._lease_id = secrets.token_urlsafe(16)
                self._holder = holder
            self._expires_at = self._clock() + self.ttl_s
            return self._lease_id, self.ttl_s

    def check(self, lease_id: str | None) -> None:
        """Let a control request through (renewing the lease it holds); Conflict if another
        operator holds the lease."""
        with self._lock:
            if self._held_by_other(lease_id):
                raise self._conflict(lease_id)
            if self._lease_id is not None:
                self._expires_at = self._clock() + self.ttl_s

    def release(self, lease_id: str | None) -> None:
        """Give the lease up; Conflict if `lease_id` is not the one held."""
        with self._lock:
            if self._held_by_other(lease_id):
                raise self._conflict(lease_id)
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

    def _conflict(self, lease_id: str | None) -> Conflict:
        remaining_s = self._expires_at - self._clock()
        taken_over = lease_id is not None and lease_id in self._taken_over
        holder = self._holder or "another operator"
        if taken_over:
            message = (
                f"the control lease was taken over by {holder}: take it back with"
                ' POST /api/lease {"take_over": true}'
            )
        else:
            message = (
                f"the control lease is held by {holder} (X-Lease-Id): it is released or"
                f' expires in {remaining_s:.0f} s; POST /api/lease {{"take_over": true}} takes it'
            )
        lease = {"taken_over": taken_over, "holder": self._holder, "expires_in_s": remaining_s}
        return Conflict(message, {"lease": lease})
