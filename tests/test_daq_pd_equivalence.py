"""A closed-loop PD run through the DAS-1600 driver and the emulated card matches the direct
simulator run: exactly when the direct run quantises the current as the D/A does, and
within the quantisation when it does not."""

import numpy as np
import pytest

from backend.app.settings import Settings
from backend.control.base import ANGLE, REFERENCE, new_sample
from backend.control.pd import PD, PDGains
from hardware.daq import (
    DaqConfig,
    Das1600Config,
    EmulatedDas1600,
    EmulatedDas1600Daq,
    EmulatedRig,
    MotorOutput,
)
from hardware.plant import Plant, PlantOptions
from hardware.sensors import ADC_LSB_V

TICKS = 1000
STEP_RAD = np.radians(100.0)
SEED = 7
OPTIONS = PlantOptions()


def current_quantiser(config: DaqConfig):
    """The D/A's view of a current: sign, then |i| / amps_per_volt to the nearest code."""
    low_v, high_v = config.das1600.dac_range_v
    lsb_a = (high_v - low_v) / 4096 * config.motor.amps_per_volt
    steps_max = 4095 - round(-low_v / (high_v - low_v) * 4096)

    def quantise(current_a: float) -> float:
        return np.sign(current_a) * min(int(abs(current_a) / lsb_a + 0.5), steps_max) * lsb_a

    return quantise


def direct_run(quantise=None) -> tuple[np.ndarray, np.ndarray]:
    plant = Plant(0, options=OPTIONS, seed=SEED)
    pd = PD(PDGains(kp=2.9, kd=1.4))
    sample = new_sample()
    sample[REFERENCE] = STEP_RAD
    measured, currents = np.zeros((TICKS, 4)), np.zeros(TICKS)
    for k in range(TICKS):
        sample[ANGLE:] = plant.measured
        measured[k] = plant.measured
        u = pd.step(sample)
        plant.step(quantise(u) if quantise else u)
        currents[k] = plant.applied_current
    return measured, currents


def driver_run(config: DaqConfig) -> tuple[np.ndarray, np.ndarray]:
    card = config.das1600
    emulated = EmulatedDas1600(card.base_address, card.model, dac_range_v=card.dac_range_v)
    rig = EmulatedRig(emulated, Plant(0, options=OPTIONS, seed=SEED), config)
    pd = PD(PDGains(kp=2.9, kd=1.4))
    sample = new_sample()
    sample[REFERENCE] = STEP_RAD
    measured, currents = np.zeros((TICKS, 4)), np.zeros(TICKS)
    with EmulatedDas1600Daq(config, rig) as daq:
        for k in range(TICKS):
            daq.read(out=sample[ANGLE:])
            measured[k] = sample[ANGLE:]
            daq.write(pd.step(sample))
            currents[k] = rig.plant.applied_current
    return measured, currents


CONFIGS = {
    "dac1-direction": DaqConfig(),
    "do-bit-direction-bipolar-dac": DaqConfig(
        motor=MotorOutput(direction="digital", direction_bit=1, positive_is_high=False),
        das1600=Das1600Config(dac_range_v=(-10.0, 10.0), base_address=0x280),
    ),
    "rewired-by-the-settings": Settings(
        hardware="das1600-emulated",
        das1600_base_address="0x2A0",
        das1600_channels={"angle": 7, "speed": 2, "base_strain": 0, "second_strain": 5},
        das1600_dac_range_v=(-5.0, 5.0),
        motor={"direction": "digital", "direction_bit": 3, "amps_per_volt": 1.0},
    ).daq_config(),
}


@pytest.mark.parametrize("config", CONFIGS.values(), ids=CONFIGS.keys())
def test_driver_path_equals_the_direct_run_with_the_current_quantised(config):
    direct_measured, direct_currents = direct_run(current_quantiser(config))
    measured, currents = driver_run(config)
    np.testing.assert_array_equal(measured, direct_measured)
    np.testing.assert_array_equal(currents, direct_currents)
    assert measured[-1, 0] == pytest.approx(STEP_RAD, abs=0.05), "the PD loop did settle"


def test_driver_path_matches_the_unquantised_direct_run_within_the_quantisation():
    """The D/A LSB (1.2 mA) changes the arm by less than an A/D count most of the time;
    where the angle differs by one count, the PD effort differs by kp * one count."""
    direct_measured, direct_currents = direct_run()
    measured, currents = driver_run(DaqConfig())
    dac_lsb_a = 10.0 / 4096 * 0.5
    angle_lsb_rad = ADC_LSB_V / 2.0
    angle_error_rad = np.abs(measured[:, 0] - direct_measured[:, 0])
    assert np.max(angle_error_rad) <= 2 * angle_lsb_rad
    assert np.max(np.abs(currents - direct_currents)) <= 2 * (2.9 * angle_lsb_rad + dac_lsb_a)
    assert abs(np.mean(currents - direct_currents)) <= dac_lsb_a / 2
