"""Register-level driver of the Keithley MetraByte DAS-1601/1602 (the thesis rig's card).

Register map (offsets from the base address; see ARCHITECTURE.md "DAS-1600 facts"):
A/D data +0/+1 (left-justified offset binary, channel in the low nibble of +0; a write to
+0 starts a conversion), mux scan +2, digital I/O and board ID +3, D/A 0 +4/+5, D/A 1
+6/+7 (low byte then high byte, latched on the high byte), status +8, control +9, pacer
+0xA, gain +0xB; DAS-1600 mode enable +0x406, conversion disable +0x404, burst +0x405.

The motor command follows the thesis rig (Sec 2.1): current magnitude as a voltage on one
D/A channel, direction as a logic level on the other (or on a digital-output bit).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from hardware.daq.base import Daq
from hardware.daq.config import DaqConfig
from hardware.daq.errors import (
    BoardConfigurationError,
    BoardNotFoundError,
    ConversionTimeoutError,
    DaqIOError,
    SelfCheckError,
)
from hardware.daq.portio import DevPort, PortIO
from hardware.sensors import ADC_BITS, ADC_LSB_V, ADC_RANGE_V, CHANNELS

AI_LOW = 0x0
TRIGGER = 0x0
AI_HIGH = 0x1
MUX = 0x2
DIO = 0x3
DAC_LOW = (0x4, 0x6)
DAC_HIGH = (0x5, 0x7)
STATUS = 0x8
CONTROL = 0x9
PACER = 0xA
GAIN = 0xB
CONVERSION_DISABLE = 0x404
BURST = 0x405
DAS1600_ENABLE = 0x406

STATUS_BUSY = 0x80
STATUS_UNIPOLAR = 0x40
STATUS_SIXTEEN_SINGLE_ENDED = 0x20
BOARD_ID_MASK = 0xF0
BOARD_ID = 0xC0
"""Bits 7-4 of +3 on a DAS-1601/1602."""
DAS1600_MODE = 0x40
"""Written to +0x406 at attach: DAS-1600 (not DAS-16 compatible) mode."""

CODE_COUNT = 2**ADC_BITS
CODE_MAX = CODE_COUNT - 1
BIPOLAR_ZERO_CODE = CODE_COUNT // 2


def ai_code(high: int, low: int) -> int:
    """12-bit A/D code from the two data bytes: ((hi << 8) | lo) >> 4."""
    return ((high << 8) | low) >> 4


def ai_volts_per_code(range_v: float) -> float:
    """One A/D count in volts at a bipolar full-scale range."""
    return ADC_LSB_V * range_v / ADC_RANGE_V


def dac_code(volts: float, dac_range_v: tuple[float, float]) -> int:
    """Nearest 12-bit D/A code for a voltage in the jumpered range, saturating."""
    low_v, high_v = dac_range_v
    code = int((volts - low_v) * CODE_COUNT / (high_v - low_v) + 0.5)
    return min(max(code, 0), CODE_MAX)


def dac_volts(code: int, dac_range_v: tuple[float, float]) -> float:
    """Output voltage of a D/A code."""
    low_v, high_v = dac_range_v
    return low_v + code * (high_v - low_v) / CODE_COUNT


class Das1600Daq(Daq):
    """The DAS-1600 driver over a `PortIO` (default: /dev/port opened at `open()`).

    `clock` (monotonic seconds) times the busy poll of a conversion; nothing sleeps.
    A `port` passed in (e.g. an emulated card) is used as is and not closed.
    """

    name = "das1600"

    def __init__(
        self,
        config: DaqConfig,
        port: PortIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(config)
        card = config.das1600
        motor = config.motor
        self.base_address = card.base_address
        self._given_port = port
        self._port: PortIO | None = None
        self._board_verified = False
        self._clock = clock
        self._timeout_s = card.conversion_timeout_s
        self._channels = card.channels.channels
        self._gain_codes = card.gain_codes
        self._volts_per_code = tuple(ai_volts_per_code(r) for r in card.input_ranges_v)
        self._dac_range_v = card.dac_range_v
        self._dac_lsb_v = (card.dac_range_v[1] - card.dac_range_v[0]) / CODE_COUNT
        self._zero_dac_code = dac_code(0.0, card.dac_range_v)
        self._amps_per_volt = motor.amps_per_volt
        self._magnitude_dac = motor.magnitude_dac
        self._direction_on_dac = motor.direction == "dac"
        self._direction_dac = motor.direction_dac
        self._direction_mask = 1 << motor.direction_bit
        self._high_dac_code = dac_code(motor.logic_high_v, card.dac_range_v)
        self._positive_is_high = motor.positive_is_high
        self.do_shadow = 0
        """The digital-output latch as last written (the register is write-only)."""

    # -- start-up ------------------------------------------------------------------------

    def _open(self) -> None:
        card = self.config.das1600
        self._port = self._given_port or DevPort.open(card.port_path, card.lockdown_path)
        self._check_board_id()
        self._board_verified = True
        self._attach()
        self._check_jumpers()
        for index, name in enumerate(CHANNELS):
            try:
                self._convert(index)
            except DaqIOError as exc:
                raise SelfCheckError(
                    f"self-check failed on the {name} input (A/D channel"
                    f" {self._channels[index]}): {exc}"
                ) from exc

    def _check_board_id(self) -> None:
        raw = self._port.inb(self.base_address + DIO)
        if raw & BOARD_ID_MASK == BOARD_ID:
            return
        where = f"base address 0x{self.base_address:X}"
        if raw == 0xFF:
            seen = "nothing answers there (the port reads 0xFF)"
        else:
            seen = f"its ID bits read 0x{raw & BOARD_ID_MASK:02X}, not a DAS-1601/1602"
        raise BoardNotFoundError(
            f"no DAS-1601/1602 at {where}: expected board ID 0x{BOARD_ID:02X} in bits 7-4 of"
            f" port 0x{self.base_address + DIO:X}, but {seen}. Check the card's address"
            " switches against das1600.base_address"
        )

    def _attach(self) -> None:
        """Select DAS-1600 mode and software-triggered conversions; zero the outputs."""
        port, base = self._port, self.base_address
        port.outb(base + DAS1600_ENABLE, DAS1600_MODE)
        port.outb(base + CONVERSION_DISABLE, 0)
        port.outb(base + BURST, 0)
        port.outb(base + CONTROL, 0)
        port.outb(base + PACER, 0)
        port.outb(base + STATUS, 0)
        self.do_shadow = 0
        port.outb(base + DIO, self.do_shadow)
        self._zero_outputs()

    def _check_jumpers(self) -> None:
        status = self._port.inb(self.base_address + STATUS)
        if status & STATUS_UNIPOLAR:
            raise BoardConfigurationError(
                "the DAS-1600 is jumpered for unipolar inputs; flexlab's sensors are bipolar:"
                " set the card's A/D polarity jumper to bipolar"
            )
        if not status & STATUS_SIXTEEN_SINGLE_ENDED:
            wide = [
                f"{name}={channel}"
                for name, channel in zip(CHANNELS, self._channels, strict=True)
                if channel > 7
            ]
            if wide:
                raise BoardConfigurationError(
                    "the DAS-1600 is jumpered for 8 differential inputs (channels 0-7) but"
                    f" das1600.channels uses {', '.join(wide)}"
                )

    # -- hot path ------------------------------------------------------------------------

    def _convert(self, index: int) -> int:
        """One software-triggered conversion of signal `index`; the 12-bit code."""
        port, base = self._port, self.base_address
        channel = self._channels[index]
        port.outb(base + MUX, channel | channel << 4)
        port.outb(base + GAIN, self._gain_codes[index])
        port.outb(base + TRIGGER, 0)
        if port.inb(base + STATUS) & STATUS_BUSY:
            self._wait_for_conversion(channel)
        high = port.inb(base + AI_HIGH)
        low = port.inb(base + AI_LOW)
        if low & 0x0F != channel:
            raise DaqIOError(
                f"the A/D converted channel {low & 0x0F} when channel {channel} was selected"
            )
        return ai_code(high, low)

    def _wait_for_conversion(self, channel: int) -> None:
        port, status = self._port, self.base_address + STATUS
        deadline = self._clock() + self._timeout_s
        while port.inb(status) & STATUS_BUSY:
            if self._clock() > deadline:
                if not port.inb(status) & STATUS_BUSY:
                    return
                raise ConversionTimeoutError(
                    f"A/D conversion of channel {channel} did not finish within"
                    f" {self._timeout_s * 1e3:g} ms (busy bit of port 0x{status:X} stuck)"
                )

    def _read_volts(self, volts: np.ndarray) -> None:
        for index in range(len(CHANNELS)):
            volts[index] = (self._convert(index) - BIPOLAR_ZERO_CODE) * self._volts_per_code[index]

    def _write_dac(self, dac: int, code: int) -> None:
        """Low byte (bits 7-4 = code bits 3-0) then high byte (code bits 11-4), which latches."""
        port, base = self._port, self.base_address
        port.outb(base + DAC_LOW[dac], (code & 0xF) << 4)
        port.outb(base + DAC_HIGH[dac], code >> 4)

    def _write_direction(self, high: bool) -> None:
        if self._direction_on_dac:
            code = self._high_dac_code if high else self._zero_dac_code
            self._write_dac(self._direction_dac, code)
            return
        if high:
            self.do_shadow |= self._direction_mask
        else:
            self.do_shadow &= ~self._direction_mask
        self._port.outb(self.base_address + DIO, self.do_shadow)

    def _write_current(self, current_a: float) -> float:
        """Direction first, then magnitude: a new magnitude never runs the wrong way."""
        steps = int(abs(current_a) / (self._amps_per_volt * self._dac_lsb_v) + 0.5)
        code = min(self._zero_dac_code + steps, CODE_MAX)
        if code == self._zero_dac_code:
            current_a = 0.0
        self._write_direction(current_a != 0.0 and (current_a > 0.0) == self._positive_is_high)
        self._write_dac(self._magnitude_dac, code)
        applied_a = (code - self._zero_dac_code) * self._dac_lsb_v * self._amps_per_volt
        return applied_a if current_a >= 0.0 else -applied_a

    def _zero_outputs(self) -> None:
        """Magnitude to 0 V first, then the other D/A to 0 V and the direction low."""
        if not self._board_verified:
            return
        other = 1 - self._magnitude_dac
        self._write_dac(self._magnitude_dac, self._zero_dac_code)
        self._write_dac(other, self._zero_dac_code)
        if not self._direction_on_dac:
            self._write_direction(False)

    def _release(self) -> None:
        port, self._port = self._port, None
        self._board_verified = False
        if port is not None and port is not self._given_port:
            port.close()
