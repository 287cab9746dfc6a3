"""Digital twin: Twin.step µs per tick (compiled and in numpy calls), design s, allocation.

The step's median and p99 against the loop's 3 ms tick, on recorded PD steps of the 0 g
simulator; the same step written with numpy calls for comparison; design_twin's time for a
process's first and for a new model; the bytes 3000 steps keep and peak at."""

from __future__ import annotations

import math
import time
import tracemalloc

import numpy as np

from backend.control.base import new_sample
from backend.control.registry import build_controller
from backend.control.twin import SIGNAL_CHANNELS, Twin, design_twin
from hardware.params import FRICTION, SAMPLE_PERIOD_S, payload_model
from hardware.plant import Plant, PlantOptions

TICKS = 20_000


def _recorded(ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """Measured samples and applied currents of PD steps on the 0 g simulator (30 / 100 deg)."""
    plant = Plant(payload_model(0), SAMPLE_PERIOD_S, PlantOptions(), seed=1)
    pd = build_controller("pd")
    sample = new_sample()
    ys, us = np.zeros((ticks, 4)), np.zeros(ticks)
    for k in range(ticks):
        sample[0] = math.radians((30.0, 130.0, 30.0, -70.0)[(k // 1000) % 4])
        sample[1:] = plant.measured
        ys[k] = plant.measured
        us[k] = min(max(pd.step(sample), -5.0), 5.0)
        plant.step(us[k])
    return ys, us


class NumpyTwin:
    """The twin's step written with numpy calls on preallocated buffers (out=, in place),
    the scalar logic in Python: the alternative the compiled kernel is measured against."""

    def __init__(self, twin: Twin) -> None:
        d = twin.design
        self.d = d
        self.Ad, self.Bd, self.C, self.M = d.Ad, d.Bd, d.C, np.ascontiguousarray(d.M[:3])
        n = d.Ad.shape[0]
        self.x, self.xp, self.e, self.tmp = np.zeros(n), np.zeros(n), np.zeros(4), np.zeros(n)
        self.corr = np.zeros(3)
        self.ring = np.zeros((d.window_ticks, 3))
        self.sums, self.sq, self.rms = np.zeros(3), np.zeros(3), np.zeros(3)
        self.lp, self.z = np.zeros(3), np.zeros((3, 2))
        self.b = np.array(d.lowpass)
        self.channels = list(SIGNAL_CHANNELS)
        self.k = 0

    def step(self, y: np.ndarray, u: float) -> None:
        d, f = self.d, self.d.friction
        np.dot(self.C, self.xp, out=self.e)
        np.subtract(y, self.e, out=self.e)
        self.x[:] = self.xp
        np.dot(self.M[:, :1], self.e[:1], out=self.corr)
        self.x[:3] += self.corr
        speed = self.x[1]
        at_rest = abs(speed) < d.rest_speed
        if at_rest and abs(u) <= f.breakaway_a:
            ud = 0.0
        else:
            ud = u - f.kinetic_a * math.copysign(1.0, speed if not at_rest else u)
            ud -= f.viscous_a_per_rad_s * speed
        np.dot(self.Ad, self.x, out=self.xp)
        np.multiply(self.Bd, ud, out=self.tmp)
        self.xp += self.tmp
        b0, b1, b2, a1, a2 = self.b
        v = self.e[self.channels]
        w = b0 * v + self.z[:, 0]
        self.z[:, 0] = b1 * v - a1 * w + self.z[:, 1]
        self.z[:, 1] = b2 * v - a2 * w
        np.multiply(w, w, out=self.sq)
        self.sums += self.sq
        self.sums -= self.ring[self.k]
        self.ring[self.k] = self.sq
        self.k = (self.k + 1) % d.window_ticks
        np.sqrt(self.sums / d.window_ticks, out=self.rms)
        bool(np.any(self.rms > d.thresholds))


def _per_tick_us(step, ys: np.ndarray, us: np.ndarray) -> tuple[float, float]:
    """Median and p99 of one step's wall time [µs]."""
    times = np.zeros(len(us))
    clock = time.perf_counter_ns
    for k in range(len(us)):
        y, u = ys[k], float(us[k])
        start = clock()
        step(y, u)
        times[k] = clock() - start
    return float(np.median(times)) / 1e3, float(np.percentile(times, 99)) / 1e3


def _allocation(twin: Twin, y: np.ndarray) -> tuple[int, int]:
    """Net and peak bytes traced over 3000 steps."""
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    for _ in range(3000):
        twin.step(y, 0.4)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return after - before, peak - before


def run(ticks: int = TICKS) -> dict[str, float]:
    ys, us = _recorded(ticks)
    start = time.perf_counter()
    design = design_twin("thesis:0", payload_model(0), FRICTION)
    first_design_s = time.perf_counter() - start
    start = time.perf_counter()
    design_twin("thesis:380", payload_model(380), FRICTION)
    design_s = time.perf_counter() - start
    start = time.perf_counter()
    twin = Twin(design)
    construct_ms = (time.perf_counter() - start) * 1e3
    numba_p50, numba_p99 = _per_tick_us(twin.step, ys, us)
    twin.reset()
    numpy_twin = NumpyTwin(twin)
    numpy_p50, numpy_p99 = _per_tick_us(numpy_twin.step, ys, us)
    net, peak = _allocation(twin, ys[500])
    budget_us = SAMPLE_PERIOD_S * 1e6
    return {
        "step_us_p50": numba_p50,
        "step_us_p99": numba_p99,
        "step_share_of_tick_p99": numba_p99 / budget_us,
        "numpy_step_us_p50": numpy_p50,
        "numpy_step_us_p99": numpy_p99,
        "design_first_s": first_design_s,
        "design_new_model_s": design_s,
        "twin_construct_ms": construct_ms,
        "step_alloc_net_bytes_3000": float(net),
        "step_alloc_peak_bytes_3000": float(peak),
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:32s} {value:.4g}")
