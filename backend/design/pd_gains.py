"""Global PD gain search of Sec 3.1 (Eq 3-1, Figures 3-1 … 3-4): F = IAE + penalty.

Each (kp, kd) of a grid is one closed-loop step response on the batch simulator. A run
is infeasible, and F takes a high value, when the commanded current exceeds the limit
(5 A: for a 100 deg step kp <= 5 / 1.745 = 2.9, the first tick's effort), the overshoot
exceeds 35 %, or the angle has not settled (2 % band) within `settle_limit_s` (10 s).
The commanded effort is recorded unclipped so that its peak is seen; the plant clamps it.
"""

from __future__ import annotations

from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from backend.control.base import ANGLE, REFERENCE, SPEED
from backend.simulation.metrics import BatchMetrics
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate_batch
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S, PayloadModel, payload_model
from hardware.plant import BatchPlant, PlantOptions

MAX_OVERSHOOT = 0.35
SETTLE_LIMIT_S = 10.0
PENALTY = 10.0
"""Added to F per violated constraint [rad s]: far above any feasible IAE of a 100 deg step."""
CHUNK = 500
"""Runs simulated together (memory: the batch keeps every signal of every run)."""

LINEAR = PlantOptions(friction=False, backlash=False, noise=False, quantisation=False)
"""The identified linear model alone, as the thesis's optimisation used it."""
NONLINEAR = PlantOptions()
"""Friction, backlash, sensor noise and A/D: the full simulator."""


class BatchPD:
    """u = kp (r - theta) - kd omega for N plants at once, unclipped."""

    def __init__(self, kp: np.ndarray, kd: np.ndarray) -> None:
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self._u = np.empty_like(self.kp)

    def __call__(self, samples: np.ndarray) -> np.ndarray:
        u = self._u
        np.subtract(samples[:, REFERENCE], samples[:, ANGLE], out=u)
        u *= self.kp
        u -= self.kd * samples[:, SPEED]
        return u


@dataclass(frozen=True)
class PDOptimum:
    kp: float
    kd: float
    iae: float
    peak_current_a: float
    overshoot: float
    settling_time_s: float


@dataclass(frozen=True)
class PDSurface:
    """F and the metrics on the grid, each shaped (len(kp), len(kd)); `best` is the
    global feasible minimum, None if no point is feasible."""

    kp: np.ndarray
    kd: np.ndarray
    cost: np.ndarray
    iae: np.ndarray
    peak_current_a: np.ndarray
    overshoot: np.ndarray
    settling_time_s: np.ndarray
    feasible: np.ndarray
    best: PDOptimum | None


def _metrics(args: tuple) -> BatchMetrics:
    model, options, step_deg, duration_s, dt, kp, kd, seed = args
    plant = BatchPlant([model] * len(kp), dt, options, seed)
    return simulate_batch(plant, BatchPD(kp, kd), Reference("step", step_deg), duration_s).metrics


def gain_axis(maximum: float, points: int) -> np.ndarray:
    """One gain axis of the search: `points` values evenly spaced from maximum / points."""
    return np.linspace(maximum / points, maximum, points)


def optimise_pd(
    model: PayloadModel | None = None,
    step_deg: float = 100.0,
    kp: np.ndarray | None = None,
    kd: np.ndarray | None = None,
    options: PlantOptions = NONLINEAR,
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
    duration_s: float = SETTLE_LIMIT_S,
    dt: float = SAMPLE_PERIOD_S,
    seed: int = 0,
    workers: int = 1,
    executor: Executor | None = None,
) -> PDSurface:
    """F = IAE + penalties over the kp x kd grid (defaults `gain_axis` up to 5 A/rad and
    3 A s/rad, 50 each: `flexlab design pd`'s) for a step of `step_deg` on `model` (0 g);
    `workers` > 1 uses a process pool, `executor` (`backend.simulation.executor`: the local
    pool or a Dask cluster) any executor: the same chunks and seeds, the same surface."""
    model = payload_model(0) if model is None else model
    kp = gain_axis(5.0, 50) if kp is None else np.asarray(kp, dtype=float)
    kd = gain_axis(3.0, 50) if kd is None else np.asarray(kd, dtype=float)
    if step_deg == 0.0:
        raise ValueError("step_deg must be non-zero")
    options = replace(options, current_limit_a=current_limit_a)
    KP, KD = (a.ravel() for a in np.meshgrid(kp, kd, indexing="ij"))
    jobs = [
        (model, options, step_deg, duration_s, dt, KP[i : i + CHUNK], KD[i : i + CHUNK], seed + i)
        for i in range(0, len(KP), CHUNK)
    ]
    if executor is not None:
        parts = list(executor.map(_metrics, jobs))
    elif workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            parts = list(pool.map(_metrics, jobs))
    else:
        parts = [_metrics(job) for job in jobs]
    shape = (len(kp), len(kd))

    def field(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts]).reshape(shape)

    iae, peak = field("iae"), field("peak_current_a")
    overshoot, settling = field("overshoot"), field("settling_time_s")
    violations = (
        (peak > current_limit_a * (1.0 + 1e-9)).astype(int)
        + (overshoot > MAX_OVERSHOOT)
        + ~(settling <= SETTLE_LIMIT_S)
    )
    feasible = violations == 0
    cost = iae + PENALTY * violations
    best = None
    if feasible.any():
        i, j = np.unravel_index(np.argmin(np.where(feasible, cost, np.inf)), shape)
        best = PDOptimum(
            float(kp[i]),
            float(kd[j]),
            float(iae[i, j]),
            float(peak[i, j]),
            float(overshoot[i, j]),
            float(settling[i, j]),
        )
    return PDSurface(kp, kd, cost, iae, peak, overshoot, settling, feasible, best)
