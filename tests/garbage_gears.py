"""A real bad fit for the quality gate's tests: the multisine on the
thesis's rigid gears (Eq 2-20…2-23 exactly: a free motor in the 3° gap, plastic impact).

Under the zero-mean multisine the motor floats inside the gap above ~6 Hz, the beam gets
no drive, and Algorithm II fits garbage: base-strain modes at 28.2 / 28.3 Hz with gains
+30 / -29.5 that cancel, 45.9 Hz, rms fit -261 % (the issue's 28.2 / 28.4 / 45.9 Hz,
-268 %). Every such test takes its plant from GARBAGE_GEARS.

Which spurious modes the fit lands on is ill-conditioned: the float32 rounding of a stored
run, or another LAPACK build (numpy 2.4 / scipy 1.17 against the earlier), moves them
(a 22.4 Hz pair, a 28.2 / 28.3 Hz pair, or a mode of almost no gain that a zero cancels).
The verdict does not move: `assert_garbage_reasons` checks it without pinning the modes.
"""

import re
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


FIT_BELOW = re.compile(
    r"(base strain G_2|second strain G_3): the fit is (-?\d+\.\d) % \(median point\), below"
    r" the (\d+) % threshold\."
)
CANCELLATION = re.compile(
    r"base strain G_2: (modes \d and \d at [\d.]+ and [\d.]+ Hz cancel each other \(gains"
    r" \S+ and \S+ sum to \S+\): two modes fitted to one feature|mode \d at [\d.]+ Hz \(gain"
    r" \S+\) is cancelled by a zero at [\d.]+ Hz \([\d.]+ % apart\): a mode the data do not"
    r" support)\."
)


def assert_garbage_reasons(reasons: list[str], threshold: int = 90) -> None:
    """The gate's verdict on the garbage: each gauge's fit far below the threshold (first
    and last), and between them the base strain's spurious modes named as cancellations (a
    pair, or a mode and a zero; one or more)."""
    assert len(reasons) >= 3, reasons
    for reason, output in zip(
        (reasons[0], reasons[-1]), ("base strain G_2", "second strain G_3"), strict=True
    ):
        found = FIT_BELOW.fullmatch(reason)
        assert found and found[1] == output and float(found[2]) < 20.0, reason
        assert int(found[3]) == threshold, reason
    for reason in reasons[1:-1]:
        assert CANCELLATION.fullmatch(reason), reason
