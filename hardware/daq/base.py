"""The one interface of every DAQ backend.

Life cycle: construct (touches nothing) -> `open()` (self-check, outputs zeroed) ->
per tick `read()` then `write(current_a)` -> `close()` (outputs zeroed). Use it as a
context manager. Any exception in `open`, `read`, `write` drives the outputs to the safe
state (zero current) before it propagates; a failed DAQ stays failed until closed.

Hot path: `read` fills the preallocated `volts` and `measured` arrays in place and
`write` converts one float; neither allocates an array nor logs.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from typing import ClassVar, NoReturn, Self

import numpy as np

from hardware.daq.config import DaqConfig
from hardware.daq.errors import DaqError, DaqIOError, DaqStartupError
from hardware.sensors import CHANNELS


class Daq(ABC):
    """Four analogue inputs (angle, speed, base strain, second strain) and one motor current.

    Attributes read by the worker: `volts` (sensor voltages of the last `read`),
    `measured` (the same in SI: rad, rad/s, strain volts), `commanded_current_a` (the
    current the outputs command now, after saturation and D/A quantisation).
    """

    name: ClassVar[str]

    def __init__(self, config: DaqConfig) -> None:
        self.config = config
        self.volts = np.zeros(len(CHANNELS))
        self.measured = np.zeros(len(CHANNELS))
        self.commanded_current_a = 0.0
        self.is_open = False
        self.fault: DaqError | None = None
        self._offset_v = config.calibration.offsets
        self._v_per_si = config.calibration.gains
        self._max_current_a = config.motor.max_current_a

    # -- the interface -------------------------------------------------------------------

    def open(self) -> Self:
        """Acquire the device, zero the outputs, run the self-check; raise DaqStartupError."""
        if self.is_open:
            raise DaqError(f"{self.name}: already open")
        self.fault = None
        try:
            self._open()
        except Exception as exc:
            self._release_after_failure()
            if isinstance(exc, DaqStartupError):
                raise
            raise DaqStartupError(f"{self.name}: start-up failed: {exc}") from exc
        except BaseException:
            self._release_after_failure()
            raise
        self.is_open = True
        self.commanded_current_a = 0.0
        return self

    def read(self, out: np.ndarray | None = None) -> np.ndarray:
        """Sample all inputs; fill `volts` and `measured` (or `out`, e.g. a sample view)."""
        if not self.is_open or self.fault is not None:
            self._refuse("read")
        try:
            self._read_volts(self.volts)
        except BaseException as exc:
            self._fail(exc, "read")
        si = self.measured if out is None else out
        np.subtract(self.volts, self._offset_v, out=si)
        np.divide(si, self._v_per_si, out=si)
        return si

    def write(self, current_a: float) -> float:
        """Command a motor current [A], saturated at the configured limit; return the command."""
        if not self.is_open or self.fault is not None:
            self._refuse("write")
        limit = self._max_current_a
        if not -limit <= current_a <= limit:
            if current_a != current_a:
                self._fail(ValueError("the commanded current is NaN"), "write")
            current_a = limit if current_a > 0.0 else -limit
        try:
            self.commanded_current_a = self._write_current(current_a)
        except BaseException as exc:
            self._fail(exc, "write")
        return self.commanded_current_a

    def safe(self) -> None:
        """Drive the outputs to the safe state (zero current) now."""
        if not self.is_open:
            return
        try:
            self._zero_outputs()
        except BaseException as exc:
            self._fail(exc, "zeroing the outputs")
        self.commanded_current_a = 0.0

    def close(self) -> None:
        """Zero the outputs and release the device; safe to call more than once."""
        if not self.is_open:
            return
        try:
            self._zero_outputs()
            self.commanded_current_a = 0.0
        except Exception as exc:
            self.commanded_current_a = float("nan")
            raise DaqIOError(
                f"{self.name}: zeroing the outputs at close failed ({exc}): the motor may"
                " still be driven, cut the amplifier power"
            ) from exc
        finally:
            self.is_open = False
            self._release()

    def describe_outputs(self) -> str:
        """What the outputs command now, for a log line (not the hot path)."""
        return f"{self.name}: commanded current {self.commanded_current_a:g} A"

    def __enter__(self) -> Self:
        return self if self.is_open else self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- what a backend implements -------------------------------------------------------

    @abstractmethod
    def _open(self) -> None:
        """Acquire, zero the outputs, self-check. On failure raise; `_zero_outputs` (which
        must not touch a device not yet identified) and `_release` follow."""

    @abstractmethod
    def _read_volts(self, volts: np.ndarray) -> None:
        """Fill `volts` (signal order) with the sensor voltages."""

    @abstractmethod
    def _write_current(self, current_a: float) -> float:
        """Command a current within the limit; return the current actually commanded."""

    @abstractmethod
    def _zero_outputs(self) -> None:
        """Command zero current."""

    @abstractmethod
    def _release(self) -> None:
        """Release the device (outputs already zeroed where possible). Must not raise."""

    # -- failure handling ----------------------------------------------------------------

    def _refuse(self, action: str) -> NoReturn:
        if self.fault is not None:
            raise DaqError(
                f"{self.name}: cannot {action}: the DAQ failed earlier ({self.fault});"
                " close and reopen it"
            )
        raise DaqError(f"{self.name}: cannot {action}: the DAQ is not open")

    def _fail(self, exc: BaseException, action: str) -> NoReturn:
        """Record the fault, try the safe state, raise a DaqIOError saying which it reached."""
        try:
            self._zero_outputs()
        except BaseException as zero_exc:
            self.commanded_current_a = float("nan")
            error = DaqIOError(
                f"{self.name}: {action} failed ({exc}) and zeroing the outputs failed too"
                f" ({zero_exc}): the motor may still be driven, cut the amplifier power"
            )
        else:
            self.commanded_current_a = 0.0
            if isinstance(exc, DaqIOError):
                error = exc
            else:
                error = DaqIOError(f"{self.name}: {action} failed ({exc}); outputs zeroed")
        self.fault = error
        if error is exc:
            raise error
        if not isinstance(exc, Exception):
            raise exc  # KeyboardInterrupt, SystemExit: outputs handled, keep the kind
        raise error from exc

    def _release_after_failure(self) -> None:
        """Start-up failed: zero what may have been driven, then release everything."""
        try:
            with contextlib.suppress(Exception):  # the start-up error is the one to report
                self._zero_outputs()
        finally:
            self._release()
