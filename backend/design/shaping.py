"""Input shapers for the reference (issue 12 §2): ZV and ZVD, multi-mode, designed on the
loop's sample grid. (EI and the shaper in the loop, in front of every controller, are still
to come.)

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

from hardware.params import SAMPLE_PERIOD_S

Kind = Literal["zv", "zvd"]
KINDS: tuple[Kind, ...] = ("zv", "zvd")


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


def _mode_shaper(kind: Kind, omega: float, damping: float, dt: float) -> Shaper:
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
    kind: Kind, modes: Sequence[tuple[float, float]], dt: float = SAMPLE_PERIOD_S
) -> Shaper:
    """The `kind` shaper cancelling every mode (omega [rad/s], damping) on the `dt` grid."""
    if kind not in KINDS:
        raise ValueError(f"shaper must be one of {', '.join(KINDS)}, got {kind!r}")
    if not modes:
        raise ValueError("a shaper needs at least one mode")
    for omega, damping in modes:
        if not (0.0 < omega < math.inf and 0.0 <= damping < 1.0):
            raise ValueError(f"mode needs 0 < omega and 0 <= damping < 1, got {omega}, {damping}")
    shaper = Shaper((0,), (1.0,), dt)
    for omega, damping in modes:
        shaper = convolve(shaper, _mode_shaper(kind, omega, damping, dt))
    return shaper
