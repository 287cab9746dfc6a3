"""The physical limit of a move: the time-optimal rest-to-rest step of G_R under |u| <= U.

G_R = b1 / (s (s^2 + a2 s + a3)) (Eq 2-4 ... 2-9) has real poles 0, p1, p2, so by
Pontryagin's principle (Feldbaum's n - 1 switchings theorem) the minimum-time control is
bang-bang with at most two switches. Rest to rest in the positive direction it is +U on
[0, t1), -U on [t1, t2), +U on [t2, t_f): accelerate, brake, and a last push that brings the
lagging acceleration state to zero as the speed reaches it. The three end conditions
(angle = step, speed = 0, acceleration = 0) fix t1, t2 and t_f; each interval is propagated
exactly (the matrix exponential of the ZOH-augmented system), and the times solved by
least squares. tests/test_time_optimal.py checks the result independently: a fine-grid
simulation of the bang-bang input through python-control, and a linear programme that
finds no |u| <= U input reaching the target sooner on a 1 ms grid.

The flexible modes are not in G_R: this is the limit of the rigid body, the bound the
benchmark's settling times are compared with (issue 12).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from hardware.linear import RIGID_STATES, linear_plant
from hardware.params import MOTOR_CURRENT_LIMIT_A, PayloadModel, payload_model

RESIDUAL_TOL = 1e-9
"""Largest end-state error [rad, rad/s, rad/s^2] a solution may leave."""


@dataclass(frozen=True)
class TimeOptimalMove:
    """The bang-bang move: +U until t1, -U until t2, +U until duration_s (signs flip for a
    negative step)."""

    step_rad: float
    current_a: float
    switch_times_s: tuple[float, float]
    duration_s: float

    def current(self, t: np.ndarray) -> np.ndarray:
        """The optimal current [A] at times t [s] (0 after the move)."""
        t1, t2 = self.switch_times_s
        sign = math.copysign(1.0, self.step_rad) * self.current_a
        u = np.where(t < t1, sign, np.where(t < t2, -sign, sign))
        return np.where((t >= 0.0) & (t < self.duration_s), u, 0.0)


def rigid_state_space(model: PayloadModel) -> tuple[np.ndarray, np.ndarray]:
    """A, B of G_R in the states (theta, omega, alpha): the rigid block of `linear_plant`."""
    lin = linear_plant(model)
    return lin.A[:RIGID_STATES, :RIGID_STATES], lin.B[:RIGID_STATES, 0]


def _propagate(A: np.ndarray, B: np.ndarray, x: np.ndarray, u: float, h: float) -> np.ndarray:
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:3, :3] @ x + E[:3, 3] * u


def _end_state(A: np.ndarray, B: np.ndarray, durations: np.ndarray, u: float) -> np.ndarray:
    x = np.zeros(3)
    for h, sign in zip(durations, (1.0, -1.0, 1.0), strict=True):
        x = _propagate(A, B, x, sign * u, h)
    return x


def time_optimal_move(
    model: PayloadModel | int,
    step_rad: float,
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
) -> TimeOptimalMove:
    """The minimum-time rest-to-rest move of `step_rad` on `model`'s G_R under |u| <= limit."""
    if not math.isfinite(step_rad) or step_rad == 0.0:
        raise ValueError(f"step_rad must be finite and non-zero, got {step_rad!r}")
    if not 0.0 < current_limit_a < math.inf:
        raise ValueError(f"current_limit_a must be positive and finite, got {current_limit_a!r}")
    model = model if isinstance(model, PayloadModel) else payload_model(model)
    A, B = rigid_state_space(model)
    target = np.array([abs(step_rad), 0.0, 0.0])
    # A first guess from the rigid body's final speed b1 U / a3: accelerate, brake, push.
    coast = abs(step_rad) / (model.rigid.b1 * current_limit_a / model.rigid.a3)
    guess = np.array([0.45, 0.45, 0.1]) * max(coast, 0.1)
    solution = scipy.optimize.least_squares(
        lambda z: _end_state(A, B, np.abs(z), current_limit_a) - target,
        guess,
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
    )
    durations = np.abs(solution.x)
    error = float(np.max(np.abs(solution.fun)))
    if error > RESIDUAL_TOL or np.any(durations <= 0.0):
        raise RuntimeError(f"no bang-bang move found (end-state error {error:.3g})")
    t1, t2, tf = np.cumsum(durations)
    return TimeOptimalMove(step_rad, current_limit_a, (float(t1), float(t2)), float(tf))


def time_optimal_table(
    payloads: Iterable[int],
    steps_deg: Iterable[float],
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
) -> dict[str, dict[str, float]]:
    """{"<payload>": {"<step>": duration_s}} for the thesis's payload models (the
    benchmark's `time_optimal_s`)."""
    steps = list(steps_deg)
    return {
        f"{p:g}": {
            f"{s:g}": time_optimal_move(p, math.radians(s), current_limit_a).duration_s
            for s in steps
        }
        for p in payloads
    }
