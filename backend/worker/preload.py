"""Imported by the workers' forkserver (forkserver.WORKER_MODULES): every module a worker
or a spare runs, the compiled kernels a tick calls loaded and the default configuration's
braking table built, so a fork starts at once. The heap is frozen afterwards: a worker's
collections never scan (nor copy, touching) what it inherited."""

import gc

from backend.control.braking import braking_table
from backend.worker.config import WorkerConfig
from backend.worker.process import warm_kernels
from backend.worker.supervisor import spare_main
from hardware.daq import open_daq

__all__ = ["spare_main"]

_DEFAULT = WorkerConfig()
warm_kernels(_DEFAULT.period_s)
braking_table(_DEFAULT.plant_model.rigid, _DEFAULT.current_limit_a)
with open_daq("sim"):  # the plant's kernels
    pass
gc.collect()
gc.freeze()
