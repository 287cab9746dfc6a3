"""The port-I/O boundary: byte reads and writes at x86 I/O port numbers.

`PortIO` is all a register-level driver sees. `DevPort` implements it on Linux through
`/dev/port` (file offset = port number; needs CAP_SYS_RAWIO, refused under kernel
lockdown). The emulated card in `hardware.daq.emulated` implements it in memory.
"""

from __future__ import annotations

import errno
import os
from typing import Protocol

from hardware.daq.config import DEV_PORT, LOCKDOWN_PATH
from hardware.daq.errors import (
    KernelLockdownError,
    PortAccessError,
    PortDeviceMissingError,
    PortPermissionError,
)


class PortIO(Protocol):
    """Byte-wide port I/O. Failures are OSError, as the kernel reports them."""

    def inb(self, port: int) -> int:
        """Read one byte from an I/O port."""
        ...

    def outb(self, port: int, value: int) -> None:
        """Write one byte (0..255) to an I/O port."""
        ...

    def close(self) -> None:
        """Release the port-I/O device."""
        ...


def kernel_lockdown(lockdown_path: str = LOCKDOWN_PATH) -> str | None:
    """The active kernel lockdown mode ('integrity', 'confidentiality'), None if none/unknown.

    The file reads e.g. "none [integrity] confidentiality": the bracketed word is active.
    """
    try:
        with open(lockdown_path, encoding="ascii") as f:
            text = f.read()
    except OSError:
        return None
    start, end = text.find("["), text.find("]")
    if start < 0 or end < start:
        return None
    mode = text[start + 1 : end].strip()
    return None if mode == "none" else mode


def port_open_error(exc: OSError, path: str, lockdown_path: str) -> PortAccessError:
    """Translate the kernel's refusal to open the port device into an operator's message."""
    if exc.errno in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        return PortDeviceMissingError(
            f"{path} does not exist on this machine ({exc.strerror}): the kernel has no"
            " port-I/O device (built without CONFIG_DEVPORT), or this is a container started"
            " without the device (docker run --device /dev/port --cap-add SYS_RAWIO)"
        )
    if exc.errno == errno.EACCES:
        return PortPermissionError(
            f"permission denied opening {path}: port I/O needs root (the device is normally"
            " root-only) and the CAP_SYS_RAWIO capability; run the hardware worker as root"
        )
    if exc.errno == errno.EPERM:
        mode = kernel_lockdown(lockdown_path)
        if mode is not None:
            return KernelLockdownError(
                f"the kernel refuses {path}: kernel lockdown is active ('{mode}' in"
                f" {lockdown_path}, usually because of Secure Boot). Raw port I/O is"
                " impossible under lockdown: disable Secure Boot or boot with lockdown=none"
            )
        return PortPermissionError(
            f"operation not permitted opening {path}: the process lacks CAP_SYS_RAWIO;"
            " run the hardware worker as root (or grant it CAP_SYS_RAWIO)"
        )
    return PortAccessError(f"cannot open {path}: {exc.strerror or exc}")


class DevPort:
    """Port I/O through /dev/port: `os.preadv`/`os.pwrite` of one byte at offset = port.

    The byte buffers are preallocated, so `inb` and `outb` allocate nothing.
    """

    def __init__(self, fd: int, path: str) -> None:
        self.path = path
        self._fd = fd
        self._read_buffer = bytearray(1)
        self._read_buffers = [self._read_buffer]
        self._write_buffer = bytearray(1)

    @classmethod
    def open(cls, path: str = DEV_PORT, lockdown_path: str = LOCKDOWN_PATH) -> DevPort:
        """Open the port device; raise a PortAccessError subclass saying why not."""
        try:
            fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
        except OSError as exc:
            raise port_open_error(exc, path, lockdown_path) from exc
        return cls(fd, path)

    def inb(self, port: int) -> int:
        if os.preadv(self._fd, self._read_buffers, port) != 1:
            raise OSError(errno.EIO, f"short read from I/O port 0x{port:X} via {self.path}")
        return self._read_buffer[0]

    def outb(self, port: int, value: int) -> None:
        self._write_buffer[0] = value
        if os.pwrite(self._fd, self._write_buffer, port) != 1:
            raise OSError(errno.EIO, f"short write to I/O port 0x{port:X} via {self.path}")

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
