"""Plant simulator speed: one run, per-tick cost, a 1000-run batch, python-control side by side."""

from __future__ import annotations

import time

import control
import numpy as np

from backend.control.pd import PD, PDGains
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate, simulate_batch
from hardware.linear import linear_plant
from hardware.params import payload_model
from hardware.plant import BatchPlant, Plant, PlantOptions

DT = 0.003
DURATION_S = 10.0
STEP = Reference("step", 100.0)


def _best_of(fn, repeats):
    """Median wall time of `repeats` calls, and the last result."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), result


def _python_control_run(kp: float, kd: float) -> np.ndarray:
    """The same linear plant + PD loop as an interconnection simulated by python-control:
    its outputs angle, speed, base and second strain, (4, T)."""
    plant = control.c2d(linear_plant(payload_model(0)).sys(), DT, "zoh")
    plant = control.ss(plant, inputs=["u"], outputs=["angle", "speed", "base", "second"], name="p")
    pd = control.nlsys(
        None,
        lambda t, x, u, params: [np.clip(kp * (u[0] - u[1]) - kd * u[2], -5.0, 5.0)],
        inputs=["r", "angle", "speed"],
        outputs=["u"],
        dt=DT,
        name="pd",
    )
    outputs = ["p.angle", "p.speed", "p.base", "p.second"]
    loop = control.interconnect([plant, pd], inplist=["pd.r"], outlist=outputs)
    t = np.arange(round(DURATION_S / DT) + 1) * DT
    resp = control.input_output_response(loop, t, np.full(len(t), STEP.amplitude_rad))
    return resp.outputs


def run() -> dict:
    full = Plant(0)
    controller = PD(PDGains(2.9, 1.4))

    def one_run():
        full.reset()
        controller.reset()
        return simulate(full, controller, STEP, DURATION_S)

    one_run()  # compile
    run_s, _ = _best_of(one_run, 7)

    plant = Plant(0)
    n_ticks = 20_000
    start = time.perf_counter()
    for k in range(n_ticks):
        plant.step(2.0 if (k // 300) % 2 else -2.0)
    tick_us = (time.perf_counter() - start) / n_ticks * 1e6

    n_runs = 1000
    kp = np.linspace(1.0, 3.0, n_runs)
    kd = np.linspace(0.5, 1.5, n_runs)

    def batch_pd(s):
        return np.clip(kp * (s[:, 0] - s[:, 1]) - kd * s[:, 2], -5.0, 5.0)

    def batch_run():
        return simulate_batch(BatchPlant([0] * n_runs, seeds=0), batch_pd, STEP, DURATION_S)

    batch_s, _ = _best_of(batch_run, 1)

    linear = PlantOptions(friction=False, backlash=False, noise=False, quantisation=False)
    ours_s, ours = _best_of(
        lambda: simulate(Plant(0, options=linear), PD(PDGains(1.3, 0.62)), STEP, DURATION_S), 5
    )
    theirs_s, theirs = _best_of(lambda: _python_control_run(1.3, 0.62), 1)
    channels = ("angle", "speed", "base_strain", "second_strain")
    difference = {
        name: float(np.max(np.abs(getattr(ours, name) - theirs[k])))
        for k, name in enumerate(channels)
    }
    return {
        "one_10s_run_all_nonlinear_ms": run_s * 1e3,
        "faster_than_real_time_x": DURATION_S / run_s,
        "plant_step_us_per_tick": tick_us,
        "batch_1000_runs_10s_s": batch_s,
        "linear_pd_run_flexlab_ms": ours_s * 1e3,
        "linear_pd_run_python_control_ms": theirs_s * 1e3,
        "speedup_vs_python_control_x": theirs_s / ours_s,
        "max_angle_difference_vs_python_control_rad": difference["angle"],
        "max_difference_vs_python_control_any_output": max(difference.values()),
    }
