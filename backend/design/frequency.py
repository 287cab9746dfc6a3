"""Frequency analysis of the linear loop broken at the plant input (Sec 3.2, Fig 3-26/3-27).

The plant is the identified linear model G_L (all modes of Eq 2-24 / Tables 2-1…2-3)
discretised by zero-order hold at the controller's period, as the loop holds the effort
for one period; the controller is its own `linear_system()` with the reference at zero,
so the analysis sees exactly the filters and gains the step computes. With u = C(z) y the
controller's feedback, the loop gain is L = -C P and the closed loop is stable iff every
eigenvalue of its state matrix lies inside the unit circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import control
import numpy as np
from scipy.optimize import linear_sum_assignment

from backend.control.base import ANGLE, SECOND_STRAIN, Controller
from hardware.linear import linear_plant
from hardware.params import PayloadModel

MODE_BAND = 6.0
"""Half-width of the dense grid around a mode, in damping ratios: f (1 +- MODE_BAND zeta)."""


@dataclass(frozen=True)
class ModeDamping:
    """A closed-loop beam pole pair: natural frequency [Hz] and damping ratio."""

    frequency_hz: float
    damping: float


@dataclass(frozen=True)
class LoopAnalysis:
    """Loop gain L(e^{j omega dt}) on `omega` [rad/s] (the Nyquist data), its margins on
    that grid (python-control's choice: the gain margin nearest 1 as a ratio, inf when the
    phase never crosses -180 deg; the phase margin smallest in size; stability margin =
    least distance of L to -1), the closed-loop poles (z-plane) and the beam modes."""

    omega: np.ndarray
    response: np.ndarray
    gain_margin: float
    phase_margin_deg: float
    stability_margin: float
    phase_crossover_hz: float
    gain_crossover_hz: float
    closed_loop_poles: np.ndarray
    stable: bool
    mode_damping: tuple[ModeDamping, ...]

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega / (2.0 * math.pi)


@lru_cache(maxsize=32)
def discrete_plant(model: PayloadModel, dt: float) -> control.StateSpace:
    """G_L with outputs (angle, speed, base strain, second strain), ZOH at dt (cached per
    model: do not modify the result)."""
    return control.c2d(linear_plant(model).sys(), dt, "zoh")


def _modes(model: PayloadModel) -> tuple:
    return model.base_modes + model.second_modes


def frequency_grid(model: PayloadModel, dt: float, points: int = 400) -> np.ndarray:
    """omega [rad/s]: log-spaced from 0.01 Hz to Nyquist, dense around every mode."""
    nyquist_hz = 0.5 / dt
    parts = [np.geomspace(0.01, nyquist_hz, points)]
    for m in _modes(model):
        half = MODE_BAND * m.damping * m.frequency_hz
        parts.append(np.linspace(m.frequency_hz - half, m.frequency_hz + half, points // 2))
    f = np.unique(np.concatenate(parts))
    return 2.0 * math.pi * f[(f > 0.0) & (f < nyquist_hz)]


def _mode_damping(poles_z: np.ndarray, model: PayloadModel, dt: float) -> tuple:
    """The closed-loop pole pairs that continue the plant's modes, in the model's mode order:
    the assignment of upper-half-plane poles to open-loop mode poles of least total distance."""
    s = np.log(poles_z[poles_z.imag > 0.0].astype(complex)) / dt
    targets = np.array(
        [
            complex(-m.damping * m.omega, m.omega * math.sqrt(1.0 - m.damping**2))
            for m in _modes(model)
        ]
    )
    rows, cols = linear_sum_assignment(np.abs(targets[:, None] - s[None, :]))
    chosen = s[cols[np.argsort(rows)]]
    return tuple(ModeDamping(abs(p) / (2.0 * math.pi), -p.real / abs(p)) for p in chosen)


def analyse_loop(
    controller: Controller, model: PayloadModel, omega: np.ndarray | None = None
) -> LoopAnalysis:
    """Margins, Nyquist data, closed-loop poles and mode damping of controller + G_L."""
    dt = controller.dt
    plant = discrete_plant(model, dt)
    feedback = controller.linear_system()[:, ANGLE : SECOND_STRAIN + 1]
    loop = -feedback * plant
    omega = frequency_grid(model, dt) if omega is None else omega
    response = np.asarray(loop(np.exp(1j * omega * dt))).reshape(-1)
    frd = control.frd(response, omega, smooth=True)
    gm, pm, sm, w_pc, w_gc, _ = control.stability_margins(frd)
    closed = control.feedback(plant, feedback, sign=1)
    poles = np.linalg.eigvals(closed.A)
    return LoopAnalysis(
        omega=omega,
        response=response,
        gain_margin=float(gm),
        phase_margin_deg=float(pm),
        stability_margin=float(sm),
        phase_crossover_hz=float(w_pc) / (2.0 * math.pi),
        gain_crossover_hz=float(w_gc) / (2.0 * math.pi),
        closed_loop_poles=poles,
        stable=bool(np.all(np.abs(poles) < 1.0)),
        mode_damping=_mode_damping(poles, model, dt),
    )
