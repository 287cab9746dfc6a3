"""Identification: stepped sine vs multisine (experiment and wall time, mode errors), fit costs."""

from __future__ import annotations

import time

from backend.identification.analysis import identify_friction, identify_rigid, identify_strain
from backend.identification.driver import run_plan
from backend.identification.plans import MultisinePlan, RampPlan, SquareWavePlan, algorithm_ii_plan
from hardware.params import payload_model
from hardware.plant import Plant


def _strain(name: str, plan, figures: dict) -> None:
    t0 = time.perf_counter()
    run = run_plan(plan, Plant(0, seed=3))  # the default simulator
    t1 = time.perf_counter()
    result = identify_strain(run, plan)
    t2 = time.perf_counter()
    model = payload_model(0)
    pairs = [
        (got, want)
        for fit, true in ((result.base, model.base_modes), (result.second, model.second_modes))
        for got, want in zip(fit.modes, true, strict=True)
    ]
    figures[f"{name}_experiment_s"] = result.experiment_s
    figures[f"{name}_delay_found"] = result.delay_samples
    figures[f"{name}_simulation_wall_s"] = t1 - t0
    figures[f"{name}_analysis_wall_s"] = t2 - t1
    figures[f"{name}_max_frequency_error_pct"] = 100 * max(
        abs(g.frequency_hz / w.frequency_hz - 1) for g, w in pairs
    )
    figures[f"{name}_max_damping_error_pct"] = 100 * max(
        abs(g.damping / w.damping - 1) for g, w in pairs
    )


def run() -> dict:
    figures: dict = {}
    _strain("stepped_sine", algorithm_ii_plan(), figures)
    _strain("multisine", MultisinePlan(), figures)
    figures["multisine_time_fraction"] = (
        figures["multisine_experiment_s"] / figures["stepped_sine_experiment_s"]
    )
    run_i = run_plan(SquareWavePlan(), Plant(0, seed=1))
    t0 = time.perf_counter()
    identify_rigid(run_i)
    figures["algorithm_i_analysis_wall_s"] = time.perf_counter() - t0
    ramps = run_plan(RampPlan(), Plant(0, seed=5))
    t0 = time.perf_counter()
    identify_friction(ramps)
    figures["friction_analysis_wall_s"] = time.perf_counter() - t0
    return figures
