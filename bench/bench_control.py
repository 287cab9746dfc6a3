"""Controller step cost (µs, budget 20 each), the pre-flight's cost (ms, budget 50 fresh)
and the 50 x 50 PD gain surface (10 s runs)."""

from __future__ import annotations

import os
import time

import numpy as np

from backend.app.controllers import default_gains
from backend.app.preflight import preflight
from backend.control.lqr import LQR
from backend.control.registry import CONTROLLERS, build_controller
from backend.design.pd_gains import LINEAR, NONLINEAR, optimise_pd
from hardware.params import payload_model

STEPS = 20_000
CASES = {
    "pd": ("pd", {}),
    "pid": ("pid", {}),
    "pidp": ("pidp", {}),
    "pidp_no_lpf": ("pidp", {"lpf_hz": None}),
    "pidp_dither": ("pidp", {"dither_a": 0.35}),
    "lqr": ("lqr", {}),
    "vssmc": ("vssmc", {}),
}


def _step_us(controller, samples: np.ndarray, repeats: int = 5) -> float:
    """Median over `repeats` of the mean wall time of one step, in µs."""
    step = controller.step
    times = []
    for _ in range(repeats):
        controller.reset()
        start = time.perf_counter()
        for s in samples:
            step(s)
        times.append((time.perf_counter() - start) / len(samples))
    return float(np.median(times)) * 1e6


def _surface(options) -> tuple[float, object]:
    start = time.perf_counter()
    surface = optimise_pd(options=options, workers=min(2, os.cpu_count() or 1))
    return time.perf_counter() - start, surface.best


def _preflight_ms(name: str) -> tuple[float, float, float]:
    """The pre-flight of fresh gains (fastest of five; the gate, then with margins) and of
    the same gains again (from the cache), in ms."""
    model = payload_model(0)
    costs: dict[bool, list[float]] = {False: [], True: []}
    for margins in (False, True):
        for n in range(5):
            gains = {**default_gains(name), "dither_hz": 11.0 + n + 0.1 * margins}
            start = time.perf_counter()
            preflight(name, gains, model, "thesis:0", margins=margins)
            costs[margins].append(time.perf_counter() - start)
    start = time.perf_counter()
    preflight(name, gains, model, "thesis:0", margins=True)
    cached = time.perf_counter() - start
    return min(costs[False]) * 1e3, min(costs[True]) * 1e3, cached * 1e3


def run() -> dict:
    rng = np.random.default_rng(0)
    samples = list(rng.normal(scale=[1.0, 1.0, 2.0, 0.5, 0.5], size=(STEPS, 5)))
    figures: dict = {}
    for key, (name, gains) in CASES.items():
        figures[f"step_us_{key}"] = _step_us(build_controller(name, gains), samples)
    for observer in ("difference", "kalman"):
        figures[f"step_us_lqr_{observer}"] = _step_us(LQR(observer=observer), samples)
    figures["step_us_max"] = max(v for k, v in figures.items() if k.startswith("step_us_"))
    for name in CONTROLLERS:
        gate, full, cached = _preflight_ms(name)
        figures[f"preflight_gate_ms_{name}"] = gate
        figures[f"preflight_margins_ms_{name}"] = full
        figures[f"preflight_cached_ms_{name}"] = cached
    for label, options in (("linear", LINEAR), ("nonlinear", NONLINEAR)):
        seconds, best = _surface(options)
        figures[f"pd_surface_50x50_{label}_s"] = seconds
        figures[f"pd_optimum_{label}_kp"] = best.kp
        figures[f"pd_optimum_{label}_kd"] = best.kd
        figures[f"pd_optimum_{label}_iae"] = best.iae
    return figures
