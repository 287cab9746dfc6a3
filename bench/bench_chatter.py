"""The oscillation watchdog's chatter criterion: its false-trip margin and its trip times.

Through the loop core on the simulator (friction, backlash, noise), its time the tick count:
every controller of the registry on 30 deg and 100 deg steps both ways at 0/75/150/380 g,
noise seeds 0-2, 5 s runs and 1.3 s of their end hold; homing from 170 deg, -100 deg and
3 deg; the identification experiments (the commissioning's friction ramps, rigid square
wave and multisine, a stepped sine at 4 A up to 60 Hz) at every payload. Per case the
criterion's peak while driving (`LoopCore.chatter_levels`: the lower of its two parts'
fractions, both at 1 trip; and its RMS part alone) and, where it trips, the time from the
start to the trip; other stops (a soft limit) are named. The sliding mode's level is not
judged (only its strains are), nor an open-loop plan's (its current is the plan). A
controller is "stable" on a payload when its linear closed loop on that payload's model is
(`backend.design.frequency.closed_loop_poles`, what the pre-flight refuses unforced); the
margin is the worst peak of the stable ones.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from backend.app.commissioning.procedure import PLAN
from backend.app.identify import DEFAULTS, build_plan
from backend.control.registry import build_controller
from backend.design.frequency import closed_loop_poles
from backend.identification.plans import SteppedSinePlan
from backend.simulation.reference import Reference
from backend.worker import Home, LoopCore, SampleRing, SelectController, StartRun, WorkerConfig
from backend.worker.commands import StartExperiment
from hardware.daq import DaqConfig, SimConfig, create_daq
from hardware.params import PAYLOADS, payload_model

CONTROLLERS = {
    "pd": ("pd", {}),
    "pid": ("pid", {}),
    "pidp": ("pidp", {}),
    "pidp+dither": ("pidp", {"dither_a": 0.35}),
    "scheduled": ("scheduled", {}),
    "lqg": ("lqg", {}),
    "lqr": ("lqr", {}),
    "vssmc": ("vssmc", {}),
    "lqr kalman": ("lqr", {"observer": "kalman"}),
    "lqr difference": ("lqr", {"observer": "difference"}),
}
"""The registry's controllers with their default gains (the LQR and LQG designed on the
payload's model), the thesis dither on PIDP, and the LQR's two other observers."""
STEPS_DEG = (30.0, -30.0, 100.0, -100.0)
SEEDS = (0, 1, 2)
RUN_S = 5.0
TICKS = 2100
"""A 5 s run and 1.3 s of its end hold."""
HOME_FROM_DEG = (170.0, -100.0, 3.0)


@dataclass
class Outcome:
    peak: float
    """The criterion's highest level while the motor was driven: the lower of its two
    parts' fractions (both at 1 trip)."""
    peak_rms: float
    """The highest of its RMS part alone."""
    trip_s: float | None
    """Time from the first command to the E-stop, None if none."""
    reason: str | None


def drive(
    commands: list,
    ticks: int,
    payload_g: int = 0,
    seed: int = 0,
    start_deg: float = 0.0,
    backend: str = "sim",
) -> Outcome:
    """`commands` before tick 0, then `ticks` ticks of the core on a fake clock."""
    config = WorkerConfig(
        backend=backend,
        daq=DaqConfig(sim=SimConfig(payload_g=payload_g, seed=seed)),
        realtime=False,
        ring_capacity=4096,
    )
    daq = create_daq(backend, config.daq).open()
    plant = daq.plant if backend == "sim" else daq.rig.plant
    plant.reset(math.radians(start_deg))
    if backend != "sim":
        daq.rig.refresh_inputs()
    ring = SampleRing.create(config.ring_capacity)
    core = LoopCore(config, daq, ring, lambda event: None)
    preparer = config.command_preparer()
    for command in commands:
        core.submit(preparer.prepare(command))
    dt = config.period_s
    peak = peak_rms = 0.0
    trip_s = None
    try:
        for k in range(ticks):
            core.cycle(k * dt, 0.0, dt)
            core.publish(0.0, False)
            if core.enabled or core.homing:
                rms, reversals = core.chatter_levels
                peak, peak_rms = max(peak, min(rms, reversals)), max(peak_rms, rms)
            if core.estopped:
                trip_s = (k + 1) * dt
                break
        return Outcome(peak, peak_rms, trip_s, core.estop_reason)
    finally:
        core.shutdown("measured")
        ring.close()


def stable(controller: str, payload_g: int) -> bool:
    name, gains = CONTROLLERS[controller]
    if name == "vssmc":
        return False  # a switching law: no linear form (watched by its strains)
    model = payload_model(payload_g)
    poles = closed_loop_poles(build_controller(name, gains, model=model), model)
    return bool(np.all(np.abs(poles) < 1.0))


def experiments() -> dict[str, object]:
    """The commissioning's three plans and a stepped sine through the fast end of Algorithm
    II's band (4 A; settling shortened)."""
    plans = {kind: build_plan(kind, {**DEFAULTS[kind], **PLAN[kind]}) for kind in PLAN}
    plans["stepped sine"] = SteppedSinePlan((5.0, 8.5, 22.0, 45.0, 60.0), 4.0, settle_s=0.5)
    return plans


def run() -> dict:
    figures: dict[str, float | str] = {}
    worst: dict[str, tuple[float, str]] = {}
    for controller, payload in itertools.product(CONTROLLERS, PAYLOADS):
        name, gains = CONTROLLERS[controller]
        outcomes = []
        for step, seed in itertools.product(STEPS_DEG, SEEDS):
            select = SelectController(name, gains)
            start = StartRun(1, Reference("step", step), duration_s=RUN_S)
            outcomes.append(drive([select, start], TICKS, payload, seed))
        key = f"{controller} {payload} g"
        stops = [o.reason.split(":")[0] for o in outcomes if o.reason]
        trips = [o.trip_s for o in outcomes if o.reason and o.reason.startswith("oscillation")]
        others = sorted({stop for stop in stops if stop != "oscillation"})
        peak = max(o.peak for o in outcomes)
        is_stable = stable(controller, payload)
        figures[f"{key}: stable (linear)"] = "yes" if is_stable else "no"
        figures[f"{key}: peak level"] = round(peak, 3)
        figures[f"{key}: peak RMS level"] = round(max(o.peak_rms for o in outcomes), 3)
        figures[f"{key}: oscillation trips"] = f"{len(trips)} of {len(outcomes)}"
        if trips:
            figures[f"{key}: trip s (max)"] = round(max(trips), 3)
        if others:
            figures[f"{key}: other stops"] = ", ".join(others)
        if is_stable:
            worst["run"] = max(worst.get("run", (0.0, "")), (peak, key))
    for start_deg in HOME_FROM_DEG:
        outcome = drive([Home()], 4000, start_deg=start_deg)
        figures[f"homing from {start_deg:g} deg: peak level"] = round(outcome.peak, 3)
        worst["homing"] = max(worst.get("homing", (0.0, "")), (outcome.peak, f"from {start_deg:g}"))
    for (kind, plan), payload in itertools.product(experiments().items(), PAYLOADS):
        outcome = drive([StartExperiment(1, plan)], plan.n_ticks + 1, payload)
        figures[f"{kind} {payload} g: peak level"] = round(outcome.peak, 3)
        figures[f"{kind} {payload} g: stopped"] = outcome.reason or "no"
    for case, (peak, key) in worst.items():
        figures[f"worst stable {case}: peak level"] = round(peak, 3)
        figures[f"worst stable {case}: where"] = key
    return figures
