"""The real-time hardware worker: a process running the 3 ms loop on a DAQ backend.

`HardwareWorker` (supervisor.py) is the backend's API; `LoopCore` (core.py) is the tick's
state machine and safety; `run_loop` (timing.py) drives it against absolute deadlines;
`SampleRing` (ring.py) carries every sample to the backend; `RunRecorder` assembles runs.
"""

from backend.worker.commands import (
    Command,
    Disable,
    Enable,
    EStop,
    Home,
    InjectFault,
    ResetEStop,
    SelectController,
    SetReference,
    SetTwin,
    StartExperiment,
    StartRun,
    StopRun,
    UpdateGains,
)
from backend.worker.config import WorkerConfig
from backend.worker.core import LoopCore
from backend.worker.recorder import SIGNALS, STORED_SIGNALS, RunRecord, RunRecorder
from backend.worker.ring import SAMPLE_FIELDS, SampleBatch, SampleRing
from backend.worker.supervisor import HardwareWorker, WorkerStartupError
from backend.worker.timing import MonotonicClock, run_loop, timing_summary

__all__ = [
    "SAMPLE_FIELDS",
    "SIGNALS",
    "STORED_SIGNALS",
    "Command",
    "Disable",
    "EStop",
    "Enable",
    "HardwareWorker",
    "Home",
    "InjectFault",
    "LoopCore",
    "MonotonicClock",
    "ResetEStop",
    "RunRecord",
    "RunRecorder",
    "SampleBatch",
    "SampleRing",
    "SelectController",
    "SetReference",
    "SetTwin",
    "StartExperiment",
    "StartRun",
    "StopRun",
    "UpdateGains",
    "WorkerConfig",
    "WorkerStartupError",
    "run_loop",
    "timing_summary",
]
