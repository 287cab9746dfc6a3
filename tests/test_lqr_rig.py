"""Sec 4.1's LQR as it ran on the rig (Figures 4-2, 4-3), on the simulator the operator
gets, through the worker's loop core (its oscillation watchdog on): Eq 4-5's K with the
default "model" observer against PIDP with the thesis's gains (Sec 3.2: 2.9, 1.2, I 1.5,
Kb 0.7, Ks 1.3), 60 and 100 deg steps at 0 g, 5 s each.

Measures (from the recorded samples of each run): the 8 Hz component of the second strain,
its RMS in 6-11 Hz from 0.5 s to the end; the 22 Hz component, 20-24 Hz likewise, "visible"
when at least twice that band's RMS of the resting arm's sensor noise (1.7 mV). Figures to
test-output/lqr-rig-figures.json.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import Loop, col

from backend.simulation.metrics import band_rms
from backend.simulation.reference import Reference
from backend.worker import SelectController, StartRun
from hardware.daq import DaqConfig, SimConfig
from hardware.params import FRICTION, Friction
from hardware.plant import PlantOptions

DT = 0.003
DURATION_S = 5.0
STEPS_DEG = (60.0, 100.0)
CONTROLLERS = {"lqr": ("lqr", {}), "pidp": ("pidp", {})}
FIFTH_FRICTION = Friction(
    FRICTION.breakaway_a / 5, FRICTION.kinetic_a / 5, FRICTION.viscous_a_per_rad_s
)
"""Eq 2-19's Coulomb friction at a fifth (0.064 A breakaway, 0.044 A moving), viscous kept."""
PLANTS = {
    "default": PlantOptions(),
    "backlash off": PlantOptions(backlash=False),
    "fifth friction": PlantOptions(friction_params=FIFTH_FRICTION),
}
FIGURES: dict = {}


def loop_on(options):
    return Loop(daq_config=DaqConfig(sim=SimConfig(plant_options=options)))


def step_run(options, controller, step_deg):
    """One run through the loop core: its figures, and whether the watchdog stayed quiet."""
    loop = loop_on(options)
    name, gains = CONTROLLERS[controller]
    start = [SelectController(name, gains), StartRun(1, Reference("step", step_deg), DURATION_S)]
    samples = loop.run(round(DURATION_S / DT) + 2, at={0: start})
    record = loop.recorder.runs[1]
    run = samples[record.first_tick : record.last_tick + 1]
    t = col(run, "t") - col(run, "t")[0]
    late = col(run, "second_strain")[t >= 0.5]
    figures = {
        "completed": record.status == "completed" and not loop.core.estopped,
        "final_error_deg": step_deg - float(np.degrees(col(run, "angle")[-1])),
        "overshoot_pct": 100.0 * (float(np.degrees(col(run, "angle").max())) / step_deg - 1.0),
        "rms_8hz_v": band_rms(late, DT, 6.0, 11.0),
        "rms_22hz_v": band_rms(late, DT, 20.0, 24.0),
        "rest_effort_a": float(np.max(np.abs(col(run, "effort")[t >= DURATION_S - 1.0]))),
        "rest_speed_rad_s": float(np.max(np.abs(col(run, "speed")[t >= DURATION_S - 1.0]))),
    }
    loop.close()
    return figures


def noise_floor_22hz(options):
    """20-24 Hz RMS of the second strain of the arm at rest, not driven, over a run's span."""
    loop = loop_on(options)
    samples = loop.run(round((DURATION_S - 0.5) / DT))
    loop.close()
    return band_rms(col(samples, "second_strain"), DT, 20.0, 24.0)


@pytest.fixture(scope="module")
def runs():
    results = {
        plant: {
            "noise_22hz_v": noise_floor_22hz(options),
            **{
                f"{c} {step:g}": step_run(options, c, step)
                for c in CONTROLLERS
                for step in STEPS_DEG
            },
        }
        for plant, options in PLANTS.items()
    }
    FIGURES.update(results)
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "lqr-rig-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")
    return results


@pytest.mark.parametrize("plant", PLANTS)
def test_the_lqr_never_trips_the_watchdog_and_suppresses_8hz_better_than_pidp(runs, plant):
    """Figure 4-3's 8 Hz: every run completes with the watchdog quiet, and the LQR's 6-11 Hz
    RMS is below PIDP's at both steps. Measured [mV], LQR vs PIDP at 60/100 deg: default
    6.7 vs 26.7 / 9.7 vs 31.9; backlash off 5.5 vs 10.5 / 9.7 vs 18.1; a fifth of the
    friction 18.3 vs 30.0 / 25.5 vs 36.9. (Differences trip it 0.27 s into the step,
    tests/test_worker_oscillation.py.)"""
    r = runs[plant]
    for step in STEPS_DEG:
        lqr, pidp = r[f"lqr {step:g}"], r[f"pidp {step:g}"]
        assert lqr["completed"] and pidp["completed"], step
        assert lqr["rms_8hz_v"] < 0.8 * pidp["rms_8hz_v"], step


@pytest.mark.parametrize("plant", ["default", "backlash off"])
def test_with_eq_2_19s_friction_the_lqr_stops_short_in_its_stiction_dead_band(runs, plant):
    """Why Eq 4-5's K cannot reach 2 deg on a plant with Eq 2-19's friction, whatever the
    observer: it has no integral action, so the arm sticks wherever the effort of its rest
    state falls under the 0.32 A breakaway (the model observer's rest effort is 1.08 A/rad
    of error: a +-17 deg dead band; differences 2.18 A/rad, +-8.4 deg). Measured: 7.8 and
    3.8 deg short at 60/100 deg (backlash off 7.5, 3.5), at rest with |u| <= 0.16 A. The
    thesis's own rig had that friction: PD [2.9 1.2] without I stops short at 60 deg
    (Figure 3-15). The 22 Hz then fades into the noise at 60 deg (1.9 mV against 1.7)."""
    r = runs[plant]
    assert r["lqr 60"]["final_error_deg"] > 5.0
    for step in STEPS_DEG:
        lqr = r[f"lqr {step:g}"]
        assert 2.0 < lqr["final_error_deg"] < 17.0
        assert lqr["rest_speed_rad_s"] < 0.05 and lqr["rest_effort_a"] < FRICTION.breakaway_a


def test_with_a_fifth_of_the_friction_the_lqr_meets_figures_4_2_and_4_3(runs):
    """The model change that would reproduce Sec 4.1 (Coulomb friction at a fifth, 0.064 A
    breakaway; a quarter fails at 60 deg by 0.1 deg): |final error| <= 2 deg (measured
    -1.7, -1.4), the watchdog quiet, 8 Hz below PIDP (above), and the 22 Hz visible:
    20-24 Hz RMS at least twice the resting noise's (11 and 16 mV against 1.7)."""
    r = runs["fifth friction"]
    for step in STEPS_DEG:
        lqr = r[f"lqr {step:g}"]
        assert lqr["completed"] and abs(lqr["final_error_deg"]) <= 2.0, step
        assert lqr["rms_22hz_v"] > 2.0 * r["noise_22hz_v"], step
