"""The commissioning's design step (`backend.app.commissioning.design`): the scheduled move's gains
that fix its model, the controller designed on an identified model, the model's prediction
of the verification run and its agreement with the measured one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from test_lqr_observer import assert_steps_keep_nothing

from backend.app.commissioning.design import (
    AGREEMENT_TARGET_DEG,
    agreement,
    design_controller,
    predict_run,
    shaped_mode,
    verification_duration_s,
)
from backend.app.controllers import catalogue, checked_gains
from backend.app.errors import InvalidInput
from backend.app.plant_models import thesis_models
from backend.control.base import new_sample
from backend.control.registry import build_controller
from backend.control.scheduled import HOLD, MOVE, interpolated_rigid
from backend.design.time_optimal import time_optimal_move
from backend.simulation.benchmark import SETTLE_RATIO_TARGET, benchmark_metrics
from backend.simulation.reference import Reference
from backend.simulation.runner import Signals, simulate
from hardware.params import PAYLOADS, Mode, PayloadModel, RigidBody, payload_model
from hardware.plant import Plant, PlantOptions

NOT_ANALYSED = {"stable_linear": None, "gain_margin": None, "phase_margin_deg": None}
MODEL_160 = interpolated_rigid(160.0)
FIXED_160 = {"model_b1": MODEL_160.b1, "model_a2": MODEL_160.a2, "model_a3": MODEL_160.a3}


def thesis(payload_g: int):
    return next(m for m in thesis_models() if m.payload_g == payload_g)


@pytest.mark.parametrize(
    ("gains", "message"),
    [
        ({"model_b1": 4.0}, "model_a2, model_a3 missing"),
        ({**FIXED_160, "model_b1": -1.0}, "gain model_b1 must be positive and finite"),
        ({**FIXED_160, "model_a3": math.inf}, "gain model_a3 must be"),
        ({**FIXED_160, "model_a2": "fast"}, "gain model_a2 must be a number or null"),
        ({"shaper_hz": 80.0}, "gain shaper_hz must be in 2..40 Hz"),
        ({"shaper_hz": math.nan}, "gain shaper_hz must be finite"),
        ({"shaper_damping": 0.9}, "gain shaper_damping must be in 0..0.5"),
        ({"shaper_hz": 8.56, "shaper_damping": 0.05}, "gain shaper_hz: the zvd shaper"),
    ],
)
def test_the_fixed_model_gains_are_checked_with_a_message_naming_the_gain(gains, message):
    with pytest.raises(ValueError, match=message):
        build_controller("scheduled", gains)


def test_the_api_accepts_the_fixed_model_as_numbers_or_null_and_keeps_it_off_the_sliders():
    """The model is three nullable gains (no slider: no default number); the shaper's mode
    is two sliders with the issue-12 defaults."""
    checked_gains("scheduled", {"model_b1": None, "model_a2": None, "model_a3": None})
    checked_gains("scheduled", {**FIXED_160, "shaper_hz": 8.5, "shaper_damping": 0.04})
    with pytest.raises(InvalidInput, match=r"must be in 0.01..100") as raised:
        checked_gains("scheduled", {**FIXED_160, "model_b1": 1000.0})
    assert raised.value.field == "model_b1"
    sliders = next(c for c in catalogue() if c["type"] == "scheduled")["gains"]
    assert not {"model_b1", "model_a2", "model_a3"} & set(sliders)
    assert sliders["shaper_hz"]["default"] == 8.0 and sliders["shaper_damping"]["default"] == 0.05


def test_a_fixed_model_equal_to_the_estimate_makes_the_same_move():
    """150 g, 100 deg: fixing the model to the G_R of the candidate the estimate picks
    (150 g here) gives the same move, tick for tick, with no payload estimate (NaN).
    Without the take-up (takeup_s 0; a fixed model's take-up lasts its full time, the
    estimate's ends on the flank's hit), so without backlash (no gap for it to close)."""

    def run(gains: dict) -> tuple:
        controller = build_controller(
            "scheduled", {**gains, "takeup_s": 0.0}, model=payload_model(150)
        )
        plant = Plant(payload_model(150), options=PlantOptions(backlash=False), seed=0)
        return controller, simulate(plant, controller, Reference("step", 100.0), 2.5)

    estimated, a = run({})
    picked = interpolated_rigid(estimated.payload_estimate_g)
    fixed, b = run({"model_b1": picked.b1, "model_a2": picked.a2, "model_a3": picked.a3})
    assert estimated.payload_estimate_g == 150.0 and math.isnan(fixed.payload_estimate_g)
    assert math.isnan(fixed.terms[5])
    assert fixed._n_move == estimated._n_move > 0
    np.testing.assert_array_equal(a.effort, b.effort)
    np.testing.assert_array_equal(a.angle, b.angle)


def test_a_fixed_models_take_up_lasts_its_full_time():
    """The estimate's take-up ends when the motor hits the flank; a fixed model's lasts
    takeup_s, so its move starts when the model predicts wherever the motor rests."""
    starts = {}
    for label, gains in (("estimated", None), ("fixed", FIXED_160)):
        controller = build_controller("scheduled", gains, model=payload_model(150))
        plant = Plant(payload_model(150), options=PlantOptions(), seed=0)
        phases = []
        sample = np.zeros(5)
        sample[0] = math.radians(100.0)
        for _ in range(200):
            sample[1:] = plant.measured
            plant.step(controller.step(sample))
            phases.append(controller.phase)
        starts[label] = phases.index(2) + 1  # ticks of take-up current (ESTIMATE next)
    assert starts["fixed"] == math.ceil(0.2 / 0.003)
    assert starts["estimated"] < starts["fixed"]


def test_the_fixed_models_step_keeps_nothing_outside_the_planning_tick():
    controller = build_controller("scheduled", FIXED_160)
    sample = new_sample()
    sample[0] = math.radians(100.0)
    for _ in range(160):  # take-up and the estimate window: the move is planned
        controller.step(sample)
    assert controller.phase == MOVE
    assert_steps_keep_nothing(controller, sample)


def test_a_new_model_mid_move_ends_the_move_in_the_hold_law():
    """set_gains with a different model rebuilds the plan's buffers: the move is dropped and
    the hold law regulates the target (no stale plan replayed)."""
    controller = build_controller("scheduled", FIXED_160)
    sample = new_sample()
    sample[0] = math.radians(100.0)
    for _ in range(160):
        controller.step(sample)
    assert controller.phase == MOVE
    other = interpolated_rigid(300.0)
    gains = dataclasses.replace(
        controller.gains, model_b1=other.b1, model_a2=other.a2, model_a3=other.a3
    )
    controller.set_gains(gains)
    assert controller.phase == HOLD and controller.fixed_model.rigid.b1 == other.b1
    assert controller.scheduled_pd() == (6.0, 4.0)  # 300 g's b1 < 75 g's: unscaled
    light = interpolated_rigid(0.0)
    controller.set_gains(
        dataclasses.replace(gains, model_b1=light.b1, model_a2=light.a2, model_a3=light.a3)
    )
    scale = PAYLOADS[75].rigid.b1 / light.b1  # the hold at once on the new model's b1
    assert controller.scheduled_pd() == pytest.approx((6.0 * scale, 4.0 * scale))
    assert math.isfinite(controller.step(sample))


def test_the_shaper_is_put_on_the_first_base_mode_off_the_grids_holes():
    """The first base mode (75 g: 8.5 Hz, 0.0394); a mode in one of the ZVD grid's holes
    (8.56 Hz at 0.05) is moved to the nearest frequency the grid shapes (within 0.05 Hz)."""
    assert shaped_mode(thesis(75)) == (8.5, 0.0394)
    model = thesis(0).model
    holed = dataclasses.replace(
        thesis(0),
        model=PayloadModel(
            0, model.rigid, (Mode(22.0, 0.3, 0.05, "x"), Mode(8.56, 0.3, 0.05, "x")), ()
        ),
    )
    hz, damping = shaped_mode(holed)
    assert damping == 0.05 and hz != 8.56 and abs(hz - 8.56) <= 0.05
    build_controller("scheduled", {"shaper_hz": hz, "shaper_damping": damping})


def test_a_model_outside_the_gain_ranges_is_refused_naming_the_gain():
    model = thesis(0)
    bad = dataclasses.replace(
        model,
        model=dataclasses.replace(model.model, rigid=RigidBody(500.0, 4.0, 4.0, "bad")),
    )
    with pytest.raises(InvalidInput) as raised:
        design_controller(bad)
    assert raised.value.field == "controller.gains.model_b1"


@pytest.fixture(scope="module")
def verified():
    """Each thesis model as the identified one: the designed controller, its prediction and
    a 100 deg verification run on the default simulator (noise on, seed 1)."""
    out = {}
    for payload_g in (75, 150, 380):
        model = thesis(payload_g)
        design = design_controller(model)
        duration = verification_duration_s(model, 100.0)
        predicted = predict_run(model, design["type"], design["gains"], 100.0, duration)
        built = build_controller(design["type"], design["gains"], model=model.model)
        plant = Plant(payload_model(payload_g), options=PlantOptions(), seed=1)
        measured = simulate(plant, built, Reference("step", 100.0), duration)
        out[payload_g] = design, predicted, built, measured
    return out


@pytest.mark.parametrize("payload_g", [75, 150, 380])
def test_the_designed_controller_meets_the_settle_target(payload_g, verified):
    """The verification run meets the benchmark's settle target (+-1 deg within
    1.34 x the time-optimal move). Measured (seeds 1-3): 1.12, 1.13, 1.17 x; the issue-12
    default scheduled 1.13, 1.15, 1.37 x (mean; 1.76 at 380 g seed 2)."""
    design, _, built, measured = verified[payload_g]
    assert design["type"] == "scheduled"
    rigid = payload_model(payload_g).rigid
    gains = design["gains"]
    assert (gains["model_b1"], gains["model_a2"], gains["model_a3"]) == (
        rigid.b1,
        rigid.a2,
        rigid.a3,
    )
    assert gains["coulomb_a"] == gains["hold_friction_a"] == 0.22
    assert design["preflight"]["verdict"] == "stable"
    metrics = benchmark_metrics(
        measured, built, payload_model(payload_g), 100.0, linear=NOT_ANALYSED
    )
    assert metrics["settle_ratio_to_optimal"] <= SETTLE_RATIO_TARGET
    assert abs(metrics["final_error_deg"]) <= 0.5


@pytest.mark.parametrize("payload_g", [75, 150, 380])
def test_the_prediction_agrees_with_the_noisy_run(payload_g, verified):
    """Predicted (no noise, no A/D) vs measured angle RMS <= 2 deg. Measured: 0.07-0.10."""
    _, predicted, _, measured = verified[payload_g]
    result = agreement(predicted, measured)
    assert result["within_target"] and result["angle_rms_deg"] <= 0.5
    assert result["angle_max_deg"] >= result["angle_rms_deg"]


def test_the_prediction_starts_where_the_run_started():
    model = thesis(150)
    design = design_controller(model)
    start = math.radians(-1.5)
    predicted = predict_run(model, design["type"], design["gains"], 30.0, 0.3, start)
    assert predicted.angle[0] == pytest.approx(start, abs=1e-9)
    assert np.all(predicted.reference == math.radians(30.0))


def signals(t, angle):
    t = np.asarray(t, dtype=float)
    zero = np.zeros_like(t)
    return Signals(t, zero, np.radians(np.asarray(angle, dtype=float)), zero, zero, zero, zero)


def test_agreement_arithmetic_on_constructed_signals():
    """RMS and max of the angle difference over the ticks both runs cover (the measured one
    two ticks longer); a difference of 3 deg on a quarter of the ticks: RMS 1.5 deg."""
    t = np.arange(8) * 0.003
    predicted = signals(t, np.zeros(8))
    measured = signals(np.arange(10) * 0.003, [3.0, 3.0, 0, 0, 0, 0, 0, 0, 50.0, 50.0])
    result = agreement(predicted, measured)
    assert result["angle_rms_deg"] == pytest.approx(1.5)
    assert result["angle_max_deg"] == pytest.approx(3.0)
    assert result["within_target"] is True
    far = agreement(predicted, signals(t, np.full(8, AGREEMENT_TARGET_DEG + 0.1)))
    assert far["within_target"] is False
    # measured a few ticks shorter: only the shared ticks count
    assert agreement(predicted, signals(t[:6], np.full(6, 1.0)))["angle_rms_deg"] == pytest.approx(
        1.0
    )
    with pytest.raises(ValueError, match="share fewer than two ticks"):
        agreement(predicted, signals(t + 1.0, np.zeros(8)))
    with pytest.raises(ValueError, match="measured signals must be finite"):
        agreement(predicted, signals(t, [math.nan] * 8))


def test_the_verification_lasts_the_optimal_move_plus_the_margin():
    model = thesis(380)
    optimal = time_optimal_move(model.model, math.radians(100.0)).duration_s
    assert verification_duration_s(model, 100.0) == pytest.approx(optimal + 2.5)
    assert verification_duration_s(thesis(0), 5.0) == 3.0
