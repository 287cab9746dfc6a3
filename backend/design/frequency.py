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
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import control
import numpy as np
from scipy.optimize import brentq, linear_sum_assignment, minimize_scalar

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
    """Loop gain L(e^{j omega dt}) on `omega` [rad/s] (the Nyquist data), its margins
    (`loop_margins`: the same whatever `omega`), the closed-loop poles (z-plane) and the
    beam modes."""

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


def _feedback(controller: Controller) -> control.StateSpace:
    """The controller's feedback u = C(z) y from (angle, speed, base, second strain)."""
    return controller.linear_system()[:, ANGLE : SECOND_STRAIN + 1]


def _poles(plant: control.StateSpace, feedback: control.StateSpace) -> np.ndarray:
    return np.linalg.eigvals(control.feedback(plant, feedback, sign=1).A)


def closed_loop_poles(controller: Controller, model: PayloadModel) -> np.ndarray:
    """The z-plane poles of controller + G_L alone (stable iff all inside the unit circle):
    what `analyse_loop` finds, without the frequency response and margins."""
    return _poles(discrete_plant(model, controller.dt), _feedback(controller))


@dataclass(frozen=True)
class Margins:
    """python-control's choice among the crossings: the gain margin nearest 1 as a ratio
    (inf when the phase never crosses -180 deg), the phase margin smallest in size, the
    stability margin = least distance of L to -1; crossover frequencies in Hz (nan: none)."""

    gain_margin: float
    phase_margin_deg: float
    stability_margin: float
    phase_crossover_hz: float
    gain_crossover_hz: float


def loop_margins(
    response: Callable[[np.ndarray], np.ndarray], omega: np.ndarray, L: np.ndarray
) -> Margins:
    """The margins of the loop gain `response(w)` = L(e^{j w dt}) (`L` = its values on the
    grid `omega`): each crossing bracketed on the grid and solved on L itself (not on an
    interpolation of the samples), so that one loop has one margin whatever asks for it."""

    def solved(f: Callable, brackets: np.ndarray) -> np.ndarray:
        roots = [brentq(lambda w: f(w)[0], omega[i], omega[i + 1]) for i in brackets]
        return np.array(roots)

    def angle(w: np.ndarray) -> np.ndarray:
        return np.angle(-response(np.atleast_1d(w)))

    def modulus(w: np.ndarray) -> np.ndarray:
        return np.abs(response(np.atleast_1d(w))) - 1.0

    def distance(w: float) -> float:
        return float(np.abs(response(np.atleast_1d(w))[0] + 1.0))

    crossing = np.flatnonzero(np.diff(np.sign(np.angle(-L))))
    w_180 = solved(angle, crossing[L[crossing].real <= 0.0])
    if w_180.size:
        w_180 = w_180[response(w_180).real < 0.0]
    w_c = solved(modulus, np.flatnonzero(np.diff(np.sign(np.abs(L) - 1.0))))
    minima = np.flatnonzero(np.diff(np.sign(np.diff(np.abs(L + 1.0)))) > 0)
    sm = min(
        [float(np.min(np.abs(L + 1.0)))]
        + [minimize_scalar(distance, bounds=(omega[i], omega[i + 2])).fun for i in minima]
    )
    gm, w_gm = math.inf, math.nan
    if w_180.size:
        with np.errstate(divide="ignore"):
            ratios = 1.0 / np.abs(response(w_180))
        best = int(np.argmin(np.abs(np.log(ratios))))
        gm, w_gm = float(ratios[best]), float(w_180[best])
    pm, w_pm = math.inf, math.nan
    if w_c.size:
        phases = np.remainder(np.angle(response(w_c), deg=True), 360.0) - 180.0
        best = int(np.argmin(np.abs(phases)))
        pm, w_pm = float(phases[best]), float(w_c[best])
    return Margins(gm, pm, sm, w_gm / (2.0 * math.pi), w_pm / (2.0 * math.pi))


def analyse_loop(
    controller: Controller, model: PayloadModel, omega: np.ndarray | None = None
) -> LoopAnalysis:
    """Margins, Nyquist data (on `omega`), closed-loop poles and mode damping of
    controller + G_L."""
    dt = controller.dt
    plant = discrete_plant(model, dt)
    feedback = _feedback(controller)
    loop = -feedback * plant

    A, B, C, D = (np.asarray(m, dtype=float) for m in (loop.A, loop.B, loop.C, loop.D))
    eye = np.eye(A.shape[0])

    def response(w: np.ndarray) -> np.ndarray:
        """L(e^{j w dt}) = C (zI - A)^-1 B + D, one batched solve for every w."""
        z = np.exp(1j * np.asarray(w) * dt)[:, None, None]
        return (C @ np.linalg.solve(z * eye - A, B) + D).reshape(-1)

    grid = frequency_grid(model, dt)
    L = response(grid)
    margins = loop_margins(response, grid, L)
    omega, response_data = (grid, L) if omega is None else (omega, response(omega))
    poles = _poles(plant, feedback)
    return LoopAnalysis(
        omega=omega,
        response=response_data,
        gain_margin=margins.gain_margin,
        phase_margin_deg=margins.phase_margin_deg,
        stability_margin=margins.stability_margin,
        phase_crossover_hz=margins.phase_crossover_hz,
        gain_crossover_hz=margins.gain_crossover_hz,
        closed_loop_poles=poles,
        stable=bool(np.all(np.abs(poles) < 1.0)),
        mode_damping=_mode_damping(poles, model, dt),
    )
