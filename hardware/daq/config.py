"""Configuration of the DAQ boundary: frozen dataclasses validated at construction.

Nothing about the rig's wiring or calibration is a code constant: sensor volts <-> SI
(`SensorCalibration`), motor amps <-> output volts and direction (`MotorOutput`), and the
card's address, channel map, gains and jumpers (`Das1600Config`) all come from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hardware.params import GEAR_MODELS, MOTOR_CURRENT_LIMIT_A, PayloadModel
from hardware.sensors import CHANNELS, SensorCalibration

if TYPE_CHECKING:
    from hardware.plant import PlantOptions

DEV_PORT = "/dev/port"
LOCKDOWN_PATH = "/sys/kernel/security/lockdown"

GAIN_RANGES_V = {
    "1601": (10.0, 1.0, 0.1, 0.01),
    "1602": (10.0, 5.0, 2.5, 1.25),
}
"""Bipolar full-scale input [V] of each A/D gain code (register +0xB), per model."""

DAC_RANGES_V = ((0.0, 5.0), (0.0, 10.0), (-5.0, 5.0), (-10.0, 10.0))
"""Output ranges the DAS-1600's D/A jumpers can select."""

MAX_START_DEG = 270.0
"""The farthest a simulated arm may start from 0 (inside the pot's ±286 deg at its default
2 V/rad on the ±10 V input)."""

ISA_IO_FIRST, ISA_IO_LAST = 0x100, 0x3F0
"""Base addresses an add-in ISA card can decode (16-byte aligned, above the motherboard's)."""


def _check_choice(name: str, value: object, choices: tuple) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


def _check_int(name: str, value: object, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in {low}..{high}, got {value!r}")


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class MotorOutput:
    """How a motor current [A] becomes the amplifier's two command signals (thesis Sec 2.1).

    The magnitude is a voltage, `|i| / amps_per_volt`, on D/A channel `magnitude_dac`.
    The direction is a logic level: on D/A channel `direction_dac` (0 V low,
    `logic_high_v` high) when `direction == "dac"`, or on digital-output bit
    `direction_bit` when `direction == "digital"`. `positive_is_high` says which level
    means positive current. The safe state is zero magnitude with the direction low.
    """

    amps_per_volt: float = 0.5
    max_current_a: float = MOTOR_CURRENT_LIMIT_A
    magnitude_dac: int = 0
    direction: str = "dac"
    direction_dac: int = 1
    direction_bit: int = 0
    logic_high_v: float = 5.0
    positive_is_high: bool = True

    def __post_init__(self) -> None:
        _check_positive("motor.amps_per_volt", self.amps_per_volt)
        _check_positive("motor.max_current_a", self.max_current_a)
        _check_int("motor.magnitude_dac", self.magnitude_dac, 0, 1)
        _check_choice("motor.direction", self.direction, ("dac", "digital"))
        _check_int("motor.direction_dac", self.direction_dac, 0, 1)
        _check_int("motor.direction_bit", self.direction_bit, 0, 3)
        _check_positive("motor.logic_high_v", self.logic_high_v)
        if self.direction == "dac" and self.direction_dac == self.magnitude_dac:
            raise ValueError(
                f"motor.direction_dac and motor.magnitude_dac are both D/A {self.magnitude_dac}:"
                " magnitude and direction need two different channels"
            )

    @property
    def max_magnitude_v(self) -> float:
        """Magnitude voltage at the current limit."""
        return self.max_current_a / self.amps_per_volt


@dataclass(frozen=True)
class ChannelMap:
    """The A/D input channel each sensor is wired to."""

    angle: int = 0
    speed: int = 1
    base_strain: int = 2
    second_strain: int = 3

    def __post_init__(self) -> None:
        for name, channel in zip(CHANNELS, self.channels, strict=True):
            _check_int(f"channels.{name}", channel, 0, 15)
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"channels must be four different A/D inputs, got {self.channels}")

    @property
    def channels(self) -> tuple[int, int, int, int]:
        """Input channels in flexlab's signal order (angle, speed, base, second strain)."""
        return (self.angle, self.speed, self.base_strain, self.second_strain)


@dataclass(frozen=True)
class Das1600Config:
    """The DAS-1601/1602 card: address, model, wiring, gains, jumpers, timeout, device paths.

    `gain_codes` are in signal order; `dac_range_v` is the D/A jumper setting (both
    channels); `conversion_timeout_s` bounds the busy poll of one A/D conversion.
    """

    base_address: int = 0x300
    model: str = "1602"
    channels: ChannelMap = field(default_factory=ChannelMap)
    gain_codes: tuple[int, int, int, int] = (0, 0, 0, 0)
    dac_range_v: tuple[float, float] = (0.0, 10.0)
    conversion_timeout_s: float = 0.001
    port_path: str = DEV_PORT
    lockdown_path: str = LOCKDOWN_PATH

    def __post_init__(self) -> None:
        base = self.base_address
        if (
            isinstance(base, bool)
            or not isinstance(base, int)
            or not ISA_IO_FIRST <= base <= ISA_IO_LAST
            or base % 0x10
        ):
            shown = f"0x{base:X}" if isinstance(base, int) else repr(base)
            raise ValueError(
                f"das1600.base_address {shown} is not a DAS-1600 base address: it must be a"
                f" multiple of 0x10 from 0x{ISA_IO_FIRST:X} to 0x{ISA_IO_LAST:X} (as set by the"
                " card's address switches; factory default 0x300)"
            )
        _check_choice("das1600.model", self.model, tuple(GAIN_RANGES_V))
        if not isinstance(self.channels, ChannelMap):
            raise ValueError(f"das1600.channels must be a ChannelMap, got {self.channels!r}")
        if len(self.gain_codes) != len(CHANNELS):
            raise ValueError(f"das1600.gain_codes needs one code per signal {CHANNELS}")
        for name, code in zip(CHANNELS, self.gain_codes, strict=True):
            _check_int(f"das1600.gain_codes[{name}]", code, 0, 3)
        _check_choice("das1600.dac_range_v", tuple(self.dac_range_v), DAC_RANGES_V)
        _check_positive("das1600.conversion_timeout_s", self.conversion_timeout_s)

    @property
    def input_ranges_v(self) -> tuple[float, float, float, float]:
        """Bipolar full-scale input [V] of each signal at its gain code."""
        table = GAIN_RANGES_V[self.model]
        return tuple(table[code] for code in self.gain_codes)


@dataclass(frozen=True)
class SimConfig:
    """The simulated plant behind `sim` and `das1600-emulated`.

    `plant_options` defaults to the plant's own defaults with the DAQ's sensor calibration
    and `gear_model` (`hardware.daq.sim.sim_plant_options`); given, it is used as it is.
    `model` (e.g. an identified one) replaces the thesis model of `payload_g` as the
    plant's linear part; `payload_g` then still names the payload.
    """

    payload_g: int = 0
    seed: int = 0
    plant_options: PlantOptions | None = None
    model: PayloadModel | None = None
    gear_model: str = GEAR_MODELS[0]
    """The plant's gear model (`PlantOptions.gear_model`) when `plant_options` is not given."""
    start_deg: float = 0.0
    """Where the arm rests when the plant is built (beyond the soft limits too: a rehearsal
    of the recovery after the arm was pushed or coasted out)."""

    def __post_init__(self) -> None:
        if not (
            isinstance(self.start_deg, int | float)
            and not isinstance(self.start_deg, bool)
            and abs(self.start_deg) <= MAX_START_DEG
        ):
            raise ValueError(
                f"sim.start_deg must be a number within ±{MAX_START_DEG:g} deg,"
                f" got {self.start_deg!r}"
            )
        if self.gear_model not in GEAR_MODELS:
            raise ValueError(
                f"sim.gear_model must be one of {', '.join(GEAR_MODELS)}, got {self.gear_model!r}"
            )
        if self.model is not None and not isinstance(self.model, PayloadModel):
            raise ValueError(f"sim.model must be a PayloadModel, got {self.model!r}")


@dataclass(frozen=True)
class DaqConfig:
    """Everything a DAQ backend needs; one object for every backend."""

    calibration: SensorCalibration = field(default_factory=SensorCalibration)
    motor: MotorOutput = field(default_factory=MotorOutput)
    das1600: Das1600Config = field(default_factory=Das1600Config)
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        low_v, high_v = self.das1600.dac_range_v
        if self.motor.max_magnitude_v > high_v:
            raise ValueError(
                f"motor.max_current_a {self.motor.max_current_a} A needs"
                f" {self.motor.max_magnitude_v:g} V at motor.amps_per_volt"
                f" {self.motor.amps_per_volt}, beyond the D/A range das1600.dac_range_v"
                f" {low_v:g}..{high_v:g} V"
            )
        if self.motor.direction == "dac" and self.motor.logic_high_v > high_v:
            raise ValueError(
                f"motor.logic_high_v {self.motor.logic_high_v} V is beyond the D/A range"
                f" das1600.dac_range_v {low_v:g}..{high_v:g} V"
            )
