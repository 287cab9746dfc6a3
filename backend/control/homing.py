"""The gentle homing controller: the thesis's conditional-integral PID (Sec 3.1) tuned to
bring the arm to 0 rad from anywhere in its range at a low current.

A PD alone stops short by u_C / kp (0.32 A breakaway / 6 A/rad = 3 deg, beyond the 0.5 deg
tolerance); the integral, running only inside `e_window_rad`, builds the missing current
until the arm breaks away. On the default simulator (friction, backlash, noise) it is home
in about 5.5 s from 170 deg at 2 A (tests/test_worker_homing.py).
"""

from __future__ import annotations

import math

from backend.control.pid import PID, PIDGains

HOMING_GAINS = PIDGains(kp=6.0, kd=2.0, ki=6.0, e_window_rad=0.05)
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


def homing_controller(dt: float, current_limit_a: float = HOMING_CURRENT_A) -> PID:
    """A fresh homing controller (reference 0 rad)."""
    return PID(HOMING_GAINS, dt=dt, current_limit_a=min(current_limit_a, HOMING_CURRENT_A))
