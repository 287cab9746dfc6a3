"""Sec 4.1's LQR as it ran on the rig (Figures 4-2, 4-3), on the simulator the operator
gets, through the worker's loop core (its oscillation watchdog on): Eq 4-5's K with the
default "model" observer against PIDP with the thesis's gains (Sec 3.2: 2.9, 1.2, I 1.5,
Kb 0.7, Ks 1.3), 60 and 100 deg steps at 0 g, 5 s each.

Measures (from the recorded samples of each run): the 8 Hz component of the second strain,
its RMS in 6-11 Hz from 0.5 s to the end; the 22 Hz component, 20-24 Hz, "visible" when its
RMS over the run is at least ten times that band's RMS of the resting arm's sensor noise
(1.7 mV). Over the run, not from 0.5 s: G_3's 21 Hz mode, left out of the LQR's model, keeps
a closed-loop damping of 0.11 (a 0.07 s time constant), so after 0.5 s only what re-excites
it shows (gear impacts of the rigid backlash; on the linear model it is at the noise, 2.2
mV); those figures are recorded too. Figures to test-output/lqr-rig-figures.json.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import Loop, col

from backend.simulation.metrics import band_rms, step_metrics
from backend.simulation.reference import Reference
from backend.worker import SelectController, StartRun
from hardware.daq import DaqConfig, SimConfig
from hardware.params import FRICTION, Friction
from hardware.plant import PlantOptions

DT = 0.003
DURATION_S = 5.0
STEPS_DEG = (60.0, 100.0)
CONTROLLERS = {"lqr": ("lqr", {}), "pidp": ("pidp", {})}
EIGHTH_FRICTION = Friction(
    FRICTION.breakaway_a / 8, FRICTION.kinetic_a / 8, FRICTION.viscous_a_per_rad_s
)
"""Eq 2-19's Coulomb friction at an eighth (0.04 A breakaway, 0.0275 A moving), viscous kept."""
PLANTS = {
    "default": PlantOptions(),
    "backlash off": PlantOptions(backlash=False),
    "eighth friction": PlantOptions(friction_params=EIGHTH_FRICTION),
}
FIGURES: dict = {}


def loop_on(options):
    return Loop(daq_config=DaqConfig(sim=SimConfig(plant_options=options)))


def step_run(options, controller, step_deg, controllers=CONTROLLERS, duration_s=DURATION_S):
    """One run through the loop core: its figures, and whether the watchdog stayed quiet."""
    loop = loop_on(options)
    name, gains = controllers[controller]
    start = [SelectController(name, gains), StartRun(1, Reference("step", step_deg), duration_s)]
    samples = loop.run(round(duration_s / DT) + 2, at={0: start})
    record = loop.recorder.runs[1]
    run = samples[record.first_tick : record.last_tick + 1]
    t = col(run, "t") - col(run, "t")[0]
    second = col(run, "second_strain")
    late = second[t >= 0.5]
    figures = {
        "completed": record.status == "completed" and not loop.core.estopped,
        "final_error_deg": step_deg - float(np.degrees(col(run, "angle")[-1])),
        "overshoot_pct": 100.0 * (float(np.degrees(col(run, "angle").max())) / step_deg - 1.0),
        "settling_time_s": step_metrics(
            DT, *(col(run, c) for c in ("reference", "angle", "effort", "base_strain")), second
        )[0].settling_time_s,
        "rms_8hz_v": band_rms(late, DT, 6.0, 11.0),
        "rms_22hz_v": band_rms(second, DT, 20.0, 24.0),
        "rms_22hz_from_0_5_s_v": band_rms(late, DT, 20.0, 24.0),
        "rest_effort_a": float(np.max(np.abs(col(run, "effort")[t >= duration_s - 1.0]))),
        "rest_speed_rad_s": float(np.max(np.abs(col(run, "speed")[t >= duration_s - 1.0]))),
    }
    loop.close()
    return figures


def write_figures(name, figures):
    """The measured figures as JSON in test-output/."""
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / name).write_text(json.dumps(figures, indent=2) + "\n")


def noise_floor_22hz(options):
    """20-24 Hz RMS of the second strain of the arm at rest, not driven, over a run's span."""
    loop = loop_on(options)
    samples = loop.run(round(DURATION_S / DT))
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
    write_figures("lqr-rig-figures.json", FIGURES)
    return results


@pytest.mark.parametrize("plant", PLANTS)
def test_the_lqr_never_trips_the_watchdog_damps_8hz_better_than_pidp_and_leaves_22hz(runs, plant):
    """Figure 4-3: every run completes with the watchdog quiet; the LQR's 6-11 Hz RMS from
    0.5 s is below PIDP's at both steps, its 20-24 Hz over the run at least ten times the
    resting noise's. Measured [mV], 8 Hz LQR vs PIDP at 60/100 deg: default 6.7 vs 26.7 /
    9.7 vs 31.9; backlash off 5.5 vs 10.5 / 9.7 vs 18.1; an eighth of the friction 19.0 vs
    28.9 / 26.7 vs 31.3 (37.7 with the rigid gears). 22 Hz over the run, default: 72 / 95
    against 1.7 (from 0.5 s: 1.9 / 3.9). (Differences trip the watchdog 0.27 s into the step,
    tests/test_worker_oscillation.py.)"""
    r = runs[plant]
    for step in STEPS_DEG:
        lqr, pidp = r[f"lqr {step:g}"], r[f"pidp {step:g}"]
        assert lqr["completed"] and pidp["completed"], step
        assert lqr["rms_8hz_v"] < pidp["rms_8hz_v"], step
        assert lqr["rms_22hz_v"] > 10.0 * r["noise_22hz_v"], step


@pytest.mark.parametrize("plant", ["default", "backlash off"])
def test_with_eq_2_19s_friction_the_lqr_stops_short_in_its_stiction_dead_band(runs, plant):
    """Why Eq 4-5's K cannot reach 2 deg on a plant with Eq 2-19's friction, whatever the
    observer: it has no integral action, so the arm sticks wherever the effort of its rest
    state falls under the 0.32 A breakaway (the model observer's rest effort is 1.08 A/rad
    of error: a +-17 deg dead band; differences 2.18 A/rad, +-8.4 deg). Measured: 7.8 and
    3.8 deg short at 60/100 deg (backlash off 7.5, 3.5), at rest with |u| <= 0.16 A. The
    thesis's own rig had that friction: PD [2.9 1.2] without I stops short at 60 deg
    (Figure 3-15)."""
    r = runs[plant]
    assert r["lqr 60"]["final_error_deg"] > 5.0
    for step in STEPS_DEG:
        lqr = r[f"lqr {step:g}"]
        assert 2.0 < lqr["final_error_deg"] < 17.0
        assert lqr["rest_speed_rad_s"] < 0.05 and lqr["rest_effort_a"] < FRICTION.breakaway_a


def test_with_an_eighth_of_the_friction_the_lqr_reaches_the_setpoint(runs):
    """The model change that would reproduce Figure 4-2's tracking: Coulomb friction at an
    eighth (0.04 A breakaway). |final error| <= 2 deg at both steps (measured -0.85, -0.30;
    with the backlash branch's lubricated gear -0.99, -0.58; a fifth is enough for the
    rigid gear, -1.7 / -1.4, not for the lubricated one, -2.4 at 60 deg)."""
    r = runs["eighth friction"]
    for step in STEPS_DEG:
        lqr = r[f"lqr {step:g}"]
        assert lqr["completed"] and abs(lqr["final_error_deg"]) <= 2.0, step
