"""Closed-loop simulation: the loop the real-time worker runs, without the clock.

Each tick k (t = k dt): sample the sensors, compute the reference, run the controller,
record, hold the effort for one period. The recorded signals are the measured ones - what
the DAQ returns - so offline runs and rig runs are analysed alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from backend.control.base import (
    ANGLE,
    BASE_STRAIN,
    REFERENCE,
    SECOND_STRAIN,
    SPEED,
    Controller,
    new_sample,
)
from backend.simulation.metrics import BatchMetrics, Metrics, step_metrics
from backend.simulation.reference import Reference
from hardware.plant import BatchPlant, Plant

COLUMNS = ("t", "reference", "angle", "speed", "base_strain", "second_strain", "effort")
"""Column names of a run's signals (CSV header, JSON keys), SI units."""


@dataclass(frozen=True)
class Signals:
    """The recorded columns of a run (t has shape (T,), the others (T,) or (N, T))."""

    t: np.ndarray
    reference: np.ndarray
    angle: np.ndarray
    speed: np.ndarray
    base_strain: np.ndarray
    second_strain: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class SimulationResult(Signals):
    """Signals of one run, each of shape (T,), and its metrics."""

    metrics: Metrics

    def table(self) -> np.ndarray:
        """The signals as a (T, 7) array in `COLUMNS` order."""
        return np.column_stack([getattr(self, c) for c in COLUMNS])


@dataclass(frozen=True)
class BatchResult(Signals):
    """Signals of N runs, each of shape (N, T) except t, and their metrics."""

    metrics: BatchMetrics


def tick_times(duration_s: float, dt: float) -> np.ndarray:
    """Times of the ticks of a run of `duration_s`, both ends included."""
    if not 0.0 < duration_s < math.inf:
        raise ValueError(f"duration must be positive and finite, got {duration_s!r}")
    return np.arange(round(duration_s / dt) + 1) * dt


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    duration_s: float,
) -> SimulationResult:
    """Run one closed loop from the plant's current state for `duration_s`."""
    t = tick_times(duration_s, plant.dt)
    r = reference.samples(t)
    log = np.empty((len(t), 5))
    effort = np.empty(len(t))
    sample = new_sample()
    measured = plant.measured
    for k in range(len(t)):
        sample[REFERENCE] = r[k]
        sample[ANGLE : SECOND_STRAIN + 1] = measured
        u = controller.step(sample)
        log[k] = sample
        effort[k] = u
        plant.step(u)
    metrics = step_metrics(
        plant.dt, r, log[:, ANGLE], effort, log[:, BASE_STRAIN], log[:, SECOND_STRAIN]
    )[0]
    return SimulationResult(
        t,
        r,
        log[:, ANGLE],
        log[:, SPEED],
        log[:, BASE_STRAIN],
        log[:, SECOND_STRAIN],
        effort,
        metrics,
    )


BatchController = Callable[[np.ndarray], np.ndarray]
"""Maps samples (N, 5) in the order of `SAMPLE_FIELDS` to efforts (N,) [A]."""


def simulate_batch(
    plant: BatchPlant,
    controller: BatchController,
    reference: Reference,
    duration_s: float,
) -> BatchResult:
    """Run N closed loops together; the same tick sequence as `simulate`."""
    t = tick_times(duration_s, plant.dt)
    r = reference.samples(t)
    log = np.empty((len(t), plant.n, 5))
    effort = np.empty((len(t), plant.n))
    for k in range(len(t)):
        sample = log[k]
        sample[:, REFERENCE] = r[k]
        sample[:, ANGLE : SECOND_STRAIN + 1] = plant.measured
        effort[k] = controller(sample)
        plant.step(effort[k])
    signals = log.transpose(2, 1, 0)
    effort = effort.T
    ref = np.broadcast_to(r, effort.shape)
    metrics = step_metrics(
        plant.dt, ref, signals[ANGLE], effort, signals[BASE_STRAIN], signals[SECOND_STRAIN]
    )
    return BatchResult(
        t,
        ref,
        signals[ANGLE],
        signals[SPEED],
        signals[BASE_STRAIN],
        signals[SECOND_STRAIN],
        effort,
        metrics,
    )
