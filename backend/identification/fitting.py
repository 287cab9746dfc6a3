"""Transfer-function fits to measured frequency responses by Nelder-Mead (Sec 2.2.1).

The model is compared with the data as the data were taken: continuous G(s) behind a
zero-order hold, sampled at dt, and `delay_samples` ticks late. So a recorded run's hold
and delay bias nothing; the parameters are those of the continuous G(s). The cost is the
least-squares complex error in logarithms, sum |ln(G_model / G)|^2: the squared log
magnitude error plus the squared phase error [rad] at each point, so every point weighs
alike whatever its magnitude, and a vanishing model costs infinitely much.

Structures: first order b1 / (s + a1) (Eq 2-6), second order b1 / (s^2 + a2 s + a3)
(Eq 2-3 with a1 = 1, Eq 2-4), and a sum of modes A w^2 / (s^2 + 2 z w s + w^2) (Eq 2-10)
initialised by peak picking.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import control
import numpy as np
from scipy import optimize, signal

from backend.identification.frequency import FrequencyResponse


def first_order_response(
    b1: float, a1: float, omega: np.ndarray, dt: float, delay_samples: int
) -> np.ndarray:
    """b1 / (s + a1) behind a zero-order hold at dt, `delay_samples` late, at omega."""
    z = np.exp(1j * omega * dt)
    p = math.exp(-a1 * dt)
    return b1 / a1 * (1.0 - p) / (z - p) * z ** (-delay_samples)


def rigid_tf(b1: float, a2: float, a3: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (num, den) in z of G_R = b1 / (s (s^2 + a2 s + a3)) behind a ZOH at dt.

    G_R(s) / s = c2 / s^2 + c1 / s + sum r_i / (s - l_i), with c2 = G_1(0),
    c1 = G_1'(0) = -b1 a2 / a3^2, r_i = b1 / (l_i^2 (l_i - l_j)); held and sampled:
    c2 dt / (z - 1) + c1 + sum r_i (z - 1) / (z - exp(l_i dt)).
    """
    l1, l2 = np.roots([1.0, a2, a3]).astype(complex)
    p1, p2 = np.exp(l1 * dt), np.exp(l2 * dt)
    num = np.polyadd(b1 / a3 * dt * np.poly([p1, p2]), -b1 * a2 / a3**2 * np.poly([1.0, p1, p2]))
    for mine, other, p_other in ((l1, l2, p2), (l2, l1, p1)):
        num = np.polyadd(num, b1 / (mine**2 * (mine - other)) * np.poly([1.0, 1.0, p_other]))
    return num.real, np.poly([1.0, p1, p2]).real


def rigid_response(
    b1: float, a2: float, a3: float, omega: np.ndarray, dt: float, delay_samples: int
) -> tuple[np.ndarray, np.ndarray]:
    """G_1 (speed) and G_R = G_1 / s (angle) behind a ZOH at dt, `delay_samples` late."""
    w = math.sqrt(a3)
    mode = Mode(w / (2.0 * math.pi), a2 / (2.0 * w), b1 / a3)
    z = np.exp(1j * omega * dt)
    num, den = rigid_tf(b1, a2, a3, dt)
    gr = np.polyval(num, z) / np.polyval(den, z) * z ** (-delay_samples)
    return modes_response([mode], omega, dt, delay_samples), gr


@dataclass(frozen=True)
class Mode:
    """One fitted mode A w^2 / (s^2 + 2 z w s + w^2)."""

    frequency_hz: float
    damping: float
    gain: float

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.frequency_hz


def modes_ss(modes: Sequence[Mode]) -> tuple[np.ndarray, ...]:
    """A sum of modes as block-diagonal (A, B, C) with one output."""
    n = 2 * len(modes)
    A, B, C = np.zeros((n, n)), np.zeros(n), np.zeros((1, n))
    for i, m in enumerate(modes):
        k = 2 * i
        A[k : k + 2, k : k + 2], B[k : k + 2], C[0, k : k + 2] = _mode_ss(m)
    return A, B, C


def _mode_ss(m: Mode) -> tuple[np.ndarray, ...]:
    w = m.omega
    return (
        np.array([[0.0, 1.0], [-(w**2), -2.0 * m.damping * w]]),
        np.array([0.0, m.gain * w**2]),
        np.array([1.0, 0.0]),
    )


def modes_response(
    modes: Sequence[Mode], omega: np.ndarray, dt: float, delay_samples: int
) -> np.ndarray:
    """A sum of modes behind a zero-order hold at dt, `delay_samples` late, at omega.

    With poles l1, l2 of a mode, G(s) / s = G(0) / s + sum r_i / (s - l_i), so the held
    and sampled mode is G(0) + sum r_i (z - 1) / (z - exp(l_i dt)).
    """
    z = np.exp(1j * omega * dt)
    total = np.zeros(len(omega), complex)
    for m in modes:
        w = m.omega
        root = w * np.sqrt(complex(m.damping**2 - 1.0))
        poles = (-m.damping * w + root, -m.damping * w - root)
        total += m.gain
        for mine, other in (poles, poles[::-1]):
            r = m.gain * w**2 / (mine * (mine - other))
            total += r * (z - 1.0) / (z - np.exp(mine * dt))
    return total * z ** (-delay_samples)


@dataclass(frozen=True)
class Goodness:
    """Residual and goodness of fit of one fit to its points.

    `residual`: the cost at the optimum, sum |ln(G_model / G)|^2; `fit_percent`:
    100 (1 - rms of |G_model / G - 1|); `median_fit_percent`: 100 (1 - median of
    |G_model / G - 1|), the typical point's (a few points off do not pull it down, most
    points off do; the quality gate's, see `gate`); rms magnitude error [dB] and phase
    error [deg].
    """

    residual: float
    fit_percent: float
    rms_magnitude_db: float
    rms_phase_deg: float
    n_points: int
    median_fit_percent: float

    @staticmethod
    def of(model: np.ndarray, data: np.ndarray) -> Goodness:
        ratio = model / data
        rel = np.abs(ratio - 1.0)
        return Goodness(
            residual=float(np.sum(np.abs(np.log(ratio)) ** 2)),
            fit_percent=float(100.0 * (1.0 - np.sqrt(np.mean(rel**2)))),
            rms_magnitude_db=float(np.sqrt(np.mean((20.0 * np.log10(np.abs(ratio))) ** 2))),
            rms_phase_deg=float(np.sqrt(np.mean(np.degrees(np.angle(ratio)) ** 2))),
            n_points=len(data),
            median_fit_percent=float(100.0 * (1.0 - np.median(rel))),
        )

    def as_dict(self) -> dict[str, float]:
        return dict(vars(self))


@dataclass(frozen=True)
class FirstOrderFit:
    """G_1 = b1 / (s + a1) (Eq 2-6)."""

    b1: float
    a1: float
    goodness: Goodness

    def sys(self) -> control.TransferFunction:
        return control.tf([self.b1], [1.0, self.a1])

    def as_dict(self) -> dict[str, float]:
        return {"b1": self.b1, "a1": self.a1, **self.goodness.as_dict()}


@dataclass(frozen=True)
class SecondOrderFit:
    """G_1 = b1 / (s^2 + a2 s + a3) (Eq 2-3 normalised, Eq 2-4)."""

    b1: float
    a2: float
    a3: float
    goodness: Goodness

    def sys(self) -> control.TransferFunction:
        return control.tf([self.b1], [1.0, self.a2, self.a3])

    def as_dict(self) -> dict[str, float]:
        return {"b1": self.b1, "a2": self.a2, "a3": self.a3, **self.goodness.as_dict()}


@dataclass(frozen=True)
class ModesFit:
    """A sum of modes (Eq 2-10), ordered by frequency."""

    modes: tuple[Mode, ...]
    goodness: Goodness

    def sys(self) -> control.TransferFunction:
        A, B, C = modes_ss(self.modes)
        return control.ss2tf(control.ss(A, B[:, None], C, 0.0))

    def as_dict(self) -> dict:
        return {"modes": [dict(vars(m)) for m in self.modes], **self.goodness.as_dict()}


def _check_points(omega: np.ndarray, data: np.ndarray, n_params: int) -> None:
    if len(data) < n_params + 1:
        raise ValueError(
            f"{len(data)} frequency-response points cannot fit {n_params} parameters "
            f"(need at least {n_params + 1})"
        )
    if not (np.all(np.isfinite(data)) and np.all(np.isfinite(omega))):
        raise ValueError("frequency response contains NaN or infinite points")
    if np.any(data == 0.0):
        raise ValueError("frequency response has zero points (no output at those frequencies)")
    if len(np.unique(omega)) < len(omega):
        raise ValueError("frequency-response points repeat a frequency")


def _minimise(cost: Callable[[np.ndarray], float], x0: np.ndarray, restarts: int = 1) -> np.ndarray:
    """Nelder-Mead from x0, restarted from its optimum to escape a collapsed simplex."""
    x = np.asarray(x0, float)
    for _ in range(restarts + 1):
        res = optimize.minimize(
            cost,
            x,
            method="Nelder-Mead",
            options={"maxiter": 500 * len(x), "xatol": 1e-5, "fatol": 1e-7, "adaptive": True},
        )
        x = res.x
    if not np.isfinite(res.fun):
        raise ValueError("the fit diverged: no finite cost near the initial guess")
    return x


def _log_cost(model: Callable[[np.ndarray], np.ndarray], data: np.ndarray):
    def cost(p: np.ndarray) -> float:
        with np.errstate(all="ignore"):
            value = float(np.sum(np.abs(np.log(model(p) / data)) ** 2))
        return value if math.isfinite(value) else math.inf

    return cost


def fit_first_order(
    omega: np.ndarray, data: np.ndarray, dt: float, delay_samples: int = 0
) -> FirstOrderFit:
    """Least-squares b1 / (s + a1) to points `data` at `omega` [rad/s]."""
    _check_points(omega, data, 2)

    def model(p: np.ndarray) -> np.ndarray:
        return first_order_response(*np.exp(p), omega, dt, delay_samples)

    # Start: the DC level and the corner where the phase passes -45 deg.
    a1 = float(omega[np.argmin(np.abs(np.angle(data) + np.pi / 4))])
    b1 = float(np.abs(data[0]) * math.hypot(omega[0], a1))
    p = _minimise(_log_cost(model, data), np.log([b1, a1]))
    b1, a1 = np.exp(p)
    return FirstOrderFit(float(b1), float(a1), Goodness.of(model(p), data))


def fit_second_order(
    omega: np.ndarray,
    data: np.ndarray,
    dt: float,
    delay_samples: int = 0,
    start: FirstOrderFit | None = None,
) -> SecondOrderFit:
    """Least-squares b1 / (s^2 + a2 s + a3), started from a first-order fit plus a fast pole."""
    _check_points(omega, data, 3)
    first = start or fit_first_order(omega, data, dt, delay_samples)
    fast = 5.0 * max(first.a1, float(omega.max()))

    def model(p: np.ndarray) -> np.ndarray:
        return rigid_response(*np.exp(p), omega, dt, delay_samples)[0]

    x0 = np.log([first.b1 * fast, first.a1 + fast, first.a1 * fast])
    p = _minimise(_log_cost(model, data), x0)
    b1, a2, a3 = np.exp(p)
    return SecondOrderFit(float(b1), float(a2), float(a3), Goodness.of(model(p), data))


def pick_peaks(
    frequency_hz: np.ndarray, data: np.ndarray, n_modes: int, dt: float, delay_samples: int
) -> list[Mode]:
    """Initial modes from the n most prominent magnitude peaks (Algorithm II step 4).

    At a lightly damped peak G ~ -j A / (2 z), so A = -2 z Im G once the hold's half
    sample and the delay are turned back; z from the half-power width of the peak. A
    peak beside a gap in the points (left out as clipped) starts mid-gap with z = 0.05
    (and gain 0: `fit_modes` solves the gains).
    """
    data = data * np.exp(2j * np.pi * frequency_hz * dt * (delay_samples + 0.5))
    mag = np.abs(data)
    peaks, props = signal.find_peaks(np.log(mag), prominence=0.0)
    if len(peaks) < n_modes:
        raise ValueError(
            f"found {len(peaks)} resonance peak(s) in the magnitude, expected {n_modes} modes"
        )
    top = np.sort(peaks[np.argsort(props["prominences"])[::-1][:n_modes]])
    step = np.diff(np.log(frequency_hz))
    gap = 1.5 * np.median(step)
    modes = []
    for i in top:
        f = float(frequency_hz[i])
        if i + 1 < len(mag) and step[i] > gap:
            modes.append(Mode(math.sqrt(f * frequency_hz[i + 1]), 0.05, 0.0))
            continue
        if i > 0 and step[i - 1] > gap:
            modes.append(Mode(math.sqrt(f * frequency_hz[i - 1]), 0.05, 0.0))
            continue
        half = mag[i] / math.sqrt(2.0)
        lo, hi = i, i
        while lo > 0 and mag[lo] > half:
            lo -= 1
        while hi < len(mag) - 1 and mag[hi] > half:
            hi += 1
        zeta = min(max(float(frequency_hz[hi] - frequency_hz[lo]) / (2.0 * f), 0.005), 0.2)
        modes.append(Mode(f, zeta, float(-2.0 * zeta * data[i].imag)))
    return modes


def fit_modes(
    frequency_hz: np.ndarray,
    data: np.ndarray,
    n_modes: int,
    dt: float,
    delay_samples: int = 0,
) -> ModesFit:
    """Least-squares sum of n_modes modes (Eq 2-10), initialised by `pick_peaks`."""
    if not isinstance(n_modes, int) or n_modes < 1:
        raise ValueError(f"number of modes must be a positive integer, got {n_modes!r}")
    omega = 2.0 * np.pi * np.asarray(frequency_hz, float)
    _check_points(omega, data, 3 * n_modes)
    frequency_hz = np.asarray(frequency_hz, float)
    start = pick_peaks(frequency_hz, data, n_modes, dt, delay_samples)
    f_lo, f_hi = 0.5 * frequency_hz.min(), 1.5 * frequency_hz.max()

    def modes_of(p: np.ndarray) -> list[Mode]:
        q = np.clip(p, -30.0, 30.0)
        return [
            Mode(math.exp(q[3 * i]), math.exp(q[3 * i + 1]), q[3 * i + 2]) for i in range(n_modes)
        ]

    def model(p: np.ndarray) -> np.ndarray:
        modes = modes_of(p)
        if not all(f_lo < m.frequency_hz < f_hi and m.damping < 1.0 for m in modes):
            return np.full(len(omega), np.nan)
        return modes_response(modes, omega, dt, delay_samples)

    def gains(fz: np.ndarray) -> np.ndarray:
        """Gains minimising the relative complex error for given frequencies, dampings."""
        unit = [Mode(math.exp(fz[2 * i]), math.exp(fz[2 * i + 1]), 1.0) for i in range(n_modes)]
        basis = np.column_stack([modes_response([m], omega, dt, delay_samples) for m in unit])
        a = basis / data[:, None]
        return np.linalg.lstsq(
            np.vstack([a.real, a.imag]), np.r_[np.ones(len(data)), np.zeros(len(data))], rcond=None
        )[0]

    def full(fz: np.ndarray) -> np.ndarray:
        return np.column_stack([fz.reshape(n_modes, 2), gains(fz)]).ravel()

    # Frequencies and dampings by Nelder-Mead with the gains solved linearly inside
    # (variable projection), then all parameters together on the log cost.
    cost = _log_cost(model, data)
    fz0 = np.ravel([[math.log(m.frequency_hz), math.log(m.damping)] for m in start])
    fz = _minimise(lambda fz: cost(full(fz)), fz0)
    p = _minimise(cost, full(fz))
    modes = tuple(sorted(modes_of(p), key=lambda m: m.frequency_hz))
    return ModesFit(modes, Goodness.of(model(p), data))


MAX_DELAY_SAMPLES = 3
"""The largest rig delay (ticks beyond the hold) `best_delay` tries by default."""

FitT = TypeVar("FitT")


def best_delay(
    fit: Callable[[int], FitT],
    residual: Callable[[FitT], float],
    delays: Sequence[int] = range(MAX_DELAY_SAMPLES + 1),
) -> tuple[int, FitT, dict[int, float]]:
    """The delay (ticks beyond the hold) whose fit leaves the smallest residual.

    `fit(d)` fits the data with delay d; the result of the best one is returned with the
    delay and every tried delay's residual. A delay the data do not have shows as a
    phase misfit growing with frequency (one tick off: about 40 times the true delay's
    residual on the thesis's strain sweep, 6 times on the multisine), so the minimum is
    sharp. Delays whose fit fails are
    skipped (residual inf); if all fail, the first one's error is raised.
    """
    best: tuple[int, FitT] | None = None
    tried: dict[int, float] = {}
    first_error: ValueError | None = None
    for d in delays:
        try:
            result = fit(d)
        except ValueError as exc:
            first_error = first_error or exc
            tried[d] = math.inf
            continue
        tried[d] = float(residual(result))
        if best is None or tried[d] < tried[best[0]]:
            best = (d, result)
    if best is None:
        if first_error is None:
            raise ValueError("no delay to try")
        raise first_error
    return best[0], best[1], tried


def points(response: FrequencyResponse, output: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The valid (unclipped) points (frequency_hz, response) of one output."""
    keep = response.valid[output]
    return response.frequency_hz[keep], response.response[output, keep]
