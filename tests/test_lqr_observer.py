"""The LQR's three observers: "model" (the default: the states propagated by the design
model from the applied current, corrected by the measured outputs, as Sec 4.1's rig did),
"difference" (backward differences) and "kalman" (steady-state Kalman observer), chosen by
name in the registry and the CLI, compared in closed loop on the design model and on the
full identified model of Eq 2-24."""

import dataclasses
import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from backend.cli import main
from backend.control.base import new_sample
from backend.control.lqr import LQR, OBSERVERS
from backend.control.registry import build_controller
from backend.design.frequency import analyse_loop
from backend.design.pd_gains import LINEAR
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from hardware.linear import ALPHA
from hardware.params import PAYLOADS, payload_model
from hardware.plant import Plant

FIRST_MODES = dataclasses.replace(
    payload_model(0),
    base_modes=payload_model(0).base_modes[:1],
    second_modes=payload_model(0).second_modes[:1],
)
"""Eq 4-3's plant: the rigid body and the first mode of each gauge."""


def step_response(observer, model=FIRST_MODES, step_deg=60.0, duration_s=6.0):
    controller = build_controller("lqr", {"observer": observer})
    plant = Plant(model, options=LINEAR)
    return controller, simulate(plant, controller, Reference("step", step_deg), duration_s)


def test_the_model_observer_is_the_default_and_first():
    assert OBSERVERS == ("model", "difference", "kalman")
    assert build_controller("lqr").observer == "model" and LQR().observer == "model"


def test_every_observer_closes_a_stable_loop_that_tracks_alike_on_the_design_model():
    """All three: stable on the design model, the 60 deg step within 2 % from 5 s on, and
    the angle responses within 0.005 rad of the difference observer's throughout
    (measured 0.0010 kalman, 0.0014 model)."""
    runs = {name: step_response(name) for name in OBSERVERS}
    for name, (controller, result) in runs.items():
        assert controller.observer == name
        assert analyse_loop(controller, FIRST_MODES).stable, name
        late = result.t > 5.0
        assert np.all(np.abs(result.angle[late] - result.reference[late]) < 0.02 * np.radians(60))
    difference = runs["difference"][1].angle
    for name in ("model", "kalman"):
        assert np.max(np.abs(runs[name][1].angle - difference)) < 0.005, name


def test_on_the_full_model_the_model_observer_gives_sec_4_1s_step_and_differencing_chatters():
    """The issue's first check, Sec 4.1 on the full linear 0 g model (G_R, G_2 with 3 modes,
    G_3 with 2, ZOH at 3 ms) with Eq 4-5's K: the model observer's 60 deg step ends at
    60.3 deg +- 0.3 (measured 60.16 at 6 s) with 17 % +- 1.5 overshoot (17.1 %) and never
    reaches the 5 A limit (peak 2.85 A); backward differences sit at the limit (the
    unstable 17.7 Hz loop, bounded by the clamp)."""
    _, model = step_response("model", payload_model(0))
    assert np.degrees(model.angle[-1]) == pytest.approx(60.3, abs=0.3)
    assert model.metrics.overshoot == pytest.approx(0.17, abs=0.015)
    assert model.metrics.peak_current_a < 3.0
    _, difference = step_response("difference", payload_model(0), duration_s=2.0)
    assert np.mean(np.abs(difference.effort[difference.t > 1.0]) >= 5.0) > 0.5


def test_the_model_observer_propagates_the_applied_current():
    """On the exact design plant (first modes, linear) under a 1 A clamp, the model's
    acceleration X3 equals the plant's own alpha at every tick (1e-9 rad/s^2): it is
    propagated from the clamped current the plant got, not the unclamped law."""
    controller = LQR(FIRST_MODES, current_limit_a=1.0)
    plant = Plant(FIRST_MODES, options=LINEAR)
    sample = new_sample()
    sample[0] = np.radians(60.0)
    k3 = controller.gains.K[2]
    clamped = 0
    for _ in range(600):
        sample[1:] = plant.measured
        alpha = plant.x[0, ALPHA]
        u = controller.step(sample)
        assert -controller.terms[2] / k3 == pytest.approx(alpha, abs=1e-9)
        clamped += abs(u) == 1.0
        plant.step(u)
    assert clamped > 100


def assert_steps_keep_nothing(controller, sample):
    """300 and 3000 steps keep the same memory within the tracer's own 64 B, peak under 2 KiB."""
    short_net, _ = traced_steps(controller, sample, 300)
    long_net, long_peak = traced_steps(controller, sample, 3000)
    assert abs(long_net - short_net) <= 64 and long_peak < 2048


def traced_steps(controller, sample, steps):
    """Net and peak bytes traced while `controller` takes `steps` steps."""
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    for _ in range(steps):
        controller.step(sample)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return after - before, peak - before


def test_the_model_observers_step_allocates_nothing_that_stays():
    """The loop's hot path: 3000 steps keep no more than 300 (the tracer's own bytes),
    peak under 2 KiB (measured 152 B net both, peak 1.1 KiB)."""
    controller = LQR()
    sample = new_sample()
    sample[:] = (1.0, 0.2, 0.1, 0.05, -0.05)
    controller.step(sample)
    assert_steps_keep_nothing(controller, sample)


def test_the_model_observers_closed_loop_on_the_full_identified_models():
    """Its loop (linear_system: observer, filters and K) around the full G_L of each
    payload, ZOH 3 ms. 0 g: stable, gain margin 1.66 +- 0.05, phase margin 47 +- 2 deg, the
    second gauge's 8.5 Hz mode damped from 0.086 to 0.35, the 21 Hz mode left nearly as it
    is (0.082 -> 0.11, Figure 4-3's visible 22 Hz). With the 0 g design on the heavier
    payloads it is unstable (a 12 Hz pair, damping -0.05..-0.10); designed on their own
    models 380 g is stable (gain margin 1.38) and 75/150 g are just unstable (a 12.5 Hz
    pair, damping -0.029/-0.021, largest |z| 1.007/1.005, gain margin 0.90/0.93). The
    differences' loop on 0 g: gain margin 0.29. Figures to test-output/lqr-closed-loop.json."""
    figures = {}
    for payload in PAYLOADS:
        model = payload_model(payload)
        for design in {"0g": payload_model(0), "own": model}.items():
            result = analyse_loop(LQR(design[1]), model)
            figures[f"{payload}g design {design[0]}"] = {
                "stable": result.stable,
                "gain_margin": result.gain_margin,
                "phase_margin_deg": result.phase_margin_deg,
                "largest_pole": float(np.abs(result.closed_loop_poles).max()),
                "modes": [[m.frequency_hz, m.damping] for m in result.mode_damping],
            }
    zero = figures["0g design 0g"]
    assert zero["stable"] and zero["gain_margin"] == pytest.approx(1.66, abs=0.05)
    assert zero["phase_margin_deg"] == pytest.approx(47.0, abs=2.0)
    first, second = zero["modes"][3:]  # the second gauge's two modes
    assert first[1] == pytest.approx(0.35, abs=0.02) and 0.08 < second[1] < 0.13
    assert figures["380g design own"]["stable"]
    for payload in (75, 150, 380):
        assert not figures[f"{payload}g design 0g"]["stable"]
    for payload in (75, 150):
        assert 1.0 < figures[f"{payload}g design own"]["largest_pole"] < 1.01
    differences = analyse_loop(LQR(observer="difference"), payload_model(0))
    assert differences.gain_margin == pytest.approx(0.29, abs=0.01)
    Path("test-output").mkdir(exist_ok=True)
    Path("test-output/lqr-closed-loop.json").write_text(json.dumps(figures, indent=2) + "\n")


def test_an_unknown_observer_names_the_gain():
    with pytest.raises(ValueError, match="gain observer must be one of model, difference, kalman"):
        build_controller("lqr", {"observer": "luenberger"})
    with pytest.raises(ValueError, match="gain observer does not apply to controller pd"):
        build_controller("pd", {"observer": "kalman"})
    with pytest.raises(ValueError, match="observer must be one of model, difference, kalman"):
        LQR(observer="luenberger")


def test_simulate_takes_the_observer_flag(capsys):
    code = main(
        ["simulate", "--controller", "lqr", "--observer", "model", "--duration", "1", "--json"]
    )
    assert code == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "lqr"
    with pytest.raises(SystemExit) as bad:
        main(["simulate", "--controller", "lqr", "--observer", "luenberger"])
    assert bad.value.code == 2
