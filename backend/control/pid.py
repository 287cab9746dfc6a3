"""PID with conditional integral (Sec 3.1) and PIDP, PID plus strain feedback (Sec 3.2).

Conditional I (`backend.control.integral`): the integrator runs only while |r - theta| <
e_window_rad, where the P effort alone may be too small to break the Coulomb friction
(0.32 A / 2.9 = 0.11 rad); outside the window it is frozen, or reset if `reset_outside`;
it stops while the effort is saturated in the direction the error would push it.

PIDP (Figure 3-19): with positive kb, ks and base_f, second_lpf the noise-filtered (Eq 3-2)
base strain and the noise-filtered, low-passed second strain,

    u = kp e + I - kd omega - kb base_f - ks second_lpf.

Why these signs. The base strain follows the effort at low frequency (G_2(0) = +0.81 V/A
on the 0 g model), so -kb base_f is negative feedback of the quasi-static deflection: it
trims the initial strain peak (Sec 3.2). The second strain's first mode has negative gain
(Eq 2-15), and at 8.5 Hz the 10 Hz low-pass lags by about 77 deg, so -ks second_lpf gives
the loop a positive real part at that resonance: velocity-like feedback that damps the
first mode (closed-loop damping 0.086 -> about 0.3 with the thesis gains). Each of the
other three sign pairs makes the thesis's loop unstable (tests/test_analysis_*.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from backend.control.base import (
    ANGLE,
    BASE_STRAIN,
    REFERENCE,
    SECOND_STRAIN,
    SPEED,
    Controller,
)
from backend.control.filters import LPF_DAMPING, LPF_HZ, NOISE_ALPHA, LowPass2, NoiseFilter
from backend.control.integral import ConditionalIntegral, check_window, integrator_paths
from backend.control.lti import channel, channel_system, rigid_row
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class PIDGains:
    """Thesis gains (Sec 3.1, Figure 3-20): Kp 2.9, Kd 1.2, Ki 1.5, window 0.11 rad."""

    kp: float = 2.9
    kd: float = 1.2
    ki: float = 1.5
    e_window_rad: float = 0.11
    reset_outside: bool = False

    def __post_init__(self) -> None:
        check_window(self.e_window_rad)


@dataclass(frozen=True)
class PIDPGains(PIDGains):
    """PID plus Kb on the base strain and Ks on the second strain (Figure 3-20)."""

    kb: float = 0.7
    ks: float = 1.3


class PID(Controller):
    """u = kp e - kd omega + I, I the conditional integral of ki e."""

    name = "pid"
    term_names: tuple[str, ...] = ("p", "i", "d")

    def __init__(
        self,
        gains: PIDGains | None = None,
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
    ) -> None:
        self._integral = ConditionalIntegral(dt)
        super().__init__(PIDGains() if gains is None else gains, dt, current_limit_a)

    @property
    def integral(self) -> float:
        return self._integral.value

    def reset(self) -> None:
        super().reset()
        self._integral.reset()

    def _rigid(self, g: PIDGains, sample: np.ndarray, extra: float) -> float:
        """P + I + D (gains `g`, the step's one set) plus the `extra` effort, unsaturated;
        updates the integral."""
        e = sample[REFERENCE] - sample[ANGLE]
        p = g.kp * e
        d = -g.kd * sample[SPEED]
        i = self._integral.update(
            e, g.ki, g.e_window_rad, g.reset_outside, p + d + extra, self.current_limit_a
        )
        terms = self.terms
        terms[0] = p
        terms[1] = i
        terms[2] = d
        return p + i + d + extra

    def _step(self, sample: np.ndarray) -> float:
        return self.saturate(self._rigid(self._gains, sample, 0.0))

    def linear_system(self) -> control.StateSpace:
        """PID with the integrator running, as inside its window."""
        g = self._gains
        return channel_system(
            self.dt, rigid_row(g.kp, g.kd), integrator_paths(g.ki, g.e_window_rad, self.dt)
        )


class PIDP(PID):
    """PID on the rigid body plus P feedback of both strains (Figure 3-19).

    `noise_alpha=None` feeds the strains back without the Eq 3-2 pre-filter,
    `lpf_hz=None` the second strain without the low-pass filter.
    """

    name = "pidp"
    term_names = ("p", "i", "d", "base", "second")

    def __init__(
        self,
        gains: PIDPGains | None = None,
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
        noise_alpha: float | None = NOISE_ALPHA,
        lpf_hz: float | None = LPF_HZ,
        lpf_damping: float = LPF_DAMPING,
    ) -> None:
        self._base_filter = self._second_filter = self._lpf = None
        if noise_alpha is not None:
            self._base_filter = NoiseFilter(noise_alpha, dt)
            self._second_filter = NoiseFilter(noise_alpha, dt)
        if lpf_hz is not None:
            self._lpf = LowPass2(lpf_hz, lpf_damping, dt)
        super().__init__(PIDPGains() if gains is None else gains, dt, current_limit_a)

    def _filters(self) -> tuple:
        return self._base_filter, self._second_filter, self._lpf

    def reset(self) -> None:
        super().reset()
        for f in self._filters():
            if f is not None:
                f.reset()

    def _step(self, sample: np.ndarray) -> float:
        g = self._gains
        base = sample[BASE_STRAIN]
        second = sample[SECOND_STRAIN]
        if self._base_filter is not None:
            base = self._base_filter.step(base)
            second = self._second_filter.step(second)
        if self._lpf is not None:
            second = self._lpf.step(second)
        ub = -g.kb * base
        us = -g.ks * second
        self.terms[3] = ub
        self.terms[4] = us
        return self.saturate(self._rigid(g, sample, ub + us))

    def linear_system(self) -> control.StateSpace:
        import control

        g = self._gains
        identity = control.ss([], [], [], [[1.0]], self.dt)
        base = second = identity
        if self._base_filter is not None:
            base = self._base_filter.ss()
            second = self._second_filter.ss()
        if self._lpf is not None:
            second = self._lpf.ss()[0, 0] * second
        paths = [
            *integrator_paths(g.ki, g.e_window_rad, self.dt),
            (channel(BASE_STRAIN), base, [-g.kb]),
            (channel(SECOND_STRAIN), second, [-g.ks]),
        ]
        return channel_system(self.dt, rigid_row(g.kp, g.kd), paths)
