"""Faults a backend can be told to have, for the safety tests: one model for the emulated
DAS-1600 (per port access) and the simulator (per read, write and zeroing)."""

from __future__ import annotations

import errno
import os


class InjectedFaults:
    """Mixin of a backend that can fail on purpose.

    - `fail_io(after_accesses, count, error)`: after `after_accesses` accesses succeed,
      `count` accesses (None: every one) fail with the OSError the kernel would raise.
    - `stall_conversions`: an A/D conversion never finishes.

    The backend calls `_access(where)` at each access (`where`: an I/O port number or a
    description); nothing is allocated unless a fault is armed.
    """

    stall_conversions: bool = False
    _io_errors_skip: int = 0
    _io_errors_left: int = 0
    _io_errno: int = errno.EIO

    def fail_io(
        self, after_accesses: int = 0, count: int | None = 1, error: int = errno.EIO
    ) -> None:
        """Let `count` accesses (None: all) fail with OSError(`error`) after some succeed."""
        self._io_errors_skip = after_accesses
        self._io_errors_left = -1 if count is None else count
        self._io_errno = error

    def _access(self, where: int | str) -> None:
        if self._io_errors_left == 0:
            return
        if self._io_errors_skip > 0:
            self._io_errors_skip -= 1
            return
        if self._io_errors_left > 0:
            self._io_errors_left -= 1
        place = f"I/O port 0x{where:X}" if isinstance(where, int) else where
        raise OSError(self._io_errno, f"{os.strerror(self._io_errno)} ({place})")
