"""Full-model LQG: a discrete LQR and a steady-state Kalman filter on ALL of G_L.

The thesis's LQR (Sec 4.1, `backend.control.lqr`) is designed on the rigid body and the
first mode of each gauge, with the second strain behind a 10 Hz low-pass; Sec 4.1 calls a
design on the full model "a challenging topic". This one takes the whole identified linear
part of one payload, `hardware.linear.linear_plant`: G_R (theta, omega, alpha) and every
mode of G_2 (3 modes) and G_3 (2 modes) as separate state pairs, 13 states, one input (the
motor current u [A]) and the four measured outputs (angle, speed, base strain, second
strain: no low-pass, the filter does the smoothing). It is discretised by zero-order hold at
the loop's period (3 ms); the models carry no input delay (the loop reads, computes and
writes within one tick, and the effort is held for the tick: exactly the ZOH).

- Regulator: u = -K (x - r e1) by python-control's `dlqr`, with the state weight
  Q = C^T diag(q_angle, q_speed, q_strain, q_strain) C on the measured outputs (angle
  error [rad], speed [rad/s], both strains [V]) and R = r on the current [A].
- Estimator: the steady-state Kalman filter (`dlqe`) of the same model with a white
  disturbance of kalman_input_a [A rms] on the current (friction, backlash and model error
  all enter there) and the measurement noise of the simulator's sensors
  (`sensor_noise_std`: the A/D input noise and the 12-bit quantisation, in SI units). Its
  measurement-update gain M (x = x_pred + M (y - C x_pred)) is `LQGDesign.L`. A large
  kalman_input_a trusts the measurements more and recovers the regulator's own margins
  at the plant input (the plant is minimum phase from u to the angle); a small one smooths
  more and loses them.

By separation the closed loop of plant, estimator and regulator on the design model has the
poles of A - B K and of the estimator, all inside the unit circle by construction
(tests/test_design_lqg.py checks it on the loop `backend.design.frequency` assembles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from backend.control.lqr import dlqr
from backend.control.observer import kalman_update_gain
from hardware.linear import linear_plant, zoh
from hardware.params import SAMPLE_PERIOD_S, PayloadModel
from hardware.plant import PlantOptions
from hardware.sensors import ADC_LSB_V

SIMULATOR_SENSORS = PlantOptions()
"""The sensor set-up whose noise the Kalman filter assumes: the simulator's defaults."""


def sensor_noise_std(options: PlantOptions = SIMULATOR_SENSORS) -> np.ndarray:
    """Standard deviation of each measured channel (angle [rad], speed [rad/s], base and
    second strain [V]): the A/D input noise and the 12-bit quantisation (LSB / sqrt(12)),
    divided by the channel's calibration."""
    volts = np.hypot(np.asarray(options.noise_std_v), ADC_LSB_V / math.sqrt(12.0))
    return volts / np.abs(options.calibration.gains)


def check_weight(name: str, value: object, positive: bool = False) -> None:
    """ValueError naming the gain unless `value` is a finite number > 0 (`positive`) or >= 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (value > 0.0 if positive else value >= 0.0)
        or not value < math.inf
    ):
        kind = "a positive finite number" if positive else "a finite number >= 0"
        raise ValueError(f"gain {name} must be {kind}, got {value!r}")


POSITIVE_WEIGHTS = ("q_angle", "r", "kalman_input_a")
"""The weights that must be > 0 (the angle makes the rigid body detectable; R and the
disturbance must be positive definite); q_speed and q_strain may be 0."""


@dataclass(frozen=True)
class LQGWeights:
    """The design's tuning. Defaults: chosen on the full nonlinear model with noise, a
    100 deg step at 0 ... 380 g (README, "Full-model LQG").

    q_angle [1/rad^2], q_speed [s^2/rad^2], q_strain [1/V^2]: weights of the angle error, the
    speed and each strain signal in Q; r [1/A^2]: the weight of the current in R.
    kalman_input_a [A]: rms of the white disturbance on the current assumed by the Kalman
    filter (its bandwidth: larger trusts the measurements more)."""

    q_angle: float = 100.0
    q_speed: float = 5.0
    q_strain: float = 0.03
    r: float = 1.0
    kalman_input_a: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            check_weight(f.name, getattr(self, f.name), positive=f.name in POSITIVE_WEIGHTS)


@dataclass(frozen=True)
class LQGDesign:
    """u = -K (x - r e1) with x the Kalman estimate, x = x_pred + L (y - C x_pred),
    x_pred = Ad x + Bd u; the continuous (A, B, C) of G_L and its ZOH (Ad, Bd) at dt."""

    K: np.ndarray
    L: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    QN: np.ndarray
    RN: np.ndarray
    dt: float
    weights: LQGWeights
    regulator_poles: np.ndarray
    estimator_poles: np.ndarray
    """Eigenvalues of (I - L C) Ad: the estimation error's dynamics."""

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def closed_loop_poles(self) -> np.ndarray:
        """Plant + estimator + regulator on the design model (separation): both sets."""
        return np.concatenate([self.regulator_poles, self.estimator_poles])


def design_lqg(
    model: PayloadModel,
    weights: LQGWeights = LQGWeights(),
    dt: float = SAMPLE_PERIOD_S,
    noise: PlantOptions = SIMULATOR_SENSORS,
) -> LQGDesign:
    """The LQG of `model`'s full linear part at period dt (see the module docstring)."""
    plant = linear_plant(model)
    A, B, C = plant.A, plant.B, plant.C
    Ad, Bd = zoh(A, B, dt)
    w = weights
    Q = C.T @ np.diag([w.q_angle, w.q_speed, w.q_strain, w.q_strain]) @ C
    R = np.array([[float(w.r)]])
    K, regulator_poles = dlqr(Ad, Bd, Q, R)
    G = Bd * w.kalman_input_a
    RN = np.diag(np.square(sensor_noise_std(noise)))
    L = np.ascontiguousarray(kalman_update_gain(Ad, G, C, RN))
    estimator_poles = np.linalg.eigvals((np.eye(len(A)) - L @ C) @ Ad)
    K = np.ascontiguousarray(K[0])
    return LQGDesign(
        K, L, A, B, C, Ad, Bd, Q, R, G @ G.T, RN, dt, w, regulator_poles, estimator_poles
    )
