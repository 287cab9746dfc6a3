"""A controlled stop's braking distance, bounded from the plant model's rigid body.

G_1 = b1 / (s^2 + a2 s + a3) from current u [A] to speed omega: alpha' = b1 u - a2 alpha -
a3 omega. `BrakingTable` simulates that model braking at -U against the motion from every
(speed, acceleration) of a grid, with b1 derated by `GAIN_MARGIN` (a real rig's motor,
amplifier and inertia differ from the model; its a3 omega is the identified friction that
helps) and the Coulomb friction dropped (it helps too): the travel until the arm stops,
looked up at the grid point above a state (the travel grows with both). Built off the
loop (~0.1 s of CPU, once per model: `braking_table`); a lookup allocates nothing but
floats.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.linalg import expm

from hardware.params import RigidBody

GAIN_MARGIN = 0.7
"""The share of the model's b1 (the motor's torque per amp over the inertia) the brake
counts on."""
SPEED_STEP_RAD_S, SPEEDS = 0.1, 201
ACCEL_STEP_RAD_S2, ACCELS = 0.5, 161
"""The grid: speeds 0 ... 20 rad/s, accelerations -40 ... 40 rad/s^2 (toward the limit)."""
_ZERO_ACCEL = (ACCELS - 1) // 2
STEP_S = 0.01
HORIZON_S = 5.0
"""The braking simulation's step and horizon (a state not stopped by then: infinite travel)."""


@functools.cache
def braking_table(rigid: RigidBody, brake_a: float) -> BrakingTable:
    """The table of `rigid` at `brake_a`, built once per process."""
    return BrakingTable(rigid, brake_a)


class BrakingTable:
    """How far the arm may still travel once braked at `brake_a`, by the model `rigid`."""

    def __init__(self, rigid: RigidBody, brake_a: float) -> None:
        if not (rigid.b1 > 0.0 and rigid.a2 > 0.0 and rigid.a3 >= 0.0 and brake_a > 0.0):
            raise ValueError(f"braking needs b1, a2, brake_a > 0 and a3 >= 0: {rigid}, {brake_a}")
        self.rigid, self.brake_a = rigid, brake_a
        self._b1, self._a2, self._a3 = rigid.b1, rigid.a2, rigid.a3
        self._speed_max = SPEED_STEP_RAD_S * (SPEEDS - 1)
        self._accel_min = -ACCEL_STEP_RAD_S2 * _ZERO_ACCEL
        self._accel_max = ACCEL_STEP_RAD_S2 * (ACCELS - 1 - _ZERO_ACCEL)
        b1, a3 = GAIN_MARGIN * rigid.b1, rigid.a3
        # x = (theta, omega, alpha, 1): the constant input -b1 U rides in the last state.
        A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, -a3, -rigid.a2, -b1 * brake_a], [0, 0, 0, 0]])
        step = expm(A * STEP_S)
        speed, accel = np.meshgrid(
            SPEED_STEP_RAD_S * np.arange(SPEEDS),
            ACCEL_STEP_RAD_S2 * (np.arange(ACCELS) - _ZERO_ACCEL),
            indexing="ij",
        )
        x = np.stack([np.zeros(speed.size), speed.ravel(), accel.ravel(), np.ones(speed.size)])
        travel = np.zeros(speed.size)
        moving = (x[1] > 0.0) | (x[2] > 0.0)
        for _ in range(round(HORIZON_S / STEP_S)):
            # the farthest point of this step: theta, plus omega for a whole step (bound)
            reach = x[0] + np.maximum(x[1], 0.0) * STEP_S
            travel = np.where(moving, np.maximum(travel, reach), travel)
            x = step @ x
            moving &= x[1] > 0.0
            if not moving.any():
                break
        travel[moving] = math.inf
        self._travel = travel.reshape(SPEEDS, ACCELS).tolist()

    def travel(self, speed: float, accel: float) -> float:
        """The travel bound [rad] toward + of an arm at `speed` [rad/s], `accel` [rad/s^2]
        (toward + when positive) braked from now on."""
        if not (speed < self._speed_max and accel < self._accel_max):  # beyond it, or NaN
            return math.inf
        i = math.ceil(speed / SPEED_STEP_RAD_S) if speed > 0.0 else 0
        j = math.ceil(accel / ACCEL_STEP_RAD_S2) + _ZERO_ACCEL if accel > self._accel_min else 0
        return self._travel[i][j]

    def accel_step(self, accel: float, speed: float, current_a: float, dt: float) -> float:
        """The model's acceleration one tick on, driven by the arm's speed and the applied
        current (an estimate: friction makes the arm's lower while driven)."""
        return accel + dt * (self._b1 * current_a - self._a2 * accel - self._a3 * speed)
