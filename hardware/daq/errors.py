"""Exceptions of the DAQ boundary, with messages written for the operator at the rig.

Everything a backend raises is a `DaqError`. `open()` raises a `DaqStartupError`
(subclass says why); a failure while running (`read`, `write`, `safe`) is a `DaqIOError`.
"""

from __future__ import annotations


class DaqError(Exception):
    """Any failure of the data-acquisition boundary."""


class DaqStartupError(DaqError):
    """The DAQ could not be opened; nothing is left driving the motor."""


class PortAccessError(DaqStartupError):
    """The port-I/O device could not be opened."""


class PortDeviceMissingError(PortAccessError):
    """There is no port-I/O device node (no /dev/port)."""


class PortPermissionError(PortAccessError):
    """Port I/O was refused for lack of privilege (root / CAP_SYS_RAWIO)."""


class KernelLockdownError(PortAccessError):
    """The kernel is locked down (Secure Boot) and refuses raw port I/O."""


class BoardNotFoundError(DaqStartupError):
    """Nothing with the expected board ID answers at the configured base address."""


class BoardConfigurationError(DaqStartupError):
    """The board answers but its jumpers do not match the configuration."""


class SelfCheckError(DaqStartupError):
    """The board was found but failed the self-check at open."""


class DaqIOError(DaqError):
    """A read or write failed while running; the outputs were driven to the safe state."""


class ConversionTimeoutError(DaqIOError):
    """An A/D conversion did not finish within the timeout."""
