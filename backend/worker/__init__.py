"""The real-time hardware worker: a process running the 3 ms loop on a DAQ backend.

`HardwareWorker` (supervisor.py) is the backend's API; `LoopCore` (core.py) is the tick's
state machine and safety; `run_loop` (timing.py) drives it against absolute deadlines;
`SampleRing` (ring.py) carries every sample to the backend; `RunRecorder` assembles runs.

Importing the package imports none of them: each name loads its module at first use, so a
light path (the CLI's `flexlab serve` starting the workers' forkserver, forkserver.py)
does not pay for numpy and numba.
"""

from __future__ import annotations

import importlib
from typing import Any

_MODULES = {
    "Command": "backend.worker.commands",
    "Disable": "backend.worker.commands",
    "Enable": "backend.worker.commands",
    "EStop": "backend.worker.commands",
    "Home": "backend.worker.commands",
    "InjectFault": "backend.worker.commands",
    "ResetEStop": "backend.worker.commands",
    "SelectController": "backend.worker.commands",
    "SetReference": "backend.worker.commands",
    "SetTwin": "backend.worker.commands",
    "StartExperiment": "backend.worker.commands",
    "StartRun": "backend.worker.commands",
    "StopRun": "backend.worker.commands",
    "UpdateGains": "backend.worker.commands",
    "WorkerConfig": "backend.worker.config",
    "LoopCore": "backend.worker.core",
    "SIGNALS": "backend.worker.recorder",
    "STORED_SIGNALS": "backend.worker.recorder",
    "RunRecord": "backend.worker.recorder",
    "RunRecorder": "backend.worker.recorder",
    "SAMPLE_FIELDS": "backend.worker.ring",
    "SampleBatch": "backend.worker.ring",
    "SampleRing": "backend.worker.ring",
    "HardwareWorker": "backend.worker.supervisor",
    "WorkerStartupError": "backend.worker.supervisor",
    "MonotonicClock": "backend.worker.timing",
    "run_loop": "backend.worker.timing",
    "timing_summary": "backend.worker.timing",
}
__all__ = sorted(_MODULES)


def __getattr__(name: str) -> Any:
    if name not in _MODULES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_MODULES[name]), name)
