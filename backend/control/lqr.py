"""Nine-state LQR of Sec 4.1: the model of Eq 4-3, discrete LQR design, the controller.

States (Eq 4-3), all deviations from the set point:
    X1 theta - r, X2 omega, X3 alpha            rigid body G_R (Eq 2-5)
    X4 base strain, X5 its rate                 first mode of G_2 only
    X6 ... X9 = -f, -f', -f'', -f'''            f = the 10 Hz low-pass of the first mode of G_3

The sign of X6 is the thesis's: Eq 4-3 prints B(9) = +5601928 = 1419 x 3947.8 =
|A_1 w_1^2| w_n^2, while G_3's first mode is -1419 / (s^2 + 9.154 s + 2852.3) (Eq 2-24). So
the thesis's X6 is the low-passed second strain with its sign flipped, and Eq 4-5's
K6 = +1.03 means u = -K X = +1.03 f + ... on the filtered measurement.

How the controller (`LQR`) builds X each step, by `observer`:

- "model" (the default): the construction of the rig, Sec 4.1. "The initial state X(1) is
  set as (shaft_position - reference_input), and initial states of all other 8 elements
  are set as zero": initial states belong to a model run in the computer (a difference
  has none), and "X(8) and X(9) are available as they are states of the ... filter which
  is implemented in the computer" holds only for the fourth-order system of Eq 4-3 (G_3's
  first mode x the low-pass) propagated there: a second-order low-pass of the measurement
  has no third-derivative state. So each step propagates X with the discretised design
  model from the previous X and the APPLIED current (after the clamp), X_pred = Ad X + Bd u,
  and the four measured outputs of C in Eq 4-3 (theta - r, omega, the noise-filtered base
  strain, X6 = -f) replace their states: X = X_pred + C^T (y - C X_pred). X3, X5, X7, X8, X9
  are the model's. A model of the first modes only, it keeps G_3's 21 Hz mode out of the
  derivative gains (Figure 4-3: the 22 Hz stays visible) and its loop on the full model
  of Eq 2-24 is stable (gain margin 1.66, tests/test_lqr_observer.py).
- "difference": X1, X2 measured; X4 the noise-filtered base strain; f, f' the low-pass
  filter's own states and f'' from its equation; X3, X5 and X9 backward differences of
  X2, X4 and X8 (the text's "approximate derivatives of X(2) and X(6)"). The 21 Hz mode
  reaches K7..K9 through the derivatives: unstable on the full model (gain margin 0.29).
- "kalman": a steady-state Kalman filter on the nine-state model: the same prediction,
  corrected with the gain M of `KalmanNoise` instead of C^T.

Integral action (optional, `LQRGains.ki` > 0): u = -K X + I, I the conditional integral of
Sec 3.1 (`backend.control.integral`, as PID's: ki (r - theta) integrated only while
|r - theta| < e_window_rad, stopped while saturated). Eq 4-5's K has none, so Coulomb
friction holds the arm wherever the rest effort falls under the breakaway (the model
observer's 1.08 A/rad: a +-17 deg dead band); the rig's LQR tracked (Figure 4-2). The
observers propagate X from the applied current, I included. ki = 0 (the default) is Eq
4-5's LQR exactly. The recommended integral, chosen on the default simulator (a sweep of
30...120 deg steps at 0 g held 15 s through the loop core; tests/test_lqr_integral.py pins
the 60 and 100 deg ones): ki 2.0 A/(rad s) with the default window 0.5 rad. The window
must exceed the model observer's dead band (0.32 A / 1.08 A/rad = 0.30 rad, where Eq 4-5's
K stops), as PID's 0.11 rad spans its own (0.32 A / 2.9 A/rad), and start the integral
early on the approach: with 0.4 rad (ki 2.4) a 100 deg step breaks loose again after 10 s
and stops 3.7 deg over. The phase margin on the full 0 g model falls with ki (47.2 deg
without, 21.0 at 2.0, PIDP's 14.0 at 2.5; unstable from about 4). Stiction above the
kinetic friction makes any integral end in stick-slip: held, it breaks the arm loose and
the arm jumps past, about 3 deg for this loop's soft rest stiffness (a 45 deg step stops
2.7 deg over, a 30 deg one 3.4 deg short).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import scipy.linalg

from backend.control.base import (
    ANGLE,
    BASE_STRAIN,
    REFERENCE,
    SECOND_STRAIN,
    SPEED,
    Controller,
)
from backend.control.filters import (
    LPF_DAMPING,
    LPF_HZ,
    NOISE_ALPHA,
    BackwardDifference,
    LowPass2,
    NoiseFilter,
    append_difference,
)
from backend.control.integral import ConditionalIntegral, check_window, integrator_paths
from backend.control.lti import channel, channel_system, error_row
from backend.control.names import OBSERVERS
from backend.control.observer import StateObserver, kalman_update_gain, observer_system
from hardware.linear import zoh
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S, PayloadModel, payload_model

if TYPE_CHECKING:
    import control

N_STATES = 9
STATE_NAMES = (
    "X1 θ − r",
    "X2 ω",
    "X3 α",
    "X4 base strain",
    "X5 base strain rate",
    "X6 −f",
    "X7 −f′",
    "X8 −f″",
    "X9 −f‴",
)
"""The states of Eq 4-3 as the Design page labels Q's rows and columns."""

THESIS_Q = np.zeros((N_STATES, N_STATES))
THESIS_Q[0, 0], THESIS_Q[0, 2], THESIS_Q[2, 0], THESIS_Q[2, 2], THESIS_Q[5, 5] = (
    8.4,
    1.6,
    1.6,
    0.4,
    6.0,
)
THESIS_Q.flags.writeable = False
"""Eq 4-4: weights on X1, X3 (with their cross term) and X6."""

THESIS_R = np.array([[1.0]])
THESIS_R.flags.writeable = False
"""Eq 4-4."""

MEASURED = (0, 1, 3, 5)
"""The measured states, C of Eq 4-3 (theta, omega, base, X6): the model and Kalman
observers' measurement."""

Observer = Literal["model", "difference", "kalman"]


def state_model(
    model: PayloadModel, lpf_hz: float = LPF_HZ, lpf_damping: float = LPF_DAMPING
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of Eq 4-3 for a payload model and low-pass filter."""
    r = model.rigid
    base, second = model.base_modes[0], model.second_modes[0]
    wn = 2.0 * np.pi * lpf_hz
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, 1))
    A[0, 1] = A[1, 2] = A[3, 4] = A[5, 6] = A[6, 7] = A[7, 8] = 1.0
    A[2, 1], A[2, 2], B[2, 0] = -r.a3, -r.a2, r.b1
    wb = base.omega
    A[4, 3], A[4, 4], B[4, 0] = -(wb**2), -2.0 * base.damping * wb, base.gain * wb**2
    ws = second.omega
    quartic = np.polymul(
        [1.0, 2.0 * second.damping * ws, ws**2], [1.0, 2.0 * lpf_damping * wn, wn**2]
    )
    A[8, 5:9] = -quartic[:0:-1]
    B[8, 0] = -second.gain * ws**2 * wn**2  # X6 = -f: the thesis's sign
    return A, B


@dataclass(frozen=True)
class LQRDesign:
    """Discrete LQR u = -K X of the Eq 4-3 model at period dt, and what it came from."""

    K: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    dt: float
    lpf_hz: float
    lpf_damping: float
    closed_loop_poles: np.ndarray


def dlqr(
    Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The gain K of u = -K x minimising the sum of x'Q x + u'R u on x+ = Ad x + Bd u, and
    the closed loop's poles: python-control's dlqr, by scipy's Riccati solver."""
    X = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    K = scipy.linalg.solve(Bd.T @ X @ Bd + R, Bd.T @ X @ Ad)
    return K, scipy.linalg.eigvals(Ad - Bd @ K)


def design_lqr(
    model: PayloadModel | None = None,
    Q: np.ndarray = THESIS_Q,
    R: np.ndarray = THESIS_R,
    dt: float = SAMPLE_PERIOD_S,
    lpf_hz: float = LPF_HZ,
    lpf_damping: float = LPF_DAMPING,
) -> LQRDesign:
    """K by discrete LQR (`dlqr`) on the ZOH-discretised Eq 4-3 model (0 g by default)."""
    model = payload_model(0) if model is None else model
    Q = np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if Q.shape != (N_STATES, N_STATES):
        raise ValueError(f"Q must be {N_STATES}x{N_STATES}, got shape {Q.shape}")
    if R.shape != (1, 1) or not R[0, 0] > 0.0:
        raise ValueError(f"R must be one positive number, got {R.tolist()}")
    if not np.allclose(Q, Q.T) or np.linalg.eigvalsh(Q).min() < -1e-12:
        raise ValueError("Q must be symmetric positive semidefinite")
    A, B = state_model(model, lpf_hz, lpf_damping)
    Ad, Bd = zoh(A, B, dt)
    K, poles = dlqr(Ad, Bd, Q, R)
    return LQRDesign(K[0], A, B, Ad, Bd, Q, R, dt, lpf_hz, lpf_damping, poles)


RECOMMENDED_KI = 2.0
"""ki [A/(rad s)] with which the LQR reaches the set point on the default simulator (see
the module's docstring)."""


@dataclass(frozen=True)
class LQRGains:
    """The nine state-feedback gains, u = -K X + I (Eq 4-5 for the thesis's design), and
    the conditional integral I of ki [A/(rad s)] inside e_window_rad [rad] (ki 0: none)."""

    K: tuple[float, ...]
    ki: float = 0.0
    e_window_rad: float = 0.5

    def __post_init__(self) -> None:
        if len(self.K) != N_STATES or not all(np.isfinite(self.K)):
            raise ValueError(f"gain K must be {N_STATES} finite numbers, got {self.K!r}")
        check_window(self.e_window_rad)


@dataclass(frozen=True)
class KalmanNoise:
    """Noise model of the steady-state Kalman observer: a white disturbance on the
    effort [A] (friction-sized) and the measurement noise of (theta [rad], omega [rad/s],
    base strain [V], filtered second strain [V]), standard deviations."""

    input_a: float = 0.3
    measurement: tuple[float, float, float, float] = (0.003, 0.02, 0.005, 0.005)


def _kalman_gain(design: LQRDesign, noise: KalmanNoise) -> np.ndarray:
    """Steady-state measurement-update gain M: x = x_pred + M (y - C x_pred)."""
    C = np.eye(N_STATES)[list(MEASURED)]
    RN = np.diag(np.square(noise.measurement))
    return kalman_update_gain(design.Ad, design.Bd * noise.input_a, C, RN)


class LQR(Controller):
    """u = -K X + I with K designed at construction from (model, Q, R, dt), Sec 4.1."""

    name = "lqr"
    term_names = (*(f"x{i + 1}" for i in range(N_STATES)), "i")

    def __init__(
        self,
        model: PayloadModel | None = None,
        Q: np.ndarray = THESIS_Q,
        R: np.ndarray = THESIS_R,
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
        lpf_hz: float = LPF_HZ,
        lpf_damping: float = LPF_DAMPING,
        noise_alpha: float | None = NOISE_ALPHA,
        observer: Observer = "model",
        kalman: KalmanNoise = KalmanNoise(),
    ) -> None:
        if observer not in OBSERVERS:
            raise ValueError(f"observer must be one of {', '.join(OBSERVERS)}, got {observer!r}")
        self.design = design_lqr(model, Q, R, dt, lpf_hz, lpf_damping)
        self.observer = observer
        self._noise = [NoiseFilter(noise_alpha, dt) for _ in range(2)] if noise_alpha else []
        self._lpf = LowPass2(lpf_hz, lpf_damping, dt)
        self._differences = [BackwardDifference(dt) for _ in range(3)]
        self._x = np.zeros(N_STATES)
        if observer != "difference":
            C = np.eye(N_STATES)[list(MEASURED)]
            M = _kalman_gain(self.design, kalman) if observer == "kalman" else C.T
            self._observer = StateObserver(self.design.Ad, self.design.Bd, C, M)
        self._integral = ConditionalIntegral(dt)
        super().__init__(LQRGains(tuple(self.design.K)), dt, current_limit_a)
        self._state_terms = self.terms[:N_STATES]

    def set_gains(self, gains: LQRGains) -> None:
        super().set_gains(gains)
        self._K = np.array(gains.K)

    def reset(self) -> None:
        super().reset()
        for f in (*self._noise, self._lpf, *self._differences):
            f.reset()
        self._x[:] = 0.0
        if self.observer != "difference":
            self._observer.reset()
        self._integral.reset()

    def _strains(self, sample: np.ndarray) -> tuple[float, float]:
        base, second = sample[BASE_STRAIN], sample[SECOND_STRAIN]
        if self._noise:
            base, second = self._noise[0].step(base), self._noise[1].step(second)
        return base, -self._lpf.step(second)

    def _step(self, sample: np.ndarray) -> float:
        base, x6 = self._strains(sample)
        x = self._x
        if self.observer == "difference":
            d_speed, d_base, d_acc = self._differences
            lpf = self._lpf
            x[0] = sample[ANGLE] - sample[REFERENCE]
            x[1] = sample[SPEED]
            x[2] = d_speed.step(x[1])
            x[3] = base
            x[4] = d_base.step(base)
            x[5] = x6
            x[6] = -lpf.f_dot
            x[7] = -lpf.f_ddot
            x[8] = d_acc.step(x[7])
        else:
            self._estimate(sample, base, x6)
        state_terms = self._state_terms
        np.multiply(self._K, x, out=state_terms)
        state_terms *= -1.0
        feedback = float(state_terms.sum())
        g = self._gains
        e = sample[REFERENCE] - sample[ANGLE]
        i = self._integral.update(e, g.ki, g.e_window_rad, False, feedback, self.current_limit_a)
        self.terms[N_STATES] = i
        u = self.saturate(feedback + i if i else feedback)
        if self.observer != "difference":
            self._observer.predict(x, sample[REFERENCE], u)
        return u

    def _estimate(self, sample: np.ndarray, base: float, x6: float) -> None:
        """The model or Kalman observer's measurement update (`StateObserver.correct`); the
        first step after a reset starts from the measured states, the others zero (Sec 4.1)."""
        y = self._observer.y
        y[0], y[1], y[2], y[3] = sample[ANGLE], sample[SPEED], base, x6
        self._observer.correct(self._x, sample[REFERENCE])

    def linear_system(self) -> control.StateSpace:
        import control

        dt = self.dt
        identity = control.ss([], [], [], [[1.0]], dt)
        base, second = (f.ss() for f in self._noise) if self._noise else (identity, identity)
        filtered = self._lpf.ss() * second  # outputs f, f', f''
        if self.observer != "difference":
            return self._observer_system(base, filtered[0, 0])
        K = self._K
        paths = [
            (channel(SPEED), append_difference(identity, 0), [-K[1], -K[2]]),
            (channel(BASE_STRAIN), append_difference(base, 0), [-K[3], -K[4]]),
            (channel(SECOND_STRAIN), append_difference(filtered, 2), list(K[5:9])),
            *self._integrator_paths(),
        ]
        return channel_system(dt, K[0] * error_row(), paths)  # -K1 (theta - r)

    def _integrator_paths(self) -> list:
        """The conditional integral as running inside its window (PID's convention)."""
        g = self._gains
        return integrator_paths(g.ki, g.e_window_rad, self.dt)

    def _observer_system(
        self, base: control.StateSpace, f: control.StateSpace
    ) -> control.StateSpace:
        """Observer + feedback as one system of the measurement (r, theta, omega, base_f,
        X6, and the integral I when it runs), in series with the strain filters."""
        import control

        identity = control.ss([], [], [], np.eye(3), self.dt)
        pre = control.append(identity, base, -f)
        return observer_system(self._observer, self._K, self.dt, pre, self._integrator_paths())
