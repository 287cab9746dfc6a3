"""A real bad fit for the quality gate's tests (issue 11 §3): the multisine on the
thesis's rigid gears (Eq 2-20…2-23 exactly: a free motor in the 3° gap, plastic impact).

Under the zero-mean multisine the motor floats inside the gap above ~6 Hz, the beam gets
no drive, and Algorithm II fits garbage: base-strain modes at 28.2 / 28.3 Hz with gains
+30 / -29.5 that cancel, 45.9 Hz, rms fit -261 % (the issue's 28.2 / 28.4 / 45.9 Hz,
-268 %). Every such test takes its plant from GARBAGE_GEARS.
"""

from functools import cache

import numpy as np

from backend.identification.driver import run_plan
from backend.identification.plans import MultisinePlan
from backend.simulation.runner import COLUMNS, Signals
from hardware.plant import Plant, PlantOptions

GARBAGE_GEARS = PlantOptions(gear_model="rigid")
"""The rigid gears (the default "lubricated" gear model lets the modes through)."""
GARBAGE_PLAN = MultisinePlan()
"""The app's and the CLI's default multisine (0.5-60 Hz, 60 lines, 4 + 2 periods of 2 s)."""
GARBAGE_SEED = 4
GARBAGE_DELAY = 1
"""The rig delay [ticks] the analysis estimates for this run (the best of 0-3): given, the
analysis fits once instead of four times."""


@cache
def garbage_run() -> Signals:
    """GARBAGE_PLAN run on the 0 g plant with GARBAGE_GEARS (12 s of plan, 0.1 s to run)."""
    return run_plan(GARBAGE_PLAN, Plant(0, options=GARBAGE_GEARS, seed=GARBAGE_SEED))


def garbage_table() -> np.ndarray:
    """`garbage_run` as a table in `COLUMNS` order (a CSV import's)."""
    s = garbage_run()
    return np.column_stack([getattr(s, c) for c in COLUMNS])
