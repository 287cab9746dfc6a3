"""The physical limit of a move: the time-optimal rest-to-rest step of G_R under |u| <= U.

G_R = b1 / (s (s^2 + a2 s + a3)) (Eq 2-4 ... 2-9) has real poles 0, p1, p2, so by
Pontryagin's principle (Feldbaum's n - 1 switchings theorem) the minimum-time control is
bang-bang with at most two switches. Rest to rest in the positive direction it is +U on
[0, t1), -U on [t1, t2), +U on [t2, t_f): accelerate, brake, and a last push that brings the
lagging acceleration state to zero as the speed reaches it. The three end conditions
(angle = step, speed = 0, acceleration = 0) fix t1, t2 and t_f; each interval is propagated
exactly (the matrix exponential of the ZOH-augmented system), and the times solved by
Newton's method (compiled: the scheduled controller plans its moves with it in a tick).
tests/test_time_optimal.py checks the result independently: a fine-grid simulation of
the bang-bang input through python-control, and a linear programme that finds no
|u| <= U input reaching the target sooner on a 1 ms grid.

The flexible modes are not in G_R: this is the limit of the rigid body, the bound the
benchmark's settling times are compared with.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numba
import numpy as np

from hardware.linear import RIGID_STATES, linear_plant
from hardware.params import MOTOR_CURRENT_LIMIT_A, PayloadModel, RigidBody, payload_model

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


@numba.njit(cache=True)
def _matmul4(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a @ b for 4 x 4 matrices (loops: numba compiles them in a fraction of the time
    its BLAS-backed @ takes, which a fresh checkout pays once per process)."""
    for i in range(4):
        for j in range(4):
            total = 0.0
            for k in range(4):
                total += a[i, k] * b[k, j]
            out[i, j] = total


@numba.njit(cache=True)
def _zoh(A: np.ndarray, B: np.ndarray, h: float, E: np.ndarray, g: np.ndarray) -> None:
    """E = exp(A h), g = int_0^h exp(A s) B ds, by the exponential of the augmented 4 x 4
    matrix [[A h, B h], [0, 0]]: scaling and squaring of a 14-term Taylor series (the
    matrix is scaled to norm <= 1/2, where the series' error is below 1e-16). Compiled, as
    the scheduled controller solves a move inside one 3 ms tick (scipy's expm with the
    least-squares loop took 20-50 ms)."""
    M = np.zeros((4, 4))
    norm = 0.0
    for i in range(3):
        row = abs(B[i] * h)
        for j in range(3):
            M[i, j] = A[i, j] * h
            row += abs(M[i, j])
        M[i, 3] = B[i] * h
        norm = max(norm, row)
    squarings = 0
    while norm > 0.5:
        norm *= 0.5
        squarings += 1
    M *= 0.5**squarings
    result = np.eye(4)
    term = np.eye(4)
    product = np.zeros((4, 4))
    for k in range(1, 15):
        _matmul4(term, M, product)
        term[:, :] = product / k
        result += term
    for _ in range(squarings):
        _matmul4(result, result, product)
        result[:, :] = product
    E[:, :] = result[:3, :3]
    g[:] = result[:3, 3]


@numba.njit(cache=True)
def _end_state(A: np.ndarray, B: np.ndarray, durations: np.ndarray, u: float) -> np.ndarray:
    """The rigid state after +u, -u, +u for the three `durations`, from rest."""
    x = np.zeros(3)
    y = np.zeros(3)
    E = np.zeros((3, 3))
    g = np.zeros(3)
    sign = 1.0
    for h in durations:
        _zoh(A, B, abs(h), E, g)
        for i in range(3):
            y[i] = E[i, 0] * x[0] + E[i, 1] * x[1] + E[i, 2] * x[2] + g[i] * (sign * u)
        x[:] = y
        sign = -sign
    return x


@numba.njit(cache=True)
def _det3(J: np.ndarray) -> float:
    return (
        J[0, 0] * (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1])
        - J[0, 1] * (J[1, 0] * J[2, 2] - J[1, 2] * J[2, 0])
        + J[0, 2] * (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0])
    )


@numba.njit(cache=True)
def _solve3(J: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """J^-1 rhs by Cramer's rule (3 x 3; J non-singular)."""
    det = _det3(J)
    out = np.zeros(3)
    column = J.copy()
    for k in range(3):
        column[:, :] = J
        column[:, k] = rhs
        out[k] = _det3(column) / det
    return out


@numba.njit(cache=True)
def bang_bang_durations(
    A: np.ndarray, B: np.ndarray, step_rad: float, current_a: float, guess: np.ndarray
) -> tuple[np.ndarray, float]:
    """The three durations of the +/-/+ move of `step_rad` > 0 under |u| <= current_a, by
    damped Newton iterations from `guess` (finite-difference Jacobian), and the largest
    end-state error left."""
    target = np.array([step_rad, 0.0, 0.0])
    z = np.abs(guess.copy())
    F = _end_state(A, B, z, current_a) - target
    error = np.abs(F).max()
    J = np.zeros((3, 3))
    for _ in range(60):
        if error <= RESIDUAL_TOL * 1e-3:
            break
        for j in range(3):
            dz = z.copy()
            d = 1e-7 * max(z[j], 1e-3)
            dz[j] += d
            J[:, j] = (_end_state(A, B, dz, current_a) - target - F) / d
        det = _det3(J)
        if not (np.all(np.isfinite(J)) and abs(det) > 1e-300):
            break  # a degenerate start (a step far beyond the model's range): no move
        delta = _solve3(J, -F)
        scale = 1.0
        while scale > 1e-4:
            trial = np.abs(z + scale * delta)
            F_trial = _end_state(A, B, trial, current_a) - target
            e_trial = np.abs(F_trial).max()
            if e_trial < error:
                z, F, error = trial, F_trial, e_trial
                break
            scale *= 0.5
        else:
            break
    return z, error


def first_guess(rigid: RigidBody, step_rad: float, current_a: float) -> np.ndarray:
    """Durations to start the solver from: accelerate, brake, push, each a share of the time
    to coast the step at the rigid body's final speed b1 U / a3."""
    coast = abs(step_rad) / (rigid.b1 * current_a / rigid.a3)
    return np.array([0.45, 0.45, 0.1]) * max(coast, 0.1)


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
    guess = first_guess(model.rigid, step_rad, current_limit_a)
    durations, error = bang_bang_durations(A, B, abs(step_rad), current_limit_a, guess)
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
