"""The gentle homing controller: the thesis's conditional-integral PID (Sec 3.1) tuned to
bring the arm to 0 rad from anywhere in its range at a low current.

A PD alone stops short by u_C / kp (0.32 A breakaway / 6 A/rad = 3 deg, beyond the 0.5 deg
tolerance); the integral, running only inside `e_window_rad`, builds the missing current
until the arm breaks away. On the default simulator (friction, backlash, noise) it is home
in about 5.5 s from 170 deg at 2 A (tests/test_worker_homing.py).

Two things make it home at every thesis payload (measured from -170 ... 100 deg
on 0/75/150/380 g, four noise seeds: all 128 home, 2 ... 8 s; before, 78 of 128):
- kd = 4 A s/rad: with G_1 = b1 / (s^2 + a2 s + a3) the PD loop is stable only while
  a2 (a3 + b1 kd) > b1 kp; at 380 g (b1 1.05, a2 1.58, a3 1.77) kd = 2 gave 6.1 < 6.3 - a
  growing oscillation held to +-13 deg by the friction - and kd = 4 gives 9.4.
- the integral is reset when it pushes the arm away from home (I e < 0): the current it
  built to break the stiction on one side would carry the slipping arm past home and stick
  it on the other side by about 1 deg (0.1 A of breakaway minus kinetic current over kp),
  beyond the 0.5 deg tolerance, again and again (stick-slip hunting at 150 and 380 g).
"""

from __future__ import annotations

import math

import numpy as np

from backend.control.base import ANGLE, REFERENCE
from backend.control.pid import PID, PIDGains

HOMING_GAINS = PIDGains(kp=6.0, kd=4.0, ki=6.0, e_window_rad=0.05)
HOMING_CURRENT_A = 2.0
"""The homing current limit; in recovery `RECOVERY_CURRENT_A`."""
RECOVERY_CURRENT_A = 1.0
HOME_ANGLE_RAD = math.radians(0.5)
HOME_SPEED_RAD_S = 0.015
"""At rest: three A/D steps of the simulated tachometer. (At 0.05 rad/s homing ended on an
arm still crawling through 0 at ~2 deg/s, which then coasted up to 0.56 deg past.)"""
HOME_TIMEOUT_S = 15.0
"""A homing not home by then has failed."""
HOME_SETTLE_S = 0.1
"""Home = at rest (HOME_SPEED_RAD_S) this long, the mean angle reading over it within
HOME_ANGLE_RAD (not one noisy sample passing through 0)."""


class HomingPID(PID):
    """The PID whose integral is reset where it pushes the arm away from the reference."""

    def _step(self, sample: np.ndarray) -> float:
        if self._integral.value * (sample[REFERENCE] - sample[ANGLE]) < 0.0:
            self._integral.reset()
        return super()._step(sample)


def homing_controller(dt: float, current_limit_a: float = HOMING_CURRENT_A) -> PID:
    """A fresh homing controller (reference 0 rad)."""
    return HomingPID(HOMING_GAINS, dt=dt, current_limit_a=min(current_limit_a, HOMING_CURRENT_A))
