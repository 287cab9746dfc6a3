"""An emulated DAS-1601/1602 behind the port-I/O boundary, wired to the plant simulator.

`EmulatedDas1600` is the card: a register bank with the real card's semantics, decoding
only its own ports (anything else reads 0xFF, like an empty ISA bus). `EmulatedRig` is the
bench: sensors wired to A/D inputs, the amplifier reading the D/A and digital outputs.
`EmulatedDas1600Daq` is the real driver on that card: one `write` = one plant period.

Faults are behaviours of the card, for the safety tests: `stall_conversions` (the busy
bit never clears), `board_id` (a different card), `fail_io` (port accesses fail with the
OSError the kernel would raise) — the model `InjectedFaults` shares with the simulator —
and `stick_channel` (an input stuck: the A/D returns the code it last converted on it).
A running worker's card gets one by the worker's `InjectFault` command (`faults`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from hardware.daq import das1600 as reg
from hardware.daq.config import GAIN_RANGES_V, DaqConfig
from hardware.daq.das1600 import Das1600Daq
from hardware.daq.faults import InjectedFaults
from hardware.sensors import ADC_LSB_V, ADC_RANGE_V

if TYPE_CHECKING:
    from hardware.plant import Plant

CARD_PORTS = 0x10
EXTENDED_FIRST, EXTENDED_LAST = 0x400, 0x407
FLOATING_BUS = 0xFF


class EmulatedDas1600(InjectedFaults):
    """Register bank of a DAS-1601/1602 at `base_address`; implements `PortIO`.

    Pin voltages are `input_volts[channel]`. A conversion samples the selected channel
    at the trigger write and keeps the busy bit set for `busy_status_reads` reads of the
    status register; the data registers change when it clears. `port_log` (if `record`)
    lists every access as ("in" | "out", port, value).
    """

    def __init__(
        self,
        base_address: int = 0x300,
        model: str = "1602",
        board_id: int = reg.BOARD_ID,
        dac_range_v: tuple[float, float] = (0.0, 10.0),
        sixteen_single_ended: bool = False,
        unipolar: bool = False,
        busy_status_reads: int = 1,
        record: bool = False,
    ) -> None:
        self.base_address = base_address
        self.board_id = board_id
        self.dac_range_v = dac_range_v
        self.sixteen_single_ended = sixteen_single_ended
        self.unipolar = unipolar
        self.busy_status_reads = busy_status_reads
        self._pga_gains = tuple(ADC_RANGE_V / r for r in GAIN_RANGES_V[model])
        self.input_volts = np.zeros(16)
        self.dac_codes = [0, 0]
        self._dac_low = [0, 0]
        self.do_latch = 0
        self.di_bits = 0
        self.mux_first = self.mux_last = self.mux_channel = 0
        self.gain_code = 0
        self.control = 0
        self.pacer = 0
        self.das1600_mode = False
        self.conversions_disabled = False
        self.burst = 0
        self.conversions = 0
        self._busy_reads_left = 0
        self._pending = (0, 0)
        self._data_low = self._data_high = 0
        self._last_codes = [reg.BIPOLAR_ZERO_CODE] * 16
        self._stuck = [False] * 16
        self.port_log: list[tuple[str, int, int]] | None = [] if record else None

    # -- what the outputs drive ----------------------------------------------------------

    def stick_channel(self, channel: int) -> None:
        """A/D input `channel` sticks: every later conversion on it returns the code last
        converted on it (mid-scale if none was), whatever its pin reads."""
        if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel <= 15:
            raise ValueError(f"channel must be an A/D input 0..15, got {channel!r}")
        self._stuck[channel] = True

    def dac_volts(self, dac: int) -> float:
        """Voltage on a D/A output pin now."""
        return reg.dac_volts(self.dac_codes[dac], self.dac_range_v)

    # -- PortIO --------------------------------------------------------------------------

    def inb(self, port: int) -> int:
        self._access(port)
        value = self._read(port - self.base_address)
        if self.port_log is not None:
            self.port_log.append(("in", port, value))
        return value

    def outb(self, port: int, value: int) -> None:
        if not 0 <= value <= 0xFF:
            raise ValueError(f"byte must be in range(0, 256), got {value}")
        self._access(port)
        if self.port_log is not None:
            self.port_log.append(("out", port, value))
        self._write(port - self.base_address, value)

    def _read(self, offset: int) -> int:
        if offset == reg.AI_LOW:
            return self._data_low
        if offset == reg.AI_HIGH:
            return self._data_high
        if offset == reg.MUX:
            return self.mux_first | self.mux_last << 4
        if offset == reg.DIO:
            return (self.board_id & reg.BOARD_ID_MASK) | (self.di_bits & 0x0F)
        if offset == reg.STATUS:
            return self._status()
        if 0xC <= offset < CARD_PORTS:
            return 0
        return FLOATING_BUS

    def _write(self, offset: int, value: int) -> None:
        if offset == reg.TRIGGER:
            self._trigger()
        elif offset == reg.MUX:
            self.mux_first, self.mux_last = value & 0x0F, value >> 4
            self.mux_channel = self.mux_first
        elif offset == reg.DIO:
            self.do_latch = value & 0x0F
        elif offset in reg.DAC_LOW:
            self._dac_low[reg.DAC_LOW.index(offset)] = value
        elif offset in reg.DAC_HIGH:
            dac = reg.DAC_HIGH.index(offset)
            self.dac_codes[dac] = value << 4 | self._dac_low[dac] >> 4
        elif offset == reg.CONTROL:
            self.control = value
        elif offset == reg.PACER:
            self.pacer = value
        elif offset == reg.GAIN:
            self.gain_code = value & 0x03
        elif offset == reg.CONVERSION_DISABLE:
            self.conversions_disabled = bool(value & 0x40)
        elif offset == reg.BURST:
            self.burst = value
        elif offset == reg.DAS1600_ENABLE:
            self.das1600_mode = bool(value & reg.DAS1600_MODE)

    def _trigger(self) -> None:
        if self.conversions_disabled:
            return
        if self.stall_conversions:
            self._busy_reads_left = -1
            return
        channel = self.mux_channel
        volts = self.input_volts[channel] * self._pga_gains[self.gain_code]
        code = math.floor(volts / ADC_LSB_V + 0.5) + reg.BIPOLAR_ZERO_CODE
        code = min(max(code, 0), reg.CODE_MAX)
        if self._stuck[channel]:
            code = self._last_codes[channel]
        else:
            self._last_codes[channel] = code
        self._pending = ((code & 0x0F) << 4 | channel, code >> 4)
        self.conversions += 1
        width = 0x0F if self.sixteen_single_ended else 0x07
        self.mux_channel = self.mux_first if channel == self.mux_last else (channel + 1) & width
        self._busy_reads_left = self.busy_status_reads
        if self._busy_reads_left == 0:
            self._data_low, self._data_high = self._pending

    def _status(self) -> int:
        busy = self._busy_reads_left != 0
        if self._busy_reads_left > 0:
            self._busy_reads_left -= 1
            if self._busy_reads_left == 0:
                self._data_low, self._data_high = self._pending
        return (
            (reg.STATUS_BUSY if busy else 0)
            | (reg.STATUS_UNIPOLAR if self.unipolar else 0)
            | (reg.STATUS_SIXTEEN_SINGLE_ENDED if self.sixteen_single_ended else 0)
            | self.mux_channel
        )


class EmulatedRig:
    """The bench around an emulated card, wired as `config` describes the real rig.

    Sensor signals reach the A/D inputs of `config.das1600.channels` as the plant's
    analogue voltages (noise on, before any A/D: the card quantises them at its gain).
    The amplifier drives `|magnitude volts| * amps_per_volt` in the direction its logic
    input says (threshold: half of `logic_high_v`). `advance()` is one plant period.
    """

    def __init__(self, card: EmulatedDas1600, plant: Plant, config: DaqConfig) -> None:
        self.card = card
        self.plant = plant
        motor = config.motor
        self._input_channels = np.array(config.das1600.channels.channels)
        self._amps_per_volt = motor.amps_per_volt
        self._magnitude_dac = motor.magnitude_dac
        self._direction_on_dac = motor.direction == "dac"
        self._direction_dac = motor.direction_dac
        self._direction_mask = 1 << motor.direction_bit
        self._logic_threshold_v = motor.logic_high_v / 2.0
        self._positive_is_high = motor.positive_is_high
        self.refresh_inputs()

    def amplifier_current_a(self) -> float:
        """The motor current the amplifier drives for the card's outputs now."""
        magnitude_a = max(self.card.dac_volts(self._magnitude_dac), 0.0) * self._amps_per_volt
        if self._direction_on_dac:
            high = self.card.dac_volts(self._direction_dac) > self._logic_threshold_v
        else:
            high = bool(self.card.do_latch & self._direction_mask)
        return magnitude_a if high == self._positive_is_high else -magnitude_a

    def refresh_inputs(self) -> None:
        """Put the plant's sensor voltages on the card's input pins."""
        self.card.input_volts[self._input_channels] = self.plant.analog_volts

    def advance(self) -> None:
        """One plant period under the current the outputs command, then new inputs."""
        self.plant.step(self.amplifier_current_a())
        self.refresh_inputs()


class EmulatedDas1600Daq(Das1600Daq):
    """The DAS-1600 driver on an emulated card: backend `das1600-emulated`.

    Every `write` ends the cycle: the rig advances the plant one period with the current
    the card's outputs now command (the driver's D/A quantisation included).
    """

    name = "das1600-emulated"

    def __init__(
        self,
        config: DaqConfig,
        rig: EmulatedRig,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(config, port=rig.card, clock=clock)
        self.rig = rig

    def _write_current(self, current_a: float) -> float:
        commanded_a = super()._write_current(current_a)
        self.rig.advance()
        return commanded_a

    @property
    def faults(self) -> EmulatedDas1600:
        """The card's injectable faults (`InjectFault` of a running worker calls them)."""
        return self.rig.card

    def describe_outputs(self) -> str:
        card = self.rig.card
        return f"{super().describe_outputs()}, D/A codes {card.dac_codes}, DO 0x{card.do_latch:X}"
