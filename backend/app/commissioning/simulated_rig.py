"""The commissioning rig offline: a simulated plant of a thesis payload, driven tick by tick.

`SimulatedRig(payload_g, seed, options)` is the only place the payload is known: it builds
the hardware Plant of that thesis model (friction, backlash and noise as `options` say) and
runs on it what the procedure asks - the homing controller in closed loop, an
identification's plan (`backend.identification.driver.run_plan`) analysed as the app
analyses it (`backend.app.tasks.analyse_identification`, the quality gate included), the
verification step with the registry's controller (`backend.simulation.runner.simulate`).
The plant's state persists between steps: the arm ends where it ends. `rig_time_s` adds up
the ticks driven.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from backend.app.commissioning.procedure import Identified, Measured, RigFailure
from backend.app.identify import build_plan
from backend.app.tasks import analyse_identification
from backend.control.base import ANGLE, SECOND_STRAIN, SPEED, new_sample
from backend.control.homing import (
    HOME_ANGLE_RAD,
    HOME_SETTLE_S,
    HOME_SPEED_RAD_S,
    HOME_TIMEOUT_S,
    homing_controller,
)
from backend.control.registry import build_controller
from backend.identification.driver import run_plan
from backend.simulation.reference import Reference
from backend.simulation.runner import COLUMNS, simulate
from hardware.params import FRICTION, payload_model
from hardware.plant import Plant, PlantOptions


class SimulatedRig:
    """A Rig (`backend.app.commissioning.procedure.Rig`) on the simulator."""

    def __init__(self, payload_g: int, seed: int = 0, options: PlantOptions | None = None) -> None:
        self.plant = Plant(payload_model(payload_g), options=options or PlantOptions(), seed=seed)
        self.dt = self.plant.dt
        self.rig_time_s = 0.0

    def cancelled(self) -> bool:
        return False

    def _drive(self, ticks: int) -> float:
        used = ticks * self.dt
        self.rig_time_s += used
        return used

    def home(self) -> float:
        """The homing controller to 0 rad until home (at rest HOME_SETTLE_S, the mean
        angle within HOME_ANGLE_RAD), as the worker homes; RigFailure after HOME_TIMEOUT_S."""
        controller = homing_controller(self.dt)
        sample = new_sample()
        settle = max(1, round(HOME_SETTLE_S / self.dt))
        limit = round(HOME_TIMEOUT_S / self.dt)
        settled, angle_sum = 0, 0.0
        for k in range(limit):
            sample[ANGLE : SECOND_STRAIN + 1] = self.plant.measured
            speed, angle = sample[SPEED], sample[ANGLE]
            if -HOME_SPEED_RAD_S <= speed <= HOME_SPEED_RAD_S:
                settled += 1
                angle_sum += angle
                if settled >= settle:
                    if abs(angle_sum / settled) <= HOME_ANGLE_RAD:
                        return self._drive(k + 1)
                    settled, angle_sum = 0, 0.0
            else:
                settled, angle_sum = 0, 0.0
            self.plant.step(controller.step(sample))
        self._drive(limit)
        raise RigFailure(
            f"homing timed out after {HOME_TIMEOUT_S:g} s at"
            f" {np.degrees(self.plant.measured[0]):.1f} deg"
        )

    def identify(
        self,
        kind: str,
        config: dict[str, Any],
        payload_label: str,
        progress: Callable[[float], None],
    ) -> Identified:
        """Run the kind's plan from where the arm is and analyse it (+ the gate)."""
        config = dict(config)
        if kind == "rigid":
            kinetic = config.get("kinetic_a")
            viscous = config.get("viscous_a_per_rad_s")
            config["friction"] = {
                "kinetic_a": FRICTION.kinetic_a if kinetic is None else float(kinetic),
                "viscous_a_per_rad_s": FRICTION.viscous_a_per_rad_s
                if viscous is None
                else float(viscous),
                "source": "request" if kinetic is not None else "thesis Eq 2-19 default",
            }
        plan = build_plan(kind, config)
        progress(0.0)
        signals = run_plan(plan, self.plant)
        used = self._drive(plan.n_ticks)
        progress(1.0)
        columns = {name: getattr(signals, name) for name in COLUMNS}
        try:
            result = analyse_identification(kind, config, plan, columns)
        except ValueError as exc:
            return Identified(kind, "failed", None, [], None, f"analysis: {exc}", None, None, used)
        reasons = list(result["rejection_reasons"])
        return Identified(
            kind,
            "rejected" if reasons else "completed",
            result["parameters"],
            reasons,
            result["goodness"],
            None,
            None,
            None,
            used,
        )

    def verify(
        self,
        controller: str,
        gains: dict[str, Any],
        step_deg: float,
        duration_s: float,
        progress: Callable[[float], None],
    ) -> Measured:
        """Home, then the step of `step_deg` with the registry's `controller`."""
        used = self.home()
        built = build_controller(controller, gains, dt=self.dt)
        start = float(self.plant.measured[0])
        progress(0.0)
        result = simulate(self.plant, built, Reference("step", step_deg), duration_s)
        used += self._drive(len(result.t))
        progress(1.0)
        return Measured(result, None, start, used)
