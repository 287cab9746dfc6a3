"""Run an excitation plan on a simulated plant offline: the worker's loop without the clock.

Each tick k: sample the sensors, take the plan's value (a reference through the
controller, or the current itself), record, apply. `delay_samples` models a rig whose
effort reaches the motor that many ticks after it is computed and recorded.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from backend.control.base import ANGLE, REFERENCE, SECOND_STRAIN, Controller, new_sample
from backend.control.registry import build_controller
from backend.identification.plans import CLOSED_LOOP, ExcitationPlan
from backend.simulation.runner import Signals
from hardware.plant import Plant


def run_plan(
    plan: ExcitationPlan,
    plant: Plant,
    controller: Controller | None = None,
    delay_samples: int = 0,
) -> Signals:
    """Execute `plan` on `plant` from its current state; the recorded columns of the run.

    A closed-loop plan without a `controller` gets the one it names, built with its gains.
    Open-loop runs record reference 0 and the plan's current as effort.
    """
    if not isinstance(delay_samples, int) or delay_samples < 0:
        raise ValueError(f"delay_samples must be an integer >= 0, got {delay_samples!r}")
    if plan.dt != plant.dt:
        raise ValueError(f"plan period {plan.dt} s differs from the plant's {plant.dt} s")
    closed = plan.mode == CLOSED_LOOP
    if closed and controller is None:
        controller = build_controller(plan.controller, plan.gains, dt=plan.dt)
    n = plan.n_ticks
    log = np.zeros((n, 5))
    effort = np.empty(n)
    pending = deque([0.0] * delay_samples)
    sample = new_sample()
    for k in range(n):
        sample[ANGLE : SECOND_STRAIN + 1] = plant.measured
        if closed:
            sample[REFERENCE] = plan.value(k)
            u = controller.step(sample)
        else:
            u = plan.value(k)
        log[k] = sample
        effort[k] = u
        pending.append(u)
        plant.step(pending.popleft())
    cols = log.T
    return Signals(np.arange(n) * plan.dt, cols[0], cols[1], cols[2], cols[3], cols[4], effort)
