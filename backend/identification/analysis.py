"""The thesis's identification experiments analysed: Algorithm I, Algorithm II, friction.

Every function takes the recorded columns of a run (`Signals`, as `flexlab simulate --csv`
writes them, or a rig's run) and returns a frozen result. `delay_samples` is the rig's
delay from a recorded effort to the motor, beyond the zero-order hold (0 for flexlab's own
loop and simulator, whose sample at tick k is read before effort k is applied; often 1 on
a rig). The strain analysis estimates it when it is None (`fitting.best_delay`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import integrate, optimize, signal

from backend.identification.fitting import (
    FirstOrderFit,
    ModesFit,
    SecondOrderFit,
    best_delay,
    fit_first_order,
    fit_modes,
    fit_second_order,
    points,
    rigid_response,
    rigid_tf,
)
from backend.identification.frequency import (
    FrequencyResponse,
    frequency_response,
    unclipped_response,
)
from backend.identification.plans import MultisinePlan, SteppedSinePlan, samples
from backend.simulation.runner import Signals
from hardware.params import FRICTION, Friction
from hardware.sensors import ADC_LSB_V, ADC_RANGE_V

CLIP_LEVEL = ADC_RANGE_V - 1.5 * ADC_LSB_V
"""|value| at or above which a strain sample is taken as A/D saturation (unit calibration)."""


def _check_signals(s: Signals, min_samples: int) -> None:
    n = len(s.t)
    for name in ("reference", "angle", "speed", "base_strain", "second_strain", "effort"):
        column = np.asarray(getattr(s, name))
        if column.shape != (n,):
            raise ValueError(f"column {name} has shape {column.shape}, expected ({n},)")
        if not np.all(np.isfinite(column)):
            raise ValueError(f"column {name} contains NaN or infinite samples")
    if n < min_samples:
        raise ValueError(f"the run has {n} samples, this experiment needs at least {min_samples}")


@dataclass(frozen=True)
class SegmentFit:
    """G_1 = b1 / (s^2 + a2 s + a3) fitted in the time domain, friction compensated.

    Fitted on the engaged, moving part of each step of the square wave (from 0.1 s after
    the edge to the first sign change of the current, or to where the arm stops, whichever
    comes first), where the arm obeys the linear model driven by u - u_C sgn(omega) - K omega
    (Eq 2-19): the output error of the shaft angle, initial state free per segment, so
    every step counts, the first one from wherever the arm started included.
    `rms_angle_error_rad` over them; `fit_percent`: 100 (1 - |error| / |angle about each
    segment's mean|). `friction`: the u_C and K used.
    """

    b1: float
    a2: float
    a3: float
    rms_angle_error_rad: float
    fit_percent: float
    segments: int
    friction: Friction

    def as_dict(self) -> dict[str, float]:
        out = {k: v for k, v in vars(self).items() if k != "friction"}
        out["kinetic_a"] = self.friction.kinetic_a
        out["viscous_a_per_rad_s"] = self.friction.viscous_a_per_rad_s
        return out


@dataclass(frozen=True)
class RigidIdentification:
    """Algorithm I (Sec 2.2.1) at the square wave's odd harmonics.

    `speed_response`: G_c, u -> omega, from G_a (P effort -> omega) as G_a / (1 - kd G_a)
    (step 3); `angle_response`: G_b, r -> theta (step 2); `first_order`, `second_order`:
    fits to G_c (step 4, Eq 2-6, 2-4); `closed_loop_predicted`: T from the second-order
    fit and the PD (step 5), with `closed_loop_rms_error` relative to G_b (Figure 2-9);
    `compensated`: the friction-compensated fit (None without a friction model).
    """

    frequency_hz: np.ndarray
    speed_response: np.ndarray
    angle_response: np.ndarray
    first_order: FirstOrderFit
    second_order: SecondOrderFit
    closed_loop_predicted: np.ndarray
    closed_loop_rms_error: float
    compensated: SegmentFit | None


def closed_loop_response(
    fit: SecondOrderFit, kp: float, kd: float, omega: np.ndarray, dt: float, delay_samples: int
) -> np.ndarray:
    """T = kp G_R / (1 + kp G_R + kd G_1), r -> theta, PD with D on the measured speed."""
    g1, gr = rigid_response(fit.b1, fit.a2, fit.a3, omega, dt, delay_samples)
    return kp * gr / (1.0 + kp * gr + kd * g1)


def sample_period(t: np.ndarray) -> float:
    """The run's tick period: the median step of its time column.

    A real-time run on a loaded machine can skip a deadline (one step of 2 dt); on the
    simulated backends the plant still advanced one period per tick, so the median is the
    period the data were taken at, wherever the skip fell.
    """
    steps = np.diff(t)
    dt = float(np.median(steps)) if len(steps) else math.nan
    if not dt > 0.0 or np.any(steps <= 0.0):
        raise ValueError("the time column must increase")
    return dt


def identify_rigid(
    s: Signals,
    kp: float = 1.3,
    kd: float = 0.62,
    period_s: float = 10.0,
    max_frequency_hz: float = 1.0,
    settle_periods: int = 1,
    delay_samples: int = 0,
    friction: Friction | None = FRICTION,
) -> RigidIdentification:
    """Algorithm I on a closed-loop square-wave run (the first `settle_periods` skipped)."""
    _check_signals(s, 3)
    dt = sample_period(s.t)
    n_period = period_s / dt
    # A run of whole periods can be one tick short of them (rounded period lengths).
    periods = int((len(s.t) + 1) / n_period + 1e-6) - settle_periods
    if periods < 1:
        raise ValueError(
            f"the run lasts {len(s.t) * dt:g} s: not {settle_periods + 1} periods of {period_s:g} s"
        )
    if np.ptp(s.reference) == 0.0:
        raise ValueError("the reference never changes: not a square-wave run")
    if np.max(np.abs(s.speed)) < 10.0 * ADC_LSB_V:
        raise ValueError("the shaft never moves: the speed column stays at zero")
    harmonics = np.arange(1, max(int(max_frequency_hz * period_s), 1) + 1, 2) / period_s
    if len(harmonics) < 4:
        raise ValueError(f"max_frequency_hz {max_frequency_hz} leaves fewer than 4 harmonics")
    window = [slice(round(settle_periods * n_period), round((settle_periods + periods) * n_period))]
    windows = window * len(harmonics)
    p_effort = kp * (s.reference - s.angle)
    g_a = frequency_response(p_effort, s.speed, harmonics, dt, windows).response[0]
    g_b = frequency_response(s.reference, s.angle, harmonics, dt, windows).response[0]
    g_c = g_a / (1.0 - kd * g_a)
    omega = 2.0 * np.pi * harmonics
    first = fit_first_order(omega, g_c, dt, delay_samples)
    second = fit_second_order(omega, g_c, dt, delay_samples, start=first)
    predicted = closed_loop_response(second, kp, kd, omega, dt, delay_samples)
    error = float(np.sqrt(np.mean(np.abs(predicted / g_b - 1.0) ** 2)))
    compensated = None
    if friction is not None:
        compensated = _segment_fit(s, dt, friction, delay_samples, second)
    result = RigidIdentification(harmonics, g_c, g_b, first, second, predicted, error, compensated)
    check_rigid(result, dt)
    return result


MIN_FIT_PERCENT = 30.0
"""The second-order fit of G_c, when it is the model, is degenerate below this fit_percent
(healthy on the simulator: 65 %). The first order is held to no goodness: it misses the
phase by nature (Figure 2-7)."""
MIN_SEGMENT_FIT_PERCENT = 98.0
"""The friction-compensated fit is degenerate below this fit_percent (healthy on the
simulator: 99.7 %; the b1 ~ 0 fit of a first step left stuck by stiction: 96 %)."""
MAX_COMPENSATION_RATIO = 10.0
"""The compensated b1 may differ from the plain second-order b1 by at most this factor
(friction biases the plain fit by about 2)."""


def check_rigid(r: RigidIdentification, dt: float) -> None:
    """ValueError naming the fit and what is wrong if the model's fit of `r` is degenerate:
    a coefficient not finite or not positive, a pole beyond the Nyquist frequency (the
    structure collapsed), its goodness far off, or a compensated b1 the frequency response
    does not support (b1 ~ 0).

    The model is the compensated fit when there is one, else the second order (with the
    first order checked beside it). With a compensated fit the frequency-domain fits are
    its cross-check only while they are sound: at 380 g on the default simulator the PD's
    stiction stops (up to u_C / kp = 14 deg short) bend G_c until its fits collapse (a
    pole at 1e4 rad/s), while the compensated fit, on the moving segments only, finds G_1
    within 0.1 % at 99.8 % fit; so then the compensated fit is judged on its own."""
    first, second, c = r.first_order, r.second_order, r.compensated
    frequency_fits = [
        ("first-order", {"b1": first.b1, "a1": first.a1}),
        ("second-order", {"b1": second.b1, "a2": second.a2, "a3": second.a3}),
    ]
    problems = [_degenerate(name, k, dt) for name, k in frequency_fits]
    if c is None:
        for problem in problems:
            if problem is not None:
                raise ValueError(problem)
        if not second.goodness.fit_percent >= MIN_FIT_PERCENT:
            raise ValueError(
                f"degenerate second-order fit of G_1: fit {second.goodness.fit_percent:.1f} %"
                f" (needs >= {MIN_FIT_PERCENT:g} %)"
            )
        return
    problem = _degenerate("friction-compensated", {"b1": c.b1, "a2": c.a2, "a3": c.a3}, dt)
    if problem is None and not c.fit_percent >= MIN_SEGMENT_FIT_PERCENT:
        problem = (
            f"degenerate friction-compensated fit of G_1: fit {c.fit_percent:.1f} %"
            f" (needs >= {MIN_SEGMENT_FIT_PERCENT:g} %)"
        )
    if problem is not None:
        # Where the frequency-domain fit collapsed too, that is the first thing wrong.
        raise ValueError(next((p for p in problems if p is not None), problem))
    ratio = c.b1 / second.b1
    sound = problems[1] is None and second.goodness.fit_percent >= MIN_FIT_PERCENT
    if sound and not 1.0 / MAX_COMPENSATION_RATIO <= ratio <= MAX_COMPENSATION_RATIO:
        raise ValueError(
            f"degenerate friction-compensated fit of G_1: b1 = {c.b1:.3g}, against"
            f" {second.b1:.3g} from the frequency response (more than"
            f" {MAX_COMPENSATION_RATIO:g} times apart)"
        )


def _degenerate(name: str, coefficients: dict[str, float], dt: float) -> str | None:
    """What is degenerate in a fit of G_1 (a coefficient not > 0, a pole beyond Nyquist)."""
    for key, value in coefficients.items():
        if not (math.isfinite(value) and value > 0.0):
            return f"degenerate {name} fit of G_1: {key} = {value:.3g} (must be > 0)"
    den = (
        [1.0, coefficients["a1"]]
        if "a1" in coefficients
        else [1.0, coefficients["a2"], coefficients["a3"]]
    )
    fastest = float(np.max(np.abs(np.roots(den))))
    nyquist = math.pi / dt
    if fastest > nyquist:
        return (
            f"degenerate {name} fit of G_1: a pole at {fastest:.3g} rad/s, beyond the"
            f" Nyquist frequency {nyquist:.0f} rad/s"
        )
    return None


def _segment_fit(
    s: Signals,
    dt: float,
    friction: Friction,
    delay_samples: int,
    start: SecondOrderFit,
) -> SegmentFit:
    skip = round(0.1 / dt)
    edges = np.r_[0, np.flatnonzero(np.diff(s.reference) != 0.0) + 1]
    segments = []
    for a in edges:
        direction = np.sign(s.effort[a])
        flips = np.flatnonzero(np.sign(s.effort[a:]) != direction)
        end = a + (flips[0] if len(flips) else len(s.t) - a)
        # Eq 2-19's kinetic friction holds while the arm moves: a step too short for the PD
        # to brake (one from an arm left part-way, say) leaves the arm stuck by stiction
        # with the current still of one sign, which no linear model fits.
        stopped = np.flatnonzero(direction * s.speed[a + skip : end] < MOVING_RAD_S)
        if len(stopped):
            end = a + skip + stopped[0]
        if direction != 0.0 and end - a > skip + 30 and a + skip - delay_samples >= 0:
            segments.append((a + skip, end, direction))
    if not segments:
        raise ValueError(
            "no accelerating segment after a reference edge: cannot compensate friction"
        )
    coulomb, viscous = friction.kinetic_a, friction.viscous_a_per_rad_s

    def residuals(p: np.ndarray) -> list[np.ndarray]:
        b1, a2, a3 = np.exp(np.clip(p, -30.0, 30.0))
        numd, dend = rigid_tf(b1, a2, a3, dt)
        out = []
        for a, e, d in segments:
            u = s.effort[a - delay_samples : e - delay_samples] - coulomb * d
            r = s.angle[a:e] - signal.lfilter(numd.ravel(), dend, u)
            free = signal.lfilter([1.0], dend, np.eye(e - a, 3), axis=0)
            coef = np.linalg.lstsq(free, r, rcond=None)[0]
            out.append(r - free @ coef)
        return out

    def cost(p: np.ndarray) -> float:
        value = float(sum(np.sum(r**2) for r in residuals(p)))
        return value if math.isfinite(value) else math.inf

    # The viscous term is linear: fit b1 / (s^2 + a2 s + a3 + K b1), then take K b1 off.
    x0 = np.log([start.b1, start.a2, start.a3])
    res = optimize.minimize(
        cost, x0, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-12, "maxiter": 3000}
    )
    b1, a2, a3_total = np.exp(res.x)
    n = sum(e - a for a, e, _ in segments)
    spread = sum(float(np.sum((s.angle[a:e] - np.mean(s.angle[a:e])) ** 2)) for a, e, _ in segments)
    return SegmentFit(
        float(b1),
        float(a2),
        float(a3_total - viscous * b1),
        float(math.sqrt(res.fun / n)),
        float(100.0 * (1.0 - math.sqrt(res.fun / spread))) if spread > 0.0 else -math.inf,
        len(segments),
        friction,
    )


@dataclass(frozen=True)
class StrainIdentification:
    """Algorithm II (Sec 2.2.2): the measured G_2, G_3 points and their mode fits.

    `delay_samples`: the rig delay the fits assume, given or (`delay_estimated`) the one
    of 0 … MAX_DELAY_SAMPLES with the smallest summed residual of both fits, each tried
    delay's in `delay_residuals`.
    """

    response: FrequencyResponse
    base: ModesFit
    second: ModesFit
    experiment_s: float
    delay_samples: int = 0
    delay_estimated: bool = False
    delay_residuals: dict[int, float] | None = None


EFFORT_TOLERANCE_A = 5e-3
"""How far a recorded effort may stray from the plan's current [A]."""


def identify_strain(
    s: Signals,
    plan: SteppedSinePlan | MultisinePlan,
    base_modes: int = 3,
    second_modes: int = 2,
    delay_samples: int | None = None,
    clip_level: float = CLIP_LEVEL,
) -> StrainIdentification:
    """G_2 and G_3 from an open-loop stepped-sine or multisine run of `plan`.

    Points where a strain signal reached the A/D limit are left out of its fit. With
    `delay_samples` None the rig delay is estimated (the best fit over 0 … 3 ticks).
    """
    _check_signals(s, plan.n_ticks)
    if len(s.t) != plan.n_ticks:
        raise ValueError(f"the run has {len(s.t)} samples, the plan {plan.n_ticks}")
    expected = samples(plan)
    # A rig's D/A quantises the current (1.2 mA steps on the DAS-1600 at 0.5 A/V): allow a
    # few steps, far below any other excitation.
    if not np.allclose(s.effort, expected, atol=EFFORT_TOLERANCE_A):
        raise ValueError("the effort column does not follow the plan (other frequencies?)")
    freqs = plan.frequencies_hz
    if isinstance(plan, SteppedSinePlan):
        windows = [plan.window(i) for i in range(len(freqs))]
        starts = list(plan.starts[:-1])
    else:
        windows, starts = [plan.window] * len(freqs), None
    response = frequency_response(
        s.effort,
        np.vstack([s.base_strain, s.second_strain]),
        freqs,
        plan.dt,
        windows,
        starts,
        clip_levels=(clip_level, clip_level),
    )

    if isinstance(plan, MultisinePlan):
        response = _unclipped(response, s, plan, clip_level)

    def fit(delay: int) -> tuple[ModesFit, ModesFit]:
        fits = []
        for output, n_modes, name in ((0, base_modes, "base"), (1, second_modes, "second")):
            f, g = points(response, output)
            try:
                fits.append(fit_modes(f, g, n_modes, plan.dt, delay))
            except ValueError as exc:
                raise ValueError(f"{name} strain: {exc}") from None
        return fits[0], fits[1]

    def residual(fits: tuple[ModesFit, ModesFit]) -> float:
        return fits[0].goodness.residual + fits[1].goodness.residual

    if delay_samples is None:
        delay, (base, second), tried = best_delay(fit, residual)
    else:
        if not isinstance(delay_samples, int) or delay_samples < 0:
            raise ValueError(f"delay_samples must be an integer >= 0, got {delay_samples!r}")
        delay, (base, second) = delay_samples, fit(delay_samples)
        tried = {delay: residual((base, second))}
    return StrainIdentification(
        response, base, second, plan.n_ticks * plan.dt, delay, delay_samples is None, tried
    )


def _unclipped(
    response: FrequencyResponse, s: Signals, plan: MultisinePlan, clip_level: float
) -> FrequencyResponse:
    """A multisine's outputs that reached the A/D limit in the window (which marks every
    line invalid: one window holds them all) measured again on their samples within range
    (`unclipped_response`), where enough are left."""
    values, valid = response.response.copy(), response.valid.copy()
    for j, y in enumerate((s.base_strain, s.second_strain)):
        if valid[j].all():
            continue
        again = unclipped_response(
            s.effort, y, response.frequency_hz, plan.dt, plan.window, clip_level
        )
        if again is not None:
            values[j], valid[j] = again, True
    return replace(response, response=values, valid=valid)


@dataclass(frozen=True)
class FrictionDirection:
    """Friction seen on one ramp direction (+1 or -1) [A]."""

    direction: int
    breakaway_a: float
    kinetic_a: float


@dataclass(frozen=True)
class FrictionIdentification:
    """Coulomb friction of Eq 2-19 from current ramps, mean of both directions.

    While the arm moves in one direction it obeys G_1 driven by u - u_C - K omega:
    omega'' + a2 omega' + (a3 + K b1) omega = b1 (u - u_C). Integrated twice from the start
    of the moving window, that is linear in its coefficients, with the measured speed only
    as the output and (integrated, so averaged) in the regressors:
    omega = c0 + c1 tau + c2 tau^2 - a2 W1 - (a3 + K b1) W2 + b1 U2, where W1, W2 and U2
    are the single and double integrals of omega and u, and u_C = -2 c2 / b1.
    Kinetic: that u_C, fitted over the rising and the falling ramp of the moving arm
    together, so the lag of the speed behind a fast ramp is part of the model, not a bias.
    Breakaway: |u| at the instant from which that motion equation, started at rest,
    reproduces the measured speed best (the arm starts from rest when |u| exceeds the
    breakaway current, and a speed threshold would see it late on a fast ramp).
    `directions`: each direction's own values.
    """

    breakaway_a: float
    kinetic_a: float
    directions: tuple[FrictionDirection, ...]


MOVING_RAD_S = 0.03
"""Low-passed speed above which the arm counts as moving [rad/s]."""
FRICTION_EDGE_S = 0.2
"""Cut from each end of the moving window: the stick-slip transitions (and the backlash
impact at breakaway) that the motion equation does not describe [s]."""
BREAKAWAY_SEARCH_S = 1.5
"""How far before the speed threshold the breakaway instant is searched [s]."""


def identify_friction(s: Signals, settle_s: float = 2.0) -> FrictionIdentification:
    """Breakaway and kinetic currents from an open-loop ramp run (`RampPlan`). `settle_s`:
    the shortest run of motion that counts as breaking away for good."""
    _check_signals(s, 100)
    dt = sample_period(s.t)
    sos = signal.butter(2, 2.0, fs=1.0 / dt, output="sos")
    speed = signal.sosfiltfilt(sos, s.speed)
    settle = round(settle_s / dt)
    edge = round(FRICTION_EDGE_S / dt)
    found = []
    for direction in (1, -1):
        u = direction * s.effort
        idx = np.flatnonzero(u > 0.0)
        if len(idx) < 4 * settle:
            raise ValueError(f"no current ramp in direction {direction:+d}")
        lo, hi = idx[0], idx[-1] + 1
        peak = lo + int(np.argmax(u[lo:hi]))
        w = direction * speed[lo:hi]
        moving = w > MOVING_RAD_S
        run = _first_run(moving, settle)
        if run is None:
            raise ValueError(
                f"the arm never breaks away in direction {direction:+d}: raise the ramp peak"
            )
        stop_rel = np.flatnonzero(~moving[peak - lo :])
        stop = lo + peak - lo + (stop_rel[0] if len(stop_rel) else hi - peak)
        a, b = lo + run + edge, stop - edge
        if b - a < settle:
            raise ValueError(
                f"direction {direction:+d}: too little motion on the ramps to fit friction"
            )
        measured = direction * s.speed
        b1, a2, a3k, kinetic = _motion_equation(u[a:b], measured[a:b], dt)
        start = _breakaway_index(u, measured, dt, (b1, a2, a3k, kinetic), lo, lo + run, b)
        found.append(FrictionDirection(direction, float(u[start]), float(kinetic)))
    return FrictionIdentification(
        float(np.mean([d.breakaway_a for d in found])),
        float(np.mean([d.kinetic_a for d in found])),
        tuple(found),
    )


def _motion_equation(u: np.ndarray, w: np.ndarray, dt: float) -> tuple[float, float, float, float]:
    """b1, a2, a3 + K b1 and u_C of the moving arm's equation (see FrictionIdentification)."""
    tau = np.arange(len(w)) * dt
    w1 = integrate.cumulative_trapezoid(w, dx=dt, initial=0.0)
    w2 = integrate.cumulative_trapezoid(w1, dx=dt, initial=0.0)
    u2 = integrate.cumulative_trapezoid(
        integrate.cumulative_trapezoid(u, dx=dt, initial=0.0), dx=dt, initial=0.0
    )
    regressors = np.column_stack([np.ones_like(tau), tau, tau**2, w1, w2, u2])
    c = np.linalg.lstsq(regressors, w, rcond=None)[0]
    b1, a2, a3k = c[5], -c[3], -c[4]
    if not (b1 > 0.0 and a2 > 0.0 and a3k > 0.0):
        raise ValueError(
            "the speed on the ramps does not follow a damped response to the current"
            f" (b1 {b1:.3g}, a2 {a2:.3g}, a3 {a3k:.3g})"
        )
    return float(b1), float(a2), float(a3k), float(-2.0 * c[2] / b1)


def _breakaway_index(
    u: np.ndarray,
    w: np.ndarray,
    dt: float,
    equation: tuple[float, float, float, float],
    lo: int,
    seen: int,
    end: int,
) -> int:
    """The tick from which the motion equation started at rest fits the measured speed
    best, searched from BREAKAWAY_SEARCH_S before the threshold `seen` (not before the
    ramp's start `lo`) to `seen`; compared over the same window (speed 0 before the start)."""
    b1, a2, a3k, kinetic = equation
    numd, dend, _ = signal.cont2discrete(([b1], [1.0, a2, a3k]), dt, method="zoh")
    first = max(lo, seen - round(BREAKAWAY_SEARCH_S / dt))
    window = w[first:end]
    best, best_cost = seen, math.inf
    for j in range(first, seen + 1):
        predicted = np.zeros(end - first)
        predicted[j - first :] = signal.lfilter(numd.ravel(), dend, u[j:end] - kinetic)
        cost = float(np.sum((window - predicted) ** 2))
        if cost < best_cost:
            best, best_cost = j, cost
    return best


def _first_run(mask: np.ndarray, length: int) -> int | None:
    """Index of the first run of at least `length` True values, or None."""
    count = 0
    for i, value in enumerate(mask):
        count = count + 1 if value else 0
        if count >= length:
            return i - length + 1
    return None
