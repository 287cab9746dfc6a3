"""Input shapers for the reference: ZV, ZVD and EI, multi-mode, designed on
the loop's sample grid, from the modes of any plant model (`shaper_for_model`). The loop
applies one in front of any controller: backend.control.shaped.

A shaper is a train of impulses (amplitudes summing to 1) convolved with the reference; it
cancels the residual vibration of a mode (w, zeta) when

    V(w, zeta) = |sum_i A_i exp((zeta w + j w_d) t_i)| = 0,   w_d = w sqrt(1 - zeta^2).

The textbook shapers put their impulses at multiples of half the damped period; on a 3 ms
grid those times must be rounded, and rounding a 46 Hz mode's 10.9 ms half period to 12 ms
leaves a fifth of its vibration (tests/test_shaping.py). Here the impulses sit on the grid
ticks around the textbook times (each textbook impulse after the first split between the
two ticks around its time), and the amplitudes are solved so that the constraints hold
exactly there:

- ZV: V = 0 (real and imaginary parts) and sum 1: three impulses, at 0 and the two ticks
  around T/2 (T the damped period).
- ZVD: also dV/dw = 0 (robust to a frequency error): five, at 0 and around T/2 and T.
- EI (extra-insensitive, Singhose): V(w0) = Vtol (5 % by default) with dV/dw(w0) = 0, a
  hump of Vtol at the design frequency between two zeros: wider insensitivity than ZVD for
  the same duration. Five ticks as ZVD's; the amplitudes are those of sum 1 and V = 0 at
  w0 (1 - a) and w0 (1 + b), with a, b solved so that V(w0) = Vtol and dV/dw(w0) = 0 hold
  on the grid (textbook undamped EI: a = b = 0.14 at 5 %). Measured on the modes of Tables
  2-2/2-3 at 0 g and 380 g (each mode's own shaper, tests/test_shaping.py): the band of
  frequencies where V <= 5 % is w0 x 0.96..1.04 for ZV (width 0.07), 0.83..1.18 for ZVD
  (0.31..0.34) and 0.77..1.25 for EI (0.43..0.48).

Several modes: the shapers of each are convolved (the residual of each factor vanishes,
so the product's does). Amplitudes may come out negative only for modes near the
Nyquist rate; `design_shaper` refuses those (a negative impulse can exceed the motor's
current at a step).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from backend.control.names import SHAPER_KINDS as KINDS
from hardware.params import SAMPLE_PERIOD_S, PayloadModel

Kind = Literal["zv", "zvd", "ei"]
EI_VTOL = 0.05
"""The EI shaper's residual vibration at the design frequency (Singhose's usual 5 %)."""
MERGE_TOLERANCE = 0.05
"""`shaper_for_model` shapes two modes closer than this (relative) as one."""


@dataclass(frozen=True)
class Shaper:
    """Impulses at `ticks` (sample periods of `dt`) with `amplitudes` (sum 1)."""

    ticks: tuple[int, ...]
    amplitudes: tuple[float, ...]
    dt: float

    @property
    def duration_s(self) -> float:
        """The delay the shaper adds to a move."""
        return self.ticks[-1] * self.dt

    def taps(self) -> np.ndarray:
        """The shaper as an FIR filter on the sample grid (taps[k] at tick k)."""
        taps = np.zeros(self.ticks[-1] + 1)
        np.add.at(taps, list(self.ticks), self.amplitudes)
        return taps


def residual(shaper: Shaper, omega: float, damping: float) -> float:
    """V(w, zeta): the shaped residual vibration of a mode relative to the unshaped one."""
    t = np.asarray(shaper.ticks) * shaper.dt
    wd = omega * math.sqrt(1.0 - damping**2)
    phasors = np.asarray(shaper.amplitudes) * np.exp((damping * omega + 1j * wd) * t)
    return float(abs(phasors.sum()) / np.exp(damping * omega * t[-1]))


def _rows(t: np.ndarray, omega: float, damping: float, derivative: bool) -> list[np.ndarray]:
    """Real and imaginary rows of V (or of dV/dw) as linear functions of the amplitudes."""
    wd = omega * math.sqrt(1.0 - damping**2)
    e = np.exp((damping * omega + 1j * wd) * t)
    if derivative:
        e = e * t
    return [e.real, e.imag]


def _ei_amplitudes(t: np.ndarray, omega: float, damping: float, vtol: float) -> np.ndarray:
    """EI on the ticks `t` [s]: sum 1 and V = 0 at w0 (1 - a), w0 (1 + b), with (a, b) such
    that V(w0) = vtol and dV/dw(w0) = 0."""
    import scipy.optimize

    def amplitudes(spread: np.ndarray) -> np.ndarray:
        low, high = omega * (1.0 - spread[0]), omega * (1.0 + spread[1])
        rows = [np.ones(len(t)), *_rows(t, low, damping, False), *_rows(t, high, damping, False)]
        return np.linalg.solve(np.array(rows), np.array([1.0, 0.0, 0.0, 0.0, 0.0]))

    def v(amps: np.ndarray, w: float) -> float:  # `residual`'s V
        wd = w * math.sqrt(1.0 - damping**2)
        return float(abs((amps * np.exp((damping * w + 1j * wd) * (t - t[-1]))).sum()))

    h = 1e-6 * omega

    def conditions(spread: np.ndarray) -> list[float]:
        amps = amplitudes(spread)
        slope = (v(amps, omega + h) - v(amps, omega - h)) / (2.0 * h)
        return [v(amps, omega) - vtol, slope * omega]

    guess = 2.0 * math.acos((1.0 - vtol) / (1.0 + vtol)) / (2.0 * math.pi)  # textbook spread
    spread, _, found, _ = scipy.optimize.fsolve(conditions, [guess, guess], full_output=True)
    if found != 1 or max(abs(c) for c in conditions(spread)) > 1e-9:
        raise ValueError(f"no EI shaper with Vtol {vtol:g} on this grid for omega {omega:g}")
    return amplitudes(spread)


def _mode_shaper(
    kind: Kind, omega: float, damping: float, dt: float, vtol: float = EI_VTOL
) -> Shaper:
    wd = omega * math.sqrt(1.0 - damping**2)
    half = math.pi / wd
    # Each textbook impulse after the first is split between the two ticks around its time.
    ticks = sorted(
        {0}
        | {
            math.floor(i * half / dt) + d
            for i in range(1, 2 if kind == "zv" else 3)
            for d in (0, 1)
        }
    )
    n_impulses = 3 if kind == "zv" else 5
    if len(ticks) < n_impulses or ticks[1] == 0:
        raise ValueError(
            f"a {wd / (2 * math.pi):.1f} Hz mode's half period is under one sample of"
            f" {dt * 1e3:g} ms: it cannot be shaped on this grid"
        )
    t = np.asarray(ticks) * dt
    if kind == "ei":
        amplitudes = _ei_amplitudes(t, omega, damping, vtol)
    else:
        rows = [np.ones(len(t)), *_rows(t, omega, damping, derivative=False)]
        rhs = [1.0, 0.0, 0.0]
        if kind == "zvd":
            rows += _rows(t, omega, damping, derivative=True)
            rhs += [0.0, 0.0]
        amplitudes = np.linalg.solve(np.array(rows), np.array(rhs))
    if np.any(amplitudes < -1e-12):
        raise ValueError(
            f"the {kind} shaper of a {wd / (2 * math.pi):.1f} Hz mode needs a negative impulse"
            f" on a {dt * 1e3:g} ms grid"
        )
    return Shaper(tuple(int(k) for k in ticks), tuple(float(a) for a in amplitudes), dt)


def convolve(a: Shaper, b: Shaper) -> Shaper:
    """The shaper that applies `a` then `b` (impulses on the same grid)."""
    taps = np.convolve(a.taps(), b.taps())
    ticks = np.flatnonzero(taps)
    return Shaper(tuple(int(k) for k in ticks), tuple(float(taps[k]) for k in ticks), a.dt)


def design_shaper(
    kind: Kind,
    modes: Sequence[tuple[float, float]],
    dt: float = SAMPLE_PERIOD_S,
    vtol: float = EI_VTOL,
) -> Shaper:
    """The `kind` shaper cancelling every mode (omega [rad/s], damping) on the `dt` grid
    (EI: to `vtol` at each mode's frequency)."""
    if kind not in KINDS:
        raise ValueError(f"shaper must be one of {', '.join(KINDS)}, got {kind!r}")
    if not modes:
        raise ValueError("a shaper needs at least one mode")
    for omega, damping in modes:
        if not (0.0 < omega < math.inf and 0.0 <= damping < 1.0):
            raise ValueError(f"mode needs 0 < omega and 0 <= damping < 1, got {omega}, {damping}")
    shaper = Shaper((0,), (1.0,), dt)
    for omega, damping in modes:
        shaper = convolve(shaper, _mode_shaper(kind, omega, damping, dt, vtol))
    return shaper


def model_modes(
    model: PayloadModel, tolerance: float = MERGE_TOLERANCE
) -> list[tuple[float, float]]:
    """The distinct modes (omega [rad/s], damping) of a model's base and second gauges:
    modes within `tolerance` (relative) of one already kept are one mode (the two gauges
    see the beam's same modes: 8.5 Hz in both at 0 g, 22 and 21 Hz), shaped at the
    frequencies' mean and the lower damping (the less damped rings longer)."""
    kept: list[list[float]] = []  # [omega, damping, count]
    for mode in sorted((*model.base_modes, *model.second_modes), key=lambda m: m.omega):
        if kept and mode.omega - kept[-1][0] <= tolerance * mode.omega:
            omega, damping, count = kept[-1]
            kept[-1] = [
                (omega * count + mode.omega) / (count + 1),
                min(damping, mode.damping),
                count + 1,
            ]
        else:
            kept.append([mode.omega, mode.damping, 1])
    return [(omega, damping) for omega, damping, _ in kept]


def shaper_for_model(
    kind: Kind, model: PayloadModel, dt: float = SAMPLE_PERIOD_S, vtol: float = EI_VTOL
) -> Shaper:
    """The `kind` shaper for every distinct mode of `model` (thesis or identified, see
    `model_modes`) on the `dt` grid."""
    return design_shaper(kind, model_modes(model), dt, vtol)
