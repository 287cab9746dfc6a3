"""Backends by name, as the worker and the CLI select them: `open_daq(name, config)`."""

from __future__ import annotations

from hardware.daq.base import Daq
from hardware.daq.config import DaqConfig
from hardware.daq.das1600 import Das1600Daq
from hardware.daq.emulated import EmulatedDas1600, EmulatedDas1600Daq, EmulatedRig
from hardware.daq.sim import SimDaq, build_plant

BACKENDS = ("sim", "das1600-emulated", "das1600")


def create_daq(name: str, config: DaqConfig | None = None) -> Daq:
    """An unopened backend (nothing touched yet); a clear error for an unknown name."""
    config = config or DaqConfig()
    if name == "sim":
        return SimDaq(config)
    if name == "das1600-emulated":
        card = config.das1600
        emulated = EmulatedDas1600(card.base_address, card.model, dac_range_v=card.dac_range_v)
        plant = build_plant(config.sim, config.calibration)
        return EmulatedDas1600Daq(config, EmulatedRig(emulated, plant, config))
    if name == "das1600":
        return Das1600Daq(config)
    raise ValueError(f"unknown DAQ backend {name!r} (known: {', '.join(BACKENDS)})")


def open_daq(name: str, config: DaqConfig | None = None) -> Daq:
    """The named backend, opened (self-checked, outputs zeroed). Close it, or use `with`."""
    return create_daq(name, config).open()
