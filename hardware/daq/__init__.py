"""The DAQ boundary: one interface (`Daq`), backends `sim`, `das1600-emulated`, `das1600`.

with open_daq("das1600", DaqConfig(das1600=Das1600Config(base_address=0x300))) as daq:
    measured = daq.read()          # rad, rad/s, V, V (preallocated, overwritten)
    daq.write(current_a)           # saturated, quantised; returns the command
"""

from hardware.daq.base import Daq
from hardware.daq.config import ChannelMap, DaqConfig, Das1600Config, MotorOutput, SimConfig
from hardware.daq.das1600 import Das1600Daq
from hardware.daq.emulated import EmulatedDas1600, EmulatedDas1600Daq, EmulatedRig
from hardware.daq.errors import (
    BoardConfigurationError,
    BoardNotFoundError,
    ConversionTimeoutError,
    DaqError,
    DaqIOError,
    DaqStartupError,
    KernelLockdownError,
    PortAccessError,
    PortDeviceMissingError,
    PortPermissionError,
    SelfCheckError,
)
from hardware.daq.factory import BACKENDS, create_daq, open_daq
from hardware.daq.portio import DevPort, PortIO
from hardware.daq.sim import SimDaq

__all__ = [
    "BACKENDS",
    "BoardConfigurationError",
    "BoardNotFoundError",
    "ChannelMap",
    "ConversionTimeoutError",
    "Daq",
    "DaqConfig",
    "DaqError",
    "DaqIOError",
    "DaqStartupError",
    "Das1600Config",
    "Das1600Daq",
    "DevPort",
    "EmulatedDas1600",
    "EmulatedDas1600Daq",
    "EmulatedRig",
    "KernelLockdownError",
    "MotorOutput",
    "PortAccessError",
    "PortDeviceMissingError",
    "PortIO",
    "PortPermissionError",
    "SelfCheckError",
    "SimConfig",
    "SimDaq",
    "create_daq",
    "open_daq",
]
