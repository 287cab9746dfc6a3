"""Identification experiments as plans the loop executes tick by tick.

A plan is pure data: `value(k)` is the excitation at tick k (t = k dt) - a reference angle
[rad] for a closed-loop plan, a motor current [A] for an open-loop one - from scalar math
or a precomputed tuple, so it allocates no array and may run inside the 3 ms loop. The run
lasts `n_ticks` ticks; progress is k / n_ticks. After the last tick the worker returns to
the safe state (zero current). A closed-loop plan also names its controller and gains
(`backend.control.registry.build_controller(plan.controller, plan.gains)`).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S

PlanMode = Literal["closed_loop_reference", "open_loop_current"]
CLOSED_LOOP: PlanMode = "closed_loop_reference"
OPEN_LOOP: PlanMode = "open_loop_current"


class ExcitationPlan(Protocol):
    """What the worker needs to drive an experiment."""

    mode: PlanMode
    dt: float

    @property
    def n_ticks(self) -> int: ...

    def value(self, k: int) -> float: ...


def samples(plan: ExcitationPlan) -> np.ndarray:
    """All values of a plan, ticks 0 … n_ticks - 1 (offline use)."""
    return np.array([plan.value(k) for k in range(plan.n_ticks)])


def _positive(name: str, value: float) -> None:
    if not 0.0 < value < math.inf:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")


def _count(name: str, value: int, minimum: int = 1) -> None:
    if not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _current(name: str, value: float) -> None:
    if not 0.0 < value <= MOTOR_CURRENT_LIMIT_A:
        raise ValueError(
            f"{name} must be in (0, {MOTOR_CURRENT_LIMIT_A}] A (motor limit), got {value!r}"
        )


@dataclass(frozen=True)
class SquareWavePlan:
    """Algorithm I (Sec 2.2.1): closed-loop PD, square-wave reference 0 -> amplitude -> 0 ….

    Thesis values: PD 1.3 A/rad, 0.62 A s/rad; four periods of 10 s; 100 deg.
    """

    amplitude_deg: float = 100.0
    period_s: float = 10.0
    periods: int = 4
    kp: float = 1.3
    kd: float = 0.62
    dt: float = SAMPLE_PERIOD_S
    mode: PlanMode = field(default=CLOSED_LOOP, init=False)
    controller: str = field(default="pd", init=False)

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude_deg) or self.amplitude_deg == 0.0:
            raise ValueError(f"amplitude_deg must be finite and non-zero, got {self.amplitude_deg}")
        _positive("period_s", self.period_s)
        _positive("dt", self.dt)
        if self.period_s < 4.0 * self.dt:
            raise ValueError(f"period_s {self.period_s} is shorter than four ticks")
        _count("periods", self.periods)
        for name in ("kp", "kd"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"gain {name} must be finite")

    @property
    def gains(self) -> dict[str, float]:
        return {"kp": self.kp, "kd": self.kd}

    @property
    def n_ticks(self) -> int:
        return round(self.periods * self.period_s / self.dt)

    @property
    def fundamental_hz(self) -> float:
        return 1.0 / self.period_s

    def value(self, k: int) -> float:
        phase = (k * self.dt / self.period_s) % 1.0
        return math.radians(self.amplitude_deg) if phase < 0.5 else 0.0


@dataclass(frozen=True)
class SteppedSinePlan:
    """Algorithm II (Sec 2.2.2): open-loop sine currents, one frequency after the other.

    Each segment starts at phase 0, settles for `settle_s` (rounded up to whole periods),
    then runs `periods` periods - the analysis window. Frequencies are snapped so that the
    window is a whole number of ticks, so the window holds whole periods exactly.
    """

    frequencies_hz: tuple[float, ...]
    amplitude_a: float = 4.0
    periods: int = 4
    settle_s: float = 3.0
    dt: float = SAMPLE_PERIOD_S
    mode: PlanMode = field(default=OPEN_LOOP, init=False)
    window_ticks: tuple[int, ...] = field(init=False, repr=False)
    starts: tuple[int, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _current("amplitude_a", self.amplitude_a)
        _positive("dt", self.dt)
        _count("periods", self.periods)
        if not 0.0 <= self.settle_s < math.inf:
            raise ValueError(f"settle_s must be finite and >= 0, got {self.settle_s!r}")
        if len(self.frequencies_hz) == 0:
            raise ValueError("a stepped sine needs at least one frequency")
        nyquist = 0.5 / self.dt
        windows, freqs, starts, start = [], [], [], 0
        for f in self.frequencies_hz:
            if not 0.0 < f < 0.25 / self.dt:
                raise ValueError(f"frequency {f!r} Hz must be in (0, {nyquist / 2:g}) Hz")
            window = round(self.periods / (f * self.dt))
            f = self.periods / (window * self.dt)
            settle = round(math.ceil(self.settle_s * f) / (f * self.dt))
            freqs.append(f)
            windows.append(window)
            starts.append(start)
            start += settle + window
        starts.append(start)
        object.__setattr__(self, "frequencies_hz", tuple(freqs))
        object.__setattr__(self, "window_ticks", tuple(windows))
        object.__setattr__(self, "starts", tuple(starts))

    @property
    def n_ticks(self) -> int:
        return self.starts[-1]

    def window(self, i: int) -> slice:
        """Ticks of segment i's analysis window (its last `periods` periods)."""
        end = self.starts[i + 1]
        return slice(end - self.window_ticks[i], end)

    def value(self, k: int) -> float:
        i = bisect.bisect_right(self.starts, k) - 1
        if not 0 <= i < len(self.frequencies_hz):
            return 0.0
        j = k - self.starts[i]
        return self.amplitude_a * math.sin(2.0 * math.pi * self.frequencies_hz[i] * j * self.dt)

    @property
    def duration_s(self) -> float:
        return self.n_ticks * self.dt


def log_frequencies(f_min_hz: float, f_max_hz: float, points: int) -> tuple[float, ...]:
    """`points` log-spaced frequencies from f_min_hz to f_max_hz."""
    _positive("f_min_hz", f_min_hz)
    if not f_min_hz < f_max_hz < math.inf or points < 2:
        raise ValueError(f"need 0 < f_min < f_max and points >= 2, got {f_min_hz}, {f_max_hz}")
    return tuple(float(f) for f in np.geomspace(f_min_hz, f_max_hz, points))


def algorithm_ii_plan(
    f_min_hz: float = 0.5,
    f_max_hz: float = 60.0,
    points: int = 80,
    amplitude_a: float = 4.0,
    settle_s: float = 3.0,
    dt: float = SAMPLE_PERIOD_S,
) -> SteppedSinePlan:
    """Algorithm II's sweep: 0.5 … 60 Hz, 4 A, four periods each after settling."""
    return SteppedSinePlan(
        log_frequencies(f_min_hz, f_max_hz, points), amplitude_a, settle_s=settle_s, dt=dt
    )


@dataclass(frozen=True)
class RampPlan:
    """Friction (Sec 2.2.3.1): slow current ramps 0 -> +peak -> 0 -> -peak -> 0.

    Each of the four legs lasts peak_a / rate_a_per_s; `rest_s` at zero before each rise.
    """

    peak_a: float = 0.8
    rate_a_per_s: float = 0.02
    rest_s: float = 2.0
    dt: float = SAMPLE_PERIOD_S
    mode: PlanMode = field(default=OPEN_LOOP, init=False)

    def __post_init__(self) -> None:
        _current("peak_a", self.peak_a)
        _positive("rate_a_per_s", self.rate_a_per_s)
        _positive("dt", self.dt)
        if not 0.0 <= self.rest_s < math.inf:
            raise ValueError(f"rest_s must be finite and >= 0, got {self.rest_s!r}")

    @property
    def leg_ticks(self) -> int:
        return round(self.peak_a / self.rate_a_per_s / self.dt)

    @property
    def rest_ticks(self) -> int:
        return round(self.rest_s / self.dt)

    @property
    def half_ticks(self) -> int:
        """Ticks of one direction: rest, rise, fall."""
        return self.rest_ticks + 2 * self.leg_ticks

    @property
    def n_ticks(self) -> int:
        return 2 * self.half_ticks

    def value(self, k: int) -> float:
        sign = 1.0 if k < self.half_ticks else -1.0
        j = k % self.half_ticks - self.rest_ticks
        legs = self.leg_ticks
        if j < 0 or k >= self.n_ticks:
            return 0.0
        level = j if j < legs else 2 * legs - j
        return sign * self.peak_a * level / legs


def schroeder_phases(n: int) -> np.ndarray:
    """Schroeder's phases for n equal-amplitude components: low crest factor."""
    k = np.arange(1, n + 1)
    return -np.pi * k * (k - 1) / n


@dataclass(frozen=True)
class MultisinePlan:
    """Open-loop multisine current: Schroeder-phased harmonics of one period, repeated.

    The signal is periodic with `period_ticks`; `settle_periods` are discarded, the
    remaining `periods` are the analysis window. Harmonic indices are log spaced between
    f_min and f_max (every harmonic at the low end). Scaled to `peak_a`.
    """

    f_min_hz: float = 0.5
    f_max_hz: float = 60.0
    components: int = 60
    period_s: float = 2.0
    periods: int = 4
    settle_periods: int = 2
    peak_a: float = 4.0
    dt: float = SAMPLE_PERIOD_S
    mode: PlanMode = field(default=OPEN_LOOP, init=False)
    harmonics: tuple[int, ...] = field(init=False, repr=False)
    table: tuple[float, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _current("peak_a", self.peak_a)
        _positive("dt", self.dt)
        _positive("period_s", self.period_s)
        _count("periods", self.periods)
        _count("settle_periods", self.settle_periods, 0)
        n = self.period_ticks
        f0 = 1.0 / (n * self.dt)
        lo, hi = math.ceil(self.f_min_hz / f0 - 0.01), math.floor(self.f_max_hz / f0 + 0.01)
        if not 1 <= lo <= hi < n // 4:
            raise ValueError(
                f"no harmonic of {f0:g} Hz between {self.f_min_hz} and {self.f_max_hz} Hz "
                f"below a quarter of the sampling rate"
            )
        if not 1 <= self.components <= hi - lo + 1:
            raise ValueError(f"components must be in 1..{hi - lo + 1}, got {self.components!r}")
        harmonics = _log_harmonics(lo, hi, self.components)
        j = np.arange(n)
        phases = schroeder_phases(len(harmonics))
        x = np.cos(2.0 * np.pi * np.outer(j, harmonics) / n + phases).sum(axis=1)
        x *= self.peak_a / np.abs(x).max()
        object.__setattr__(self, "harmonics", tuple(int(h) for h in harmonics))
        object.__setattr__(self, "table", tuple(float(v) for v in x))

    @property
    def period_ticks(self) -> int:
        return round(self.period_s / self.dt)

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.array(self.harmonics) / (self.period_ticks * self.dt)

    @property
    def amplitude_a(self) -> float:
        """Amplitude of each component [A]."""
        return self.peak_a / max(abs(v) for v in self.table)

    @property
    def n_ticks(self) -> int:
        return (self.settle_periods + self.periods) * self.period_ticks

    @property
    def window(self) -> slice:
        return slice(self.settle_periods * self.period_ticks, self.n_ticks)

    @property
    def duration_s(self) -> float:
        return self.n_ticks * self.dt

    def value(self, k: int) -> float:
        return self.table[k % self.period_ticks] if 0 <= k < self.n_ticks else 0.0


def _log_harmonics(lo: int, hi: int, n: int) -> np.ndarray:
    """n distinct integers in lo..hi, as near log spacing as integers allow."""
    h = np.round(np.geomspace(lo, hi, n)).astype(int)
    for i in range(1, n):
        h[i] = max(h[i], h[i - 1] + 1)
    h[-1] = min(h[-1], hi)
    for i in range(n - 2, -1, -1):
        h[i] = min(h[i], h[i + 1] - 1)
    return h
