"""Signal conditioning used inside controllers, one scalar sample per step.

Every filter has `step(x)` (the hot path: plain floats, no allocation), `reset()`, and a
state-space form (`ss()`, `append_difference`): the exact discrete-time system the step
implements, so that the
frequency analysis sees the same filter as the loop. A filter's state starts at the first
input after a reset (no start-up transient from zero), which is what the state-space form
gives for an input starting at zero.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hardware.linear import zoh
from hardware.params import SAMPLE_PERIOD_S

if TYPE_CHECKING:
    import control

NOISE_ALPHA = 0.5
"""Updating coefficient of the noise pre-filter, Eq 3-2 ("typically 0.5")."""

LPF_HZ = 10.0
LPF_DAMPING = 0.707
"""The second-strain low-pass filter implied by Eq 4-3: its quartic
s^4 + 98 s^3 + 7614 s^2 + 289681 s + 11259125 = (s^2 + 9.154 s + 2852.3)(G_3 first mode)
x (s^2 + 88.85 s + 3948.4), i.e. w_n = 62.84 rad/s (10.0 Hz), zeta = 0.707."""


def butterworth2(hz: float, dt: float, high_pass: bool = False) -> tuple[float, ...]:
    """The second-order Butterworth low- (or high-) pass at `hz` below Nyquist, bilinear and
    prewarped at `hz` - scipy's `butter(2, hz, btype, fs=1/dt)` - as (b0, b1, b2, a1, a2).
    Written out (checked against scipy in the tests): the worker builds one without
    importing scipy.signal."""
    k = math.tan(math.pi * hz * dt)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    a1, a2 = 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm
    if high_pass:
        return norm, -2.0 * norm, norm, a1, a2
    b0 = k * k * norm
    return b0, 2.0 * b0, b0, a1, a2


class NoiseFilter:
    """Eq 3-2: x(k) = x(k-1) + alpha (x_meas(k) - x(k-1)), a first-order low-pass."""

    def __init__(self, alpha: float = NOISE_ALPHA, dt: float = SAMPLE_PERIOD_S) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"noise_alpha must be in (0, 1], got {alpha!r}")
        self.alpha = alpha
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self.value = math.nan

    def step(self, x: float) -> float:
        if self.value != self.value:  # NaN: first sample after reset
            self.value = x
        else:
            self.value += self.alpha * (x - self.value)
        return self.value

    def ss(self) -> control.StateSpace:
        """State x(k-1); output x(k) = (1 - alpha) x(k-1) + alpha x_meas(k)."""
        import control

        a = 1.0 - self.alpha
        return control.ss([[a]], [[self.alpha]], [[a]], [[self.alpha]], self.dt)


class BackwardDifference:
    """(x(k) - x(k-1)) / dt: the thesis's estimate of an unmeasured derivative (Sec 4.1)."""

    def __init__(self, dt: float = SAMPLE_PERIOD_S) -> None:
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self._previous = math.nan

    def step(self, x: float) -> float:
        previous = self._previous
        self._previous = x
        return 0.0 if previous != previous else (x - previous) / self.dt


def append_difference(sys: control.StateSpace, output: int) -> control.StateSpace:
    """`sys` with one more output: the `BackwardDifference` of its output `output`
    (one more state, that output's previous value)."""
    import control

    n, dt = sys.nstates, sys.dt
    c, d = sys.C[output : output + 1], sys.D[output : output + 1]
    A = np.block([[sys.A, np.zeros((n, 1))], [c, np.zeros((1, 1))]])
    B = np.vstack([sys.B, d])
    C = np.block([[sys.C, np.zeros((sys.noutputs, 1))], [c / dt, -np.ones((1, 1)) / dt]])
    D = np.vstack([sys.D, d / dt])
    return control.ss(A, B, C, D, dt)


class LowPass2:
    """Second-order low-pass f'' + 2 zeta w_n f' + w_n^2 f = w_n^2 x, unit DC gain.

    Discretised by zero-order hold of its states (f, f') at dt; each step advances the
    states by one period with the new input and returns the updated f, so the current
    sample reaches the output without a period of delay. After a step, `f`, `f_dot` and
    `f_ddot` (from the filter's own equation) are its output and two derivatives.
    """

    def __init__(
        self,
        frequency_hz: float = LPF_HZ,
        damping: float = LPF_DAMPING,
        dt: float = SAMPLE_PERIOD_S,
    ) -> None:
        if not 0.0 < frequency_hz < 0.5 / dt:
            raise ValueError(f"gain lpf_hz must be in (0, {0.5 / dt:g}) Hz, got {frequency_hz!r}")
        if not damping > 0.0:
            raise ValueError(f"lpf damping must be positive, got {damping!r}")
        self.frequency_hz = frequency_hz
        self.damping = damping
        self.dt = dt
        w = 2.0 * math.pi * frequency_hz
        self.A = np.array([[0.0, 1.0], [-(w**2), -2.0 * damping * w]])
        self.B = np.array([[0.0], [w**2]])
        Ad, Bd = zoh(self.A, self.B, dt)
        self._phi = Ad
        self._gamma = Bd
        (self._p00, self._p01), (self._p10, self._p11) = Ad.tolist()
        self._g0, self._g1 = Bd[:, 0].tolist()
        self._w2 = w**2
        self._2zw = 2.0 * damping * w
        self.reset()

    def reset(self) -> None:
        self.f = self.f_dot = self.f_ddot = 0.0
        self._started = False

    def step(self, x: float) -> float:
        if not self._started:
            self.f, self._started = x, True  # start at rest on the first input
        f, fd = self.f, self.f_dot
        self.f = self._p00 * f + self._p01 * fd + self._g0 * x
        self.f_dot = self._p10 * f + self._p11 * fd + self._g1 * x
        self.f_ddot = self._w2 * (x - self.f) - self._2zw * self.f_dot
        return self.f

    def ss(self) -> control.StateSpace:
        """State (f, f') before the step; outputs (f, f', f'') after it."""
        import control

        C = np.vstack([np.eye(2), self.A[1]])
        Dd = np.vstack([np.zeros((2, 1)), self.B[1]])
        return control.ss(self._phi, self._gamma, C @ self._phi, C @ self._gamma + Dd, self.dt)
