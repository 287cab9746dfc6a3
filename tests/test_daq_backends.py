"""Backends by name, the simulator backend, configuration validation, no allocation per tick."""

import dataclasses
import tracemalloc

import numpy as np
import pytest

from hardware.daq import (
    BACKENDS,
    ChannelMap,
    DaqConfig,
    DaqError,
    Das1600Config,
    Das1600Daq,
    EmulatedDas1600,
    EmulatedDas1600Daq,
    MotorOutput,
    PortDeviceMissingError,
    SimConfig,
    SimDaq,
    create_daq,
    open_daq,
)
from hardware.plant import Plant, PlantOptions
from hardware.sensors import SensorCalibration


def test_backend_names():
    assert BACKENDS == ("sim", "das1600-emulated", "das1600")
    assert isinstance(create_daq("sim"), SimDaq)
    assert isinstance(create_daq("das1600-emulated"), EmulatedDas1600Daq)
    assert type(create_daq("das1600")) is Das1600Daq
    with pytest.raises(ValueError, match=r"unknown DAQ backend 'nidaq'.*sim, das1600-emulated"):
        create_daq("nidaq")


def test_das1600_backend_opens_dev_port_from_configuration(tmp_path):
    config = DaqConfig(das1600=Das1600Config(port_path=str(tmp_path / "port")))
    with pytest.raises(PortDeviceMissingError):
        open_daq("das1600", config)


@pytest.mark.parametrize("name", ["sim", "das1600-emulated"])
def test_simulated_backends_read_the_plant_and_step_it_per_write(name):
    config = DaqConfig(sim=SimConfig(payload_g=150, seed=3))
    with open_daq(name, config) as daq:
        plant = daq.plant if name == "sim" else daq.rig.plant
        assert plant.model.payload_g == 150
        for _ in range(50):
            daq.read()
            daq.write(2.0)
        measured = daq.read()
        np.testing.assert_allclose(measured, plant.measured, atol=1e-12)
        assert plant.applied_current == pytest.approx(2.0, abs=1e-3)
        assert measured[0] > 0.01
    assert not daq.is_open


def test_sim_uses_the_daq_calibration_for_the_plant_sensors():
    calibration = SensorCalibration(angle_v_per_rad=4.0)
    with open_daq("sim", DaqConfig(calibration=calibration)) as daq:
        assert daq.plant.options[0].calibration == calibration


def test_sim_with_a_given_plant_and_mismatched_calibration_reads_what_the_software_believes():
    plant = Plant(0, options=PlantOptions(noise=False, friction=False))
    daq = SimDaq(DaqConfig(calibration=SensorCalibration(angle_v_per_rad=1.0)), plant=plant)
    with daq:
        for _ in range(100):
            daq.write(1.0)
        assert daq.read()[0] == pytest.approx(2.0 * plant.measured[0], rel=1e-9)


def test_write_is_saturated_at_the_configured_current_limit():
    config = DaqConfig(motor=MotorOutput(max_current_a=2.0))
    with open_daq("sim", config) as daq:
        assert daq.write(3.0) == 2.0
        assert daq.write(-3.0) == -2.0


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: ChannelMap(angle=1), "four different A/D inputs"),
        (lambda: ChannelMap(speed=16), r"channels.speed must be an integer in 0..15"),
        (lambda: Das1600Config(gain_codes=(0, 0, 4, 0)), r"gain_codes\[base_strain\]"),
        (lambda: Das1600Config(gain_codes=(0, 0)), "one code per signal"),
        (lambda: Das1600Config(model="1603"), "das1600.model must be one of '1601', '1602'"),
        (lambda: Das1600Config(dac_range_v=(0.0, 12.0)), "das1600.dac_range_v"),
        (lambda: Das1600Config(conversion_timeout_s=0.0), "conversion_timeout_s"),
        (lambda: MotorOutput(direction="pwm"), "motor.direction must be one of"),
        (lambda: MotorOutput(direction_dac=0), "two different channels"),
        (lambda: MotorOutput(amps_per_volt=-1.0), "motor.amps_per_volt"),
        (lambda: MotorOutput(direction_bit=4), "motor.direction_bit"),
        (
            lambda: DaqConfig(motor=MotorOutput(amps_per_volt=0.25)),
            r"motor.max_current_a 5.0 A needs 20 V .* beyond the D/A range",
        ),
        (
            lambda: DaqConfig(
                motor=MotorOutput(amps_per_volt=1.0, logic_high_v=6.0),
                das1600=Das1600Config(dac_range_v=(0.0, 5.0)),
            ),
            "motor.logic_high_v",
        ),
    ],
)
def test_configuration_errors_name_the_field(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_configuration_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DaqConfig().das1600.base_address = 0x310


def _traced_cycles(daq, cycles: int) -> tuple[int, int]:
    """Net and peak bytes traced over `cycles` read+write cycles."""
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    for k in range(cycles):
        daq.read()
        daq.write(0.5 if k % 2 else -0.5)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return after - before, peak - before


@pytest.mark.parametrize("name", ["sim", "das1600-emulated"])
def test_the_hot_path_memory_does_not_grow_with_cycles(name):
    with open_daq(name) as daq:
        _traced_cycles(daq, 2000)
        short_net, _ = _traced_cycles(daq, 1000)
        long_net, long_peak = _traced_cycles(daq, 4000)
    assert abs(long_net - short_net) <= 64
    assert long_peak < 2048


def test_the_driver_hot_path_keeps_nothing_per_cycle():
    daq = Das1600Daq(DaqConfig(), port=EmulatedDas1600()).open()
    _traced_cycles(daq, 2000)
    net, peak = _traced_cycles(daq, 5000)
    assert net <= 256
    assert peak < 1024


def test_read_or_write_after_close_is_refused():
    daq = open_daq("sim")
    daq.close()
    with pytest.raises(DaqError, match="not open"):
        daq.read()
