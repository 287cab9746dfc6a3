"""Step-response metrics of a run, vectorised over a batch (last axis = time).

Definitions (the reference's final value r_f, the step r_f - theta(0): the travel from
where the run started, not the reference's absolute value; integrals and times over the
sample times t, so a skipped deadline changes neither):
- iae [rad s]: integral of |r - theta| dt.
- overshoot: largest excursion beyond r_f in the step's direction, as a fraction of the step.
- settling_time_s: from the start until theta stays within 2 % of the step around r_f.
- settle_1deg_s: the same within +-1 deg of r_f.
  A settling time exists only where the record goes on for at least `SETTLE_HOLD_S` after
  the last entry into the band: inf (null in JSON) if it ends outside the band or enters
  it later than that before its end (a record too short to show it stays).
- steady_state_error_deg: mean of r - theta over the last second.
- peak_current_a: largest |effort|.
- base_strain_peak_v, second_strain_peak_v: largest |strain|.
- second_strain_settling_time_s: until |second strain| stays below 5 % of its peak (the
  same rule of existence).
- current_limit_fraction: the share of samples whose |effort| is at the current limit
  (within 1 % of it).
- step_deg: the step r_f - theta(0) [deg] the other metrics judge.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hardware.params import MOTOR_CURRENT_LIMIT_A

SETTLING_BAND = 0.02
SETTLE_BAND_DEG = 1.0
SETTLE_HOLD_S = 0.5
"""A settling time needs the record to go on this long inside the band after it entered."""
AT_LIMIT_FRACTION = 0.99
STRAIN_SETTLING_FRACTION = 0.05
STEADY_STATE_WINDOW_S = 1.0


@dataclass(frozen=True)
class Metrics:
    iae: float
    overshoot: float
    settling_time_s: float
    steady_state_error_deg: float
    peak_current_a: float
    base_strain_peak_v: float
    second_strain_peak_v: float
    second_strain_settling_time_s: float
    step_deg: float = math.nan
    settle_1deg_s: float = math.nan
    current_limit_fraction: float = math.nan

    def as_dict(self) -> dict[str, float | None]:
        """JSON-ready: an infinite settling time (never settled) becomes None."""
        return {k: (v if math.isfinite(v) else None) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class BatchMetrics:
    """The metrics of N runs, one array of shape (N,) per field of `Metrics`."""

    iae: np.ndarray
    overshoot: np.ndarray
    settling_time_s: np.ndarray
    steady_state_error_deg: np.ndarray
    peak_current_a: np.ndarray
    base_strain_peak_v: np.ndarray
    second_strain_peak_v: np.ndarray
    second_strain_settling_time_s: np.ndarray
    step_deg: np.ndarray
    settle_1deg_s: np.ndarray
    current_limit_fraction: np.ndarray

    def __getitem__(self, i: int) -> Metrics:
        return Metrics(**{k: float(v[i]) for k, v in asdict(self).items()})


def _settle_time(outside: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Time (from the first sample) of the first sample after which `outside` (…, T) is False
    for good; `t` (…, T+1): the sample times, then the time the last sample ends. inf where
    it is outside at the end or the record ends less than SETTLE_HOLD_S after that time:
    the one rule of every settling time."""
    n = outside.shape[-1]
    ends = np.broadcast_to(t, (*outside.shape[:-1], n + 1))
    last = n - 1 - np.argmax(outside[..., ::-1], axis=-1)
    after = np.take_along_axis(ends, last[..., None] + 1, -1)[..., 0]
    entered = np.where(outside.any(axis=-1), after, ends[..., 0])
    held = ends[..., -1] - entered >= SETTLE_HOLD_S - 1e-9
    return np.where(outside[..., -1] | ~held, np.inf, entered - ends[..., 0])


def step_metrics(
    dt: float,
    reference: np.ndarray,
    angle: np.ndarray,
    effort: np.ndarray,
    base_strain: np.ndarray,
    second_strain: np.ndarray,
    t: np.ndarray | None = None,
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
) -> BatchMetrics:
    """Metrics of runs sampled every dt; arrays shaped (T,) or (N, T); `current_limit_a`:
    the motor current limit the runs had.

    `t` (T,) or (N, T): the sample times where they are not k * dt (a loaded loop that
    skipped deadlines): integrals by the trapezoid rule across gaps, times from `t`."""
    reference, angle, effort, base_strain, second_strain = (
        np.atleast_2d(a) for a in (reference, angle, effort, base_strain, second_strain)
    )
    n = angle.shape[1]
    t = np.arange(n) * dt if t is None else np.asarray(t, dtype=np.float64)
    t = np.atleast_2d(t)
    ends = np.concatenate([t, t[:, -1:] + dt], axis=1)
    # Each sample stands for the time halfway to its neighbours (one period at the ends):
    # the trapezoid rule across a gap, exactly dt per sample where none was skipped.
    padded = np.concatenate([t[:, :1] - dt, t, t[:, -1:] + dt], axis=1)
    weight = 0.5 * (padded[:, 2:] - padded[:, :-2])
    error = reference - angle
    r_final = reference[:, -1]
    step = r_final - angle[:, 0]
    size = np.abs(step)
    safe_size = np.where(size > 0.0, size, 1.0)
    direction = np.where(step >= 0.0, 1.0, -1.0)
    beyond = np.max(direction[:, None] * (angle - r_final[:, None]), axis=1)
    overshoot = np.maximum(beyond, 0.0) / safe_size
    off = np.abs(angle - r_final[:, None])
    outside = off > SETTLING_BAND * safe_size[:, None]
    window = ends[:, 1:] > ends[:, -1:] - STEADY_STATE_WINDOW_S + 0.5 * dt
    window[:, -1] = True
    second_peak = np.max(np.abs(second_strain), axis=1)
    strain_outside = np.abs(second_strain) > STRAIN_SETTLING_FRACTION * second_peak[:, None]
    return BatchMetrics(
        iae=np.sum(np.abs(error) * weight, axis=1),
        overshoot=overshoot,
        settling_time_s=_settle_time(outside, ends),
        steady_state_error_deg=np.degrees(np.sum(error * window, axis=1) / np.sum(window, axis=1)),
        peak_current_a=np.max(np.abs(effort), axis=1),
        base_strain_peak_v=np.max(np.abs(base_strain), axis=1),
        second_strain_peak_v=second_peak,
        second_strain_settling_time_s=_settle_time(strain_outside, ends),
        step_deg=np.degrees(step),
        settle_1deg_s=_settle_time(off > math.radians(SETTLE_BAND_DEG), ends),
        current_limit_fraction=np.mean(
            np.abs(effort) >= AT_LIMIT_FRACTION * current_limit_a, axis=1
        ),
    )


def band_rms(x: np.ndarray, dt: float, low_hz: float, high_hz: float) -> float:
    """RMS of the part of `x` (sampled every dt, mean removed) between low_hz and high_hz,
    from its periodogram (Parseval): how strong one mode is in a record (Figure 4-3)."""
    from scipy import signal

    if len(x) < 2:
        raise ValueError(f"band RMS needs at least two samples, got {len(x)}")
    f, power = signal.periodogram(np.asarray(x, dtype=float), fs=1.0 / dt, detrend="constant")
    band = (f >= low_hz) & (f <= high_hz)
    return float(np.sqrt(np.sum(power[band]) * (f[1] - f[0])))
