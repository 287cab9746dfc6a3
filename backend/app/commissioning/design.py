"""The commissioning's design step: the controller for an identified model, and
that model's prediction of the verification run.

`design_controller` is the benchmark's best design (the scheduled fast move) set on
the identified model instead of the thesis's: the move planned on the identified G_R
(`model_b1`, `model_a2`, `model_a3`: no payload estimate), kp and kd scheduled on its b1,
the ZVD shaper on the identified first mode (`shaped_mode`), the identified kinetic friction
fed forward and held against, and the identified viscous term; then the pre-flight verdict
of that controller on the model (`backend.app.preflight`).

`predict_run` is what the model says the verification run will measure: a simulator of the
identified linear model with its friction and the default backlash and gear model, no noise
and no A/D quantisation, the same controller built by the registry and the same absolute
step reference, from the angle the run started at. `agreement` compares it with the
measured run.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from backend.app.controllers import full_gains
from backend.app.plant_models import PlantModel
from backend.app.preflight import preflight
from backend.control.registry import build_controller
from backend.control.scheduled import MAX_SHAPER_DAMPING, SHAPER_HZ_RANGE
from backend.design.shaping import design_shaper
from backend.design.time_optimal import time_optimal_move
from backend.simulation.reference import Reference
from backend.simulation.runner import Signals, simulate
from hardware.params import SAMPLE_PERIOD_S, Mode
from hardware.plant import Plant, PlantOptions

DESIGNED_CONTROLLER = "scheduled"
AGREEMENT_TARGET_DEG = 2.0
"""Predicted vs measured angle RMS difference <= 2 deg over the verification run."""
VERIFY_MARGIN_S = 2.5
"""The verification run lasts the time-optimal move plus this (settling within 1.34 x the
move, then the residual vibration and the final error judged over the rest)."""
MIN_VERIFY_S = 3.0
SHAPE_STEP_HZ = 0.005
SHAPE_SEARCH_HZ = 0.2


def shaped_mode(model: PlantModel) -> tuple[float, float]:
    """The mode the move's shaper cancels: the model's first (lowest) base-strain mode,
    clamped to the shaper's range (`SHAPER_HZ_RANGE`, damping 0..`MAX_SHAPER_DAMPING`); the
    shaper's default (8 Hz, 0.05) when the model has no base mode."""
    modes = model.model.base_modes or model.model.second_modes
    if not modes:
        return 8.0, 0.05
    first: Mode = min(modes, key=lambda m: m.frequency_hz)
    low, high = SHAPER_HZ_RANGE
    damping = float(min(max(first.damping, 0.0), MAX_SHAPER_DAMPING))
    return shapeable_hz(min(max(first.frequency_hz, low), high), damping), damping


def shapeable_hz(hz: float, damping: float, dt: float = SAMPLE_PERIOD_S) -> float:
    """`hz`, or the nearest frequency (in `SHAPE_STEP_HZ` steps, within `SHAPE_SEARCH_HZ`)
    whose ZVD the sample grid can realise: where a textbook impulse falls on a tick the
    grid's amplitudes turn negative, 0.01-0.05 Hz wide holes (8.55-8.56 Hz at damping 0.05)
    far inside ZVD's robust band (+-17 %)."""
    for k in range(round(SHAPE_SEARCH_HZ / SHAPE_STEP_HZ) + 1):
        for candidate in (hz + k * SHAPE_STEP_HZ, hz - k * SHAPE_STEP_HZ):
            try:
                design_shaper("zvd", [(2.0 * math.pi * candidate, damping)], dt)
            except ValueError:
                continue
            return float(candidate)
    raise ValueError(f"no ZVD shaper within {SHAPE_SEARCH_HZ:g} Hz of {hz:g} Hz on this grid")


def designed_gains(model: PlantModel) -> dict[str, float]:
    """The scheduled move's gains for `model` (the rest are the issue-12 defaults)."""
    rigid, friction = model.model.rigid, model.friction
    hz, damping = shaped_mode(model)
    return {
        "model_b1": float(rigid.b1),
        "model_a2": float(rigid.a2),
        "model_a3": float(rigid.a3),
        "shaper_hz": hz,
        "shaper_damping": damping,
        "coulomb_a": float(friction.kinetic_a),
        "hold_friction_a": float(friction.kinetic_a),
        "viscous_a_per_rad_s": float(friction.viscous_a_per_rad_s),
    }


def design_controller(model: PlantModel) -> dict[str, Any]:
    """{"type": "scheduled", "gains": {...every gain...}, "preflight": Verdict.public()}
    designed on `model`; the gains are what a run request or a controller selection takes.
    InvalidInput (naming the gain) when the identified model gives a gain out of range."""
    gains = full_gains(DESIGNED_CONTROLLER, designed_gains(model), "controller.gains.")
    verdict = preflight(DESIGNED_CONTROLLER, gains, model.model, model.id)
    return {"type": DESIGNED_CONTROLLER, "gains": gains, "preflight": verdict.public()}


def prediction_options(model: PlantModel) -> PlantOptions:
    """The simulator of the model's prediction: its friction, the default backlash and gear
    model, no sensor noise, no A/D quantisation."""
    return PlantOptions(noise=False, quantisation=False, friction_params=model.friction)


def predict_run(
    model: PlantModel,
    controller: str,
    gains: dict[str, Any],
    step_deg: float,
    duration_s: float,
    start_angle_rad: float = 0.0,
    dt: float = SAMPLE_PERIOD_S,
) -> Signals:
    """The model's prediction of the verification run: `controller` with `gains` (built by
    the registry on the model) stepping to `step_deg` (the absolute reference of a run) for
    `duration_s` from rest at `start_angle_rad`."""
    if not math.isfinite(step_deg) or step_deg == 0.0:
        raise ValueError(f"step_deg must be finite and non-zero, got {step_deg!r}")
    if not math.isfinite(start_angle_rad):
        raise ValueError(f"start_angle_rad must be finite, got {start_angle_rad!r}")
    built = build_controller(controller, gains, model=model.model, dt=dt)
    plant = Plant(model.model, dt=dt, options=prediction_options(model))
    plant.reset(start_angle_rad)
    result = simulate(plant, built, Reference("step", step_deg), duration_s)
    return Signals(
        result.t,
        result.reference,
        result.angle,
        result.speed,
        result.base_strain,
        result.second_strain,
        result.effort,
    )


def agreement(predicted: Signals, measured: Signals) -> dict[str, Any]:
    """The angle's difference between the prediction and the measured run over the time
    both cover (the measured angle interpolated onto the predicted ticks: a run may be a few
    ticks longer or shorter): {angle_rms_deg, angle_max_deg, within_target (rms <= 2 deg)}."""
    for name, s in (("predicted", predicted), ("measured", measured)):
        t, angle = np.asarray(s.t, dtype=float), np.asarray(s.angle, dtype=float)
        if t.ndim != 1 or angle.shape != t.shape or len(t) < 2:
            raise ValueError(f"{name} signals need 1-D t and angle of one length >= 2")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(angle))):
            raise ValueError(f"{name} signals must be finite")
        if not np.all(np.diff(t) > 0.0):
            raise ValueError(f"{name} t must increase")
    t_p, t_m = np.asarray(predicted.t, dtype=float), np.asarray(measured.t, dtype=float)
    inside = (t_p >= t_m[0]) & (t_p <= t_m[-1])
    if np.count_nonzero(inside) < 2:
        raise ValueError("predicted and measured signals share fewer than two ticks")
    measured_angle = np.interp(t_p[inside], t_m, np.asarray(measured.angle, dtype=float))
    difference = np.degrees(np.asarray(predicted.angle, dtype=float)[inside] - measured_angle)
    rms = float(np.sqrt(np.mean(difference**2)))
    return {
        "angle_rms_deg": rms,
        "angle_max_deg": float(np.max(np.abs(difference))),
        "within_target": rms <= AGREEMENT_TARGET_DEG,
    }


def verification_duration_s(model: PlantModel, step_deg: float) -> float:
    """The verification run's length: the time-optimal move of `step_deg` on the model's
    G_R plus `VERIFY_MARGIN_S`, at least `MIN_VERIFY_S`."""
    optimal = time_optimal_move(model.model, math.radians(step_deg)).duration_s
    return max(MIN_VERIFY_S, optimal + VERIFY_MARGIN_S)
