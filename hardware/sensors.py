"""Sensor channels: calibration between SI values and volts, and the 12-bit A/D.

The four analogue channels, in this order everywhere in flexlab:
pot (shaft angle), tachometer (speed), base strain gauge, second strain gauge.
The strain models G_2 and G_3 already produce volts; their calibration is a gain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

CHANNELS = ("angle", "speed", "base_strain", "second_strain")
ANGLE, SPEED, BASE_STRAIN, SECOND_STRAIN = range(4)

ADC_BITS = 12
ADC_RANGE_V = 10.0
"""Bipolar input range of the DAS-1600 at gain code 0: +-10 V."""
ADC_LSB_V = 2.0 * ADC_RANGE_V / 2**ADC_BITS
"""One A/D count: 20 V / 4096 = 4.88 mV."""


@dataclass(frozen=True)
class SensorCalibration:
    """Volts per SI unit and offset of each channel: volts = gain * value + offset."""

    angle_v_per_rad: float = 2.0
    speed_v_per_rad_s: float = 1.0
    base_strain_v_per_v: float = 1.0
    second_strain_v_per_v: float = 1.0
    angle_offset_v: float = 0.0
    speed_offset_v: float = 0.0
    base_strain_offset_v: float = 0.0
    second_strain_offset_v: float = 0.0

    def __post_init__(self) -> None:
        for name, value in zip(CHANNELS, self.gains, strict=True):
            if not np.isfinite(value) or value == 0.0:
                raise ValueError(f"calibration gain of {name} must be finite and non-zero")
        for name, value in zip(CHANNELS, self.offsets, strict=True):
            if not np.isfinite(value):
                raise ValueError(f"calibration offset of {name} must be finite")

    @property
    def gains(self) -> np.ndarray:
        return np.array(
            [
                self.angle_v_per_rad,
                self.speed_v_per_rad_s,
                self.base_strain_v_per_v,
                self.second_strain_v_per_v,
            ]
        )

    @property
    def offsets(self) -> np.ndarray:
        return np.array(
            [
                self.angle_offset_v,
                self.speed_offset_v,
                self.base_strain_offset_v,
                self.second_strain_offset_v,
            ]
        )

    def to_volts(self, si: np.ndarray) -> np.ndarray:
        """SI values (last axis = channels) to volts."""
        return si * self.gains + self.offsets

    def to_si(self, volts: np.ndarray) -> np.ndarray:
        """Volts (last axis = channels) to SI values."""
        return (volts - self.offsets) / self.gains


@numba.vectorize(["int64(float64)"], cache=True)
def adc_code(volts):
    """12-bit offset-binary code of a bipolar +-10 V input (2048 = 0 V), saturating."""
    code = np.floor(volts / ADC_LSB_V + 0.5) + 2 ** (ADC_BITS - 1)
    return np.int64(min(max(code, 0.0), 2**ADC_BITS - 1.0))


@numba.vectorize(["float64(int64)"], cache=True)
def code_volts(code):
    """Volts that an offset-binary A/D code stands for."""
    return (code - 2 ** (ADC_BITS - 1)) * ADC_LSB_V
