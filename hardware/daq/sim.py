"""The simulator backend: the plant stepped one period per `write`, read without an A/D card.

It fails on purpose like the emulated card (`InjectedFaults`): an access is a `read`, a
`write` or a zeroing of the outputs; `stall_conversions` makes a read time out as the
DAS-1600 driver's stuck busy poll would."""

from __future__ import annotations

import math

import numpy as np

from hardware.daq.base import Daq
from hardware.daq.config import DaqConfig, SimConfig
from hardware.daq.errors import ConversionTimeoutError, SelfCheckError
from hardware.daq.faults import InjectedFaults
from hardware.params import SAMPLE_PERIOD_S
from hardware.plant import Plant, PlantOptions
from hardware.sensors import SensorCalibration


def sim_plant_options(sim: SimConfig, calibration: SensorCalibration) -> PlantOptions:
    """`sim.plant_options`, or by default the plant's defaults with `sim.gear_model` and
    sensors of the DAQ's calibration."""
    return sim.plant_options or PlantOptions(calibration=calibration, gear_model=sim.gear_model)


def build_plant(sim: SimConfig, calibration: SensorCalibration) -> Plant:
    """The plant `sim` describes (options: `sim_plant_options`), the arm at rest at
    `sim.start_deg`."""
    options = sim_plant_options(sim, calibration)
    model = sim.model if sim.model is not None else sim.payload_g
    plant = Plant(model, dt=SAMPLE_PERIOD_S, options=options, seed=sim.seed)
    if sim.start_deg:
        plant.reset(math.radians(sim.start_deg))
    return plant


class SimDaq(InjectedFaults, Daq):
    """Backend `sim`: `read` returns the plant's A/D volts, `write` steps the plant.

    The plant's own options decide noise and 12-bit quantisation of the inputs; the
    current reaches it unquantised (clamped to `motor.max_current_a`).
    """

    name = "sim"

    def __init__(self, config: DaqConfig, plant: Plant | None = None) -> None:
        super().__init__(config)
        self.plant = plant

    def _open(self) -> None:
        if self.plant is None:
            self.plant = build_plant(self.config.sim, self.config.calibration)
        if not np.all(np.isfinite(self.plant.volts)):
            volts = self.plant.volts
            raise SelfCheckError(f"sim: the plant's sensor outputs are not finite: {volts}")

    def _read_volts(self, volts: np.ndarray) -> None:
        self._access("sim: reading the inputs")
        if self.stall_conversions:
            raise ConversionTimeoutError(
                "sim: A/D conversion of channel 0 did not finish (conversions stalled)"
            )
        np.copyto(volts, self.plant.volts)

    def _write_current(self, current_a: float) -> float:
        self._access("sim: writing the current")
        self.plant.step(current_a)
        return self.plant.applied_current

    def _zero_outputs(self) -> None:
        """Nothing is held between periods: the next `write` decides the current."""
        self._access("sim: zeroing the outputs")

    def _release(self) -> None:
        """The plant stays (a reopened sim continues where it was)."""
